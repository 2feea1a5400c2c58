"""Guidance: a route (start, waypoints, goal) -> the reference the MPC tracks over its horizon.

The route is a polyline of legs from the start to the goal. Along it:

* progress ``s`` is the boat's projection onto the route (arc length, m); it never moves
  backwards and never runs ahead of the boat, so a boat that falls behind is not chased by
  a reference that keeps moving;
* a speed profile ``v(s)`` keeps each leg's speed, slows for corners
  (``v = v_leg * max(corner_speed_ratio_min, cos(turn / 2))``) and stops at the goal, with
  ``accel_m_s2``/``decel_m_s2`` limits applied forwards and backwards over a grid;
* node k of the reference sits at ``s_k = s_{k-1} + v(s_{k-1}) dt`` with the route's tangent
  heading; once the boat is within ``arrival_radius_m`` of the goal every node is the goal
  pose with zero speed (the goal yaw if given), so the boat stops, then turns on the spot.

Angles are ENU radians inside; cross-track error is positive to the left of the route.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

DEFAULT_CRUISE_SPEED_M_S = 1.5


@dataclass(frozen=True)
class GuidanceConfig:
    cruise_speed_m_s: float = DEFAULT_CRUISE_SPEED_M_S
    accel_m_s2: float = 0.3
    decel_m_s2: float = 0.2
    corner_speed_ratio_min: float = 0.3
    arrival_radius_m: float = 1.5
    grid_m: float = 0.25
    search_ahead_m: float = 20.0


@dataclass(frozen=True)
class RouteProgress:
    along_m: float  # arc length of the projection onto the route
    cross_track_m: float  # signed, + to the left of the route
    leg: int
    remaining_m: float


@dataclass
class RouteGuidance:
    """Reference generator for one route. ``points`` includes the start as its first row."""

    points: np.ndarray  # (M, 2) ENU metres
    leg_speeds_m_s: np.ndarray  # (M-1,)
    goal_yaw_rad: float | None
    config: GuidanceConfig = field(default_factory=GuidanceConfig)
    _s: float = 0.0
    _arrived: bool = False

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=float)
        keep = [0]
        for i in range(1, len(pts)):  # drop zero-length legs
            if np.hypot(*(pts[i] - pts[keep[-1]])) > 1e-6:
                keep.append(i)
        speeds = np.asarray(self.leg_speeds_m_s, dtype=float)
        self.leg_speeds_m_s = (
            np.array([speeds[i - 1] for i in keep[1:]]) if len(keep) > 1 else np.zeros(0)
        )
        self.points = pts[keep]
        d = np.diff(self.points, axis=0)
        self._lengths = np.hypot(d[:, 0], d[:, 1])
        self._cum = np.concatenate([[0.0], np.cumsum(self._lengths)])
        self._headings = np.arctan2(d[:, 1], d[:, 0]) if len(d) else np.zeros(0)
        self._build_speed_profile()

    @classmethod
    def from_goal(
        cls,
        start_xy: tuple[float, float],
        waypoints: list[tuple[float, float, float | None]],
        goal_yaw_rad: float | None,
        config: GuidanceConfig,
    ) -> RouteGuidance:
        pts = [start_xy] + [(x, y) for x, y, _ in waypoints]
        speeds = [config.cruise_speed_m_s if s is None else s for _, _, s in waypoints]
        return cls(np.array(pts), np.array(speeds), goal_yaw_rad, config)

    @property
    def length_m(self) -> float:
        return float(self._cum[-1])

    @property
    def goal_xy(self) -> np.ndarray:
        return self.points[-1]

    def _build_speed_profile(self) -> None:
        cfg = self.config
        n = max(2, int(math.ceil(self.length_m / cfg.grid_m)) + 1)
        self._grid = np.linspace(0.0, self.length_m, n)
        if len(self._lengths) == 0:
            self._vmax = np.zeros(n)
            return
        leg = np.clip(
            np.searchsorted(self._cum, self._grid, side="right") - 1, 0, len(self._lengths) - 1
        )
        v = self.leg_speeds_m_s[leg].copy()
        for i in range(1, len(self.points) - 1):  # corner limits at interior vertices
            turn = abs(math.remainder(self._headings[i] - self._headings[i - 1], 2 * math.pi))
            ratio = max(cfg.corner_speed_ratio_min, math.cos(turn / 2))
            vc = ratio * min(self.leg_speeds_m_s[i - 1], self.leg_speeds_m_s[i])
            j = int(np.argmin(abs(self._grid - self._cum[i])))
            v[j] = min(v[j], vc)
        v[-1] = 0.0
        ds = np.diff(self._grid)
        for i in range(len(v) - 2, -1, -1):  # deceleration, backwards
            v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * cfg.decel_m_s2 * ds[i]))
        self._vmax = v

    def speed_at(self, s: float) -> float:
        return float(np.interp(s, self._grid, self._vmax))

    def point_at(self, s: float) -> tuple[float, float, float]:
        """x, y, heading (ENU rad) on the route at arc length ``s`` (clamped)."""
        if len(self._lengths) == 0:
            return float(self.points[0, 0]), float(self.points[0, 1]), 0.0
        s = min(max(s, 0.0), self.length_m)
        i = int(np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self._lengths) - 1))
        f = (s - self._cum[i]) / self._lengths[i]
        xy = self.points[i] + f * (self.points[i + 1] - self.points[i])
        return float(xy[0]), float(xy[1]), float(self._headings[i])

    def progress(self, x: float, y: float) -> RouteProgress:
        """Projection of a position onto the route, searched from the current progress on."""
        if len(self._lengths) == 0:
            return RouteProgress(0.0, 0.0, 0, 0.0)
        best = (math.inf, self._s, 0, 0.0)
        p = np.array([x, y])
        first = int(
            np.clip(
                np.searchsorted(self._cum, self._s, side="right") - 1, 0, len(self._lengths) - 1
            )
        )
        for i in range(first, len(self._lengths)):
            # Only legs near the current progress: where a route crosses itself (a figure of
            # eight, a survey's return leg) the nearest segment may be far ahead on the route.
            if self._cum[i] > self._s + self.config.search_ahead_m:
                break
            a, b = self.points[i], self.points[i + 1]
            t = float(np.clip(np.dot(p - a, b - a) / self._lengths[i] ** 2, 0.0, 1.0))
            q = a + t * (b - a)
            d = float(np.hypot(*(p - q)))
            if d < best[0] - 1e-9:
                tangent = (b - a) / self._lengths[i]
                cross = float(tangent[0] * (p - a)[1] - tangent[1] * (p - a)[0])
                best = (d, self._cum[i] + t * self._lengths[i], i, cross)
        _, s, leg, cross = best
        s = max(s, self._s)
        return RouteProgress(float(s), float(cross), int(leg), float(self.length_m - s))

    def reference(self, state: np.ndarray, steps: int, step_s: float) -> np.ndarray:
        """(steps+1, 4) reference: x, y, yaw (rad), u (m/s) per prediction node."""
        x, y = float(state[0]), float(state[1])
        prog = self.progress(x, y)
        self._s = prog.along_m
        gx, gy = self.goal_xy
        dist_goal = math.hypot(gx - x, gy - y)
        if (
            dist_goal < self.config.arrival_radius_m
            and prog.remaining_m < self.config.arrival_radius_m
        ):
            self._arrived = True
        elif dist_goal > 2 * self.config.arrival_radius_m:
            self._arrived = False
        ref = np.zeros((steps + 1, 4))
        if self._arrived or len(self._lengths) == 0:
            final_heading = self._headings[-1] if len(self._headings) else float(state[2])
            yaw = self.goal_yaw_rad if self.goal_yaw_rad is not None else final_heading
            ref[:] = (gx, gy, yaw, 0.0)
            return ref
        s = self._s
        # The first node starts at the boat's own speed so that the reference accelerates
        # from where the boat is rather than demanding an instant jump.
        u_now = max(0.0, float(state[3]))
        v = min(self.speed_at(s), u_now + self.config.accel_m_s2 * step_s)
        for k in range(steps + 1):
            px, py, hd = self.point_at(s)
            ref[k] = (px, py, hd, v)
            s = min(self.length_m, s + v * step_s)
            v = min(self.speed_at(s), v + self.config.accel_m_s2 * step_s)
        return ref
