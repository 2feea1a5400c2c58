"""Guidance: a route (start, waypoints, goal) -> the reference the MPC tracks over its horizon.

The *route* is the polyline the user gives, from the start through the waypoints to the goal.
The *path* the boat is asked to follow is that route with every interior corner rounded by a
fillet: a circular arc of ``corner_radius_m`` tangent to both legs, smaller where a leg is
short, because a fillet may use at most half of each leg (so two fillets never overlap and
every leg keeps a straight middle). Why an arc and not a clothoid: an arc's heading is linear
in arc length, so the reference heading stays continuous and exact by linear interpolation
with no Fresnel integrals, and the MPC sees the curvature step coming over its 10 s horizon
and leads into it. What limits this hull in a turn is not that step but its lightly damped
sway (it skids outwards, ~m u r / Y_v), which is what the turn speed limit is for; on the
lawn-mower the MPC's largest error in the turns is 0.3 m from the path.

A fillet is stored as chords of at most ``arc_step_deg`` of turn (about 1 mm from the true
arc at 5 m), so that the path is one polyline for everyone who reads it (``points``,
``leg_speeds_m_s``, the COLREG planner's route frame) and arc length means the same thing
everywhere. Straight legs are the route's
own lines: on a survey line the path *is* the survey line; it leaves it only
``radius tan(turn / 2)`` before each corner.

Along the path:

* progress ``s`` is the boat's projection onto the path (arc length, m); it never moves
  backwards and never runs ahead of the boat, so a boat that falls behind is not chased by
  a reference that keeps moving. Only segments starting within ``search_ahead_m`` of the
  current progress are searched, so where a route crosses itself (a figure of eight) the
  projection does not jump to the other pass;
* a speed profile ``v(s)`` keeps each leg's speed, slows for turns to
  ``sqrt(lateral_accel_m_s2 / kappa)`` where ``kappa`` is the heading change over
  ``curvature_window_m`` divided by that length (a hull-length average, so a densely sampled
  curve is slowed by its real curvature, not by the 5 m fillets at each of its vertices),
  never below ``corner_speed_ratio_min`` of the leg speed, and stops at the goal, with
  ``decel_m_s2`` applied backwards over a grid (and ``accel_m_s2`` forwards in the horizon);
* node k of the reference sits at ``s_k = s_{k-1} + v(s_{k-1}) dt`` with the path's tangent
  heading; once the boat is within ``arrival_radius_m`` of the goal every node is the goal
  pose with zero speed (the goal yaw if given), so the boat stops, then turns on the spot.

Angles are ENU radians inside; cross-track error is positive to the left of the path.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

DEFAULT_CRUISE_SPEED_M_S = 1.5
#: Legs shorter than this are dropped (a repeated waypoint), turns smaller than this are no
#: corner: geometric tolerances, not tuning.
_MIN_LEG_M = 1e-6
_MIN_TURN_RAD = 1e-9


@dataclass(frozen=True)
class GuidanceConfig:
    """Route -> reference settings; ``[controller]`` keys of the same names (README).

    cruise_speed_m_s: route speed where a waypoint gives none.
    accel_m_s2, decel_m_s2: speed-profile limits of the reference.
    corner_radius_m: fillet radius at every interior waypoint (0: sharp corners, the turn
        is taken at the waypoint). 5 m, about the hull's length: the WAM-V makes it at
        ~1.1 m/s, and a survey line is left only 5 m before a 90-degree turn.
    lateral_accel_m_s2: speed through a turn ``sqrt(this / curvature)``. 0.1 m/s^2 (0.71 m/s
        on a 5 m fillet) from a sweep on the lawn-mower and the sharp turn: 0.05 / 0.1 /
        0.15 / 0.25 gave the MPC a largest error in the turns of 0.22 / 0.31 / 0.38 / 0.54 m
        (lawn-mower) and 0.19 / 0.28 / 0.36 / 0.65 m (sharp turn), 0.1 at about the old time
        to finish; the WAM-V skids in sway, so a faster turn is not a tighter one.
    curvature_window_m: the curvature of the speed profile is the heading change over this
        length (about the hull's length) divided by it.
    corner_speed_ratio_min: a turn never slows the reference below this fraction of the
        leg speed (a sharp corner's curvature is unbounded; the boat must keep steerage).
    arrival_radius_m: within this of the goal (and of the route's end) the reference is the
        goal pose at rest.
    grid_m: spacing of the speed-profile grid.
    arc_step_deg: a fillet is stored as chords of at most this much turn.
    search_ahead_m: the progress search covers path segments starting within this distance
        ahead of the current progress.
    """

    cruise_speed_m_s: float = DEFAULT_CRUISE_SPEED_M_S
    accel_m_s2: float = 0.3
    decel_m_s2: float = 0.2
    corner_radius_m: float = 5.0
    lateral_accel_m_s2: float = 0.1
    curvature_window_m: float = 5.0
    corner_speed_ratio_min: float = 0.3
    arrival_radius_m: float = 1.5
    grid_m: float = 0.25
    arc_step_deg: float = 2.0
    search_ahead_m: float = 20.0


@dataclass(frozen=True)
class Corner:
    """How the path turns at one interior route point."""

    vertex: int  # index of the route point (after repeated points are dropped)
    radius_m: float  # fillet radius; 0 = a sharp corner (the heading steps at the vertex)
    turn_rad: float  # signed, + to port (counter-clockwise)
    start_m: float  # path arc length where the turn begins ...
    end_m: float  # ... and where it ends (equal for a sharp corner)


@dataclass(frozen=True)
class SmoothPath:
    """The route with its corners rounded, as a polyline of K points (K-1 segments)."""

    points: np.ndarray  # (K, 2) ENU metres
    yaw_start_rad: np.ndarray  # (K-1,) tangent heading at each segment's start, unwrapped
    yaw_end_rad: np.ndarray  # (K-1,) ... and at its end (differs on a fillet's chords)
    speeds_m_s: np.ndarray  # (K-1,) the leg's speed; a fillet has the slower of its two legs
    route_leg: np.ndarray  # (K-1,) route leg of each segment (a fillet splits at its middle)
    corners: tuple[Corner, ...]
    waypoint_along_m: np.ndarray  # (M,) path arc length nearest each route point


def smooth_route(
    route_xy: np.ndarray, leg_speeds_m_s: np.ndarray, config: GuidanceConfig
) -> SmoothPath:
    """Round every interior corner of ``route_xy`` (M, 2; no zero-length legs) with a fillet
    (module docstring); ``leg_speeds_m_s`` has one speed per leg (M-1,)."""
    pts = np.asarray(route_xy, dtype=float)
    speeds = np.asarray(leg_speeds_m_s, dtype=float)
    n_legs = len(pts) - 1
    if n_legs < 1:
        empty = np.zeros(0)
        return SmoothPath(pts[:1].copy(), empty, empty, empty, np.zeros(0, int), (), np.zeros(1))
    d = np.diff(pts, axis=0)
    lengths = np.hypot(d[:, 0], d[:, 1])
    tangents = d / lengths[:, None]
    headings = np.arctan2(d[:, 1], d[:, 0])
    # turn[i], radius[i], cut[i]: at route point i (0 at the start and the goal)
    turn, radius, cut = np.zeros(n_legs + 1), np.zeros(n_legs + 1), np.zeros(n_legs + 1)
    for i in range(1, n_legs):
        turn[i] = math.remainder(float(headings[i] - headings[i - 1]), 2.0 * math.pi)
        half_tan = math.tan(abs(turn[i]) / 2.0)
        # A reversal (turn ~ 180 degrees) has no fillet that fits: it stays a sharp corner.
        if config.corner_radius_m > 0.0 and _MIN_TURN_RAD < abs(turn[i]) < math.pi - 1e-6:
            fit = 0.5 * min(float(lengths[i - 1]), float(lengths[i])) / half_tan
            radius[i] = min(config.corner_radius_m, fit)
            cut[i] = radius[i] * half_tan

    # Plain floats in the loop: a survey has thousands of chords, and numpy's per-call cost
    # on 2-vectors was most of an engage's time.
    ox, oy = float(pts[0, 0]), float(pts[0, 1])
    out: list[tuple[float, float]] = [(ox, oy)]
    y0: list[float] = []
    y1: list[float] = []
    spd: list[float] = []
    legs: list[int] = []
    corners: list[Corner] = []
    along = [0.0]
    s = 0.0
    yaw = float(headings[0])  # unwrapped: the sum of the turns so far
    step = math.radians(config.arc_step_deg)
    for i in range(n_legs):
        ex = float(pts[i + 1, 0] - cut[i + 1] * tangents[i, 0])
        ey = float(pts[i + 1, 1] - cut[i + 1] * tangents[i, 1])
        run = math.hypot(ex - ox, ey - oy)
        if run > _MIN_LEG_M:
            ox, oy = ex, ey
            out.append((ox, oy))
            y0.append(yaw)
            y1.append(yaw)
            spd.append(float(speeds[i]))
            legs.append(i)
            s += run
        if i + 1 == n_legs:
            break
        th, r = float(turn[i + 1]), float(radius[i + 1])
        if r > 0.0:
            sign = 1.0 if th > 0.0 else -1.0
            # centre = last point + sign r n(yaw), n the left normal (-sin, cos)
            cx, cy = ox + sign * r * -math.sin(yaw), oy + sign * r * math.cos(yaw)
            n = max(1, math.ceil(abs(th) / step))
            start = s
            v_arc = float(min(speeds[i], speeds[i + 1]))
            for k in range(1, n + 1):
                psi = yaw + th * k / n
                px, py = cx - sign * r * -math.sin(psi), cy - sign * r * math.cos(psi)
                s += math.hypot(px - ox, py - oy)
                ox, oy = px, py
                out.append((ox, oy))
                y0.append(yaw + th * (k - 1) / n)
                y1.append(psi)
                spd.append(v_arc)
                # Chords up to the arc's middle belong to the incoming leg.
                legs.append(i if 2 * k <= n else i + 1)
            corners.append(Corner(i + 1, r, th, start, s))
            along.append(0.5 * (start + s))
        else:
            corners.append(Corner(i + 1, 0.0, th, s, s))
            along.append(s)
        yaw += th
    along.append(s)
    return SmoothPath(
        np.array(out, dtype=float),
        np.array(y0),
        np.array(y1),
        np.array(spd),
        np.array(legs, dtype=int),
        tuple(corners),
        np.array(along),
    )


@dataclass(frozen=True)
class RouteProgress:
    along_m: float  # arc length of the projection onto the path
    cross_track_m: float  # signed, + to the left of the path
    leg: int  # path segment (indexes ``RouteGuidance.points`` / ``leg_speeds_m_s``)
    remaining_m: float
    route_leg: int = 0  # leg of the route as given (start -> first waypoint is 0)


@dataclass
class RouteGuidance:
    """Reference generator for one route. ``route_points`` includes the start as its first
    row; ``route_speeds_m_s`` has one speed per leg. ``points`` and ``leg_speeds_m_s`` are the
    *path* (the route with its corners rounded) as a polyline and the speed of each of its
    segments: what progress, ``point_at`` and ``RouteProgress.leg`` refer to."""

    route_points: np.ndarray  # (M, 2) ENU metres
    route_speeds_m_s: np.ndarray  # (M-1,)
    goal_yaw_rad: float | None
    config: GuidanceConfig = field(default_factory=GuidanceConfig)
    _s: float = 0.0
    _arrived: bool = False

    def __post_init__(self) -> None:
        pts = np.asarray(self.route_points, dtype=float).reshape(-1, 2)
        keep = [0]
        for i in range(1, len(pts)):  # drop zero-length legs
            if np.hypot(*(pts[i] - pts[keep[-1]])) > _MIN_LEG_M:
                keep.append(i)
        speeds = np.asarray(self.route_speeds_m_s, dtype=float)
        self.route_speeds_m_s = np.array([speeds[i - 1] for i in keep[1:]], dtype=float)
        self.route_points = pts[keep]
        self.path = smooth_route(self.route_points, self.route_speeds_m_s, self.config)
        d = np.diff(self.path.points, axis=0)
        self._d = d
        self._lengths = np.hypot(d[:, 0], d[:, 1])
        self._cum = np.concatenate([[0.0], np.cumsum(self._lengths)])
        self._build_speed_profile()
        # The same tables as Python lists: point_at and speed_at run ~20 times per control
        # step, and numpy's per-call overhead on scalars was most of their time.
        self._cum_list: list[float] = self._cum.tolist()
        self._segments_scalar = list(
            zip(
                self.path.points[:-1].tolist(),
                self._d.tolist(),
                self._lengths.tolist(),
                self.path.yaw_start_rad.tolist(),
                self.path.yaw_end_rad.tolist(),
                strict=False,
            )
        )
        self._grid_list: list[float] = self._grid.tolist()
        self._vmax_list: list[float] = self._vmax.tolist()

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
    def points(self) -> np.ndarray:
        """(K, 2) the path as a polyline (route points where there is no fillet)."""
        return self.path.points

    @property
    def leg_speeds_m_s(self) -> np.ndarray:
        """(K-1,) speed of each path segment."""
        return self.path.speeds_m_s

    @property
    def length_m(self) -> float:
        return float(self._cum[-1])

    @property
    def goal_xy(self) -> np.ndarray:
        return self.route_points[-1]

    def _segment(self, s: np.ndarray) -> np.ndarray:
        """Index of the path segment containing each arc length (the later one at a joint)."""
        i = np.searchsorted(self._cum, s, side="right") - 1
        return np.clip(i, 0, len(self._lengths) - 1)

    def _yaw_unwrapped(self, s: np.ndarray) -> np.ndarray:
        i = self._segment(s)
        f = np.clip((s - self._cum[i]) / self._lengths[i], 0.0, 1.0)
        p = self.path
        return p.yaw_start_rad[i] + f * (p.yaw_end_rad[i] - p.yaw_start_rad[i])

    def _build_speed_profile(self) -> None:
        cfg = self.config
        n = max(2, int(math.ceil(self.length_m / cfg.grid_m)) + 1)
        self._grid = np.linspace(0.0, self.length_m, n)
        if len(self._lengths) == 0:
            self._vmax = np.zeros(n)
            return
        v_leg = self.leg_speeds_m_s[self._segment(self._grid)]
        half = 0.5 * cfg.curvature_window_m
        lo = np.clip(self._grid - half, 0.0, self.length_m)
        hi = np.clip(self._grid + half, 0.0, self.length_m)
        turned = np.abs(self._yaw_unwrapped(hi) - self._yaw_unwrapped(lo))
        curvature = turned / np.maximum(hi - lo, cfg.grid_m)
        with np.errstate(divide="ignore"):
            v_turn = np.sqrt(cfg.lateral_accel_m_s2 / curvature)
        v = np.minimum(v_leg, np.maximum(v_turn, cfg.corner_speed_ratio_min * v_leg))
        v[-1] = 0.0
        # Deceleration, backwards: v_i^2 = min(v_i^2, v_{i+1}^2 + 2 a ds_i), which unrolls to
        # v_i^2 = min over j >= i of (v_j^2 + 2 a s_j) - 2 a s_i: a reversed running minimum
        # (one numpy pass; the Python loop took ~0.3 s on a 6 km survey at each engage).
        two_a_s = 2.0 * cfg.decel_m_s2 * self._grid
        reach = np.minimum.accumulate((v * v + two_a_s)[::-1])[::-1]
        self._vmax = np.sqrt(np.maximum(reach - two_a_s, 0.0))

    def speed_at(self, s: float) -> float:
        return _interp(float(s), self._grid_list, self._vmax_list)

    def point_at(self, s: float) -> tuple[float, float, float]:
        """x, y, heading (ENU rad, wrapped to [-pi, pi]) on the path at arc length ``s``
        (clamped); the heading is continuous along a fillet."""
        if len(self._lengths) == 0:
            return float(self.points[0, 0]), float(self.points[0, 1]), 0.0
        s = float(min(max(s, 0.0), self.length_m))
        # _segment's searchsorted(side="right") - 1, clipped, on the Python list.
        i = min(max(bisect.bisect_right(self._cum_list, s) - 1, 0), len(self._segments_scalar) - 1)
        (px, py), (dx, dy), length, yaw0, yaw1 = self._segments_scalar[i]
        f = (s - self._cum_list[i]) / length
        yaw = yaw0 + f * (yaw1 - yaw0)
        return px + f * dx, py + f * dy, math.remainder(yaw, 2.0 * math.pi)

    def progress(self, x: float, y: float) -> RouteProgress:
        """Projection of a position onto the path, searched from the current progress on."""
        if len(self._lengths) == 0:
            return RouteProgress(0.0, 0.0, 0, 0.0)
        first = int(self._segment(np.array(self._s)))
        # Only segments near the current progress: where a route crosses itself (a figure of
        # eight, a survey's return leg) the nearest segment may be far ahead on the route.
        last = int(np.searchsorted(self._cum, self._s + self.config.search_ahead_m, "right"))
        last = min(max(last, first + 1), len(self._lengths))
        a = self.points[first:last]
        ab = self._d[first:last]
        length = self._lengths[first:last]
        rel = np.array([x, y]) - a
        t = np.clip(np.einsum("ij,ij->i", rel, ab) / length**2, 0.0, 1.0)
        gap = rel - t[:, None] * ab
        dist = np.hypot(gap[:, 0], gap[:, 1])
        # The first of (near) ties: outside a sharp corner both legs end at the vertex.
        j = int(np.flatnonzero(dist <= dist.min() + 1e-9)[0])
        cross = float((ab[j, 0] * rel[j, 1] - ab[j, 1] * rel[j, 0]) / length[j])
        seg = first + j
        s = max(float(self._cum[seg] + t[j] * length[j]), self._s)
        return RouteProgress(s, cross, seg, float(self.length_m - s), int(self.path.route_leg[seg]))

    def reference(
        self,
        state: np.ndarray,
        steps: int,
        step_s: float,
        current_enu_m_s: Sequence[float] | np.ndarray = (0.0, 0.0),
    ) -> np.ndarray:
        """(steps+1, 4) reference: x, y, yaw (rad), u (m/s) per prediction node.
        ``current_enu_m_s`` is the water current the controller assumes (0: still water)."""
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
            final_heading = self.point_at(self.length_m)[2] if len(self._lengths) else state[2]
            yaw = self.goal_yaw_rad if self.goal_yaw_rad is not None else float(final_heading)
            ref[:] = (gx, gy, yaw, 0.0)
            return ref
        s = self._s
        # The first node starts at the boat's own speed so that the reference accelerates
        # from where the boat is rather than demanding an instant jump. Its speed over ground
        # along the bow: a boat carried by a following current is making way at zero surge,
        # and a ramp from its surge would keep asking for the drift it already has.
        yaw = float(state[2])
        u_now = max(
            0.0,
            float(state[3])
            + float(current_enu_m_s[0]) * math.cos(yaw)
            + float(current_enu_m_s[1]) * math.sin(yaw),
        )
        v = min(self.speed_at(s), u_now + self.config.accel_m_s2 * step_s)
        for k in range(steps + 1):
            px, py, hd = self.point_at(s)
            ref[k] = (px, py, hd, v)
            s = min(self.length_m, s + v * step_s)
            v = min(self.speed_at(s), v + self.config.accel_m_s2 * step_s)
        return ref


def _interp(x: float, xp: list[float], fp: list[float]) -> float:
    """``float(np.interp(x, xp, fp))`` for one x, operation for operation (numpy's
    ``arr_interp``: ends held, exact grid points returned as they are, NaN-safe slope)."""
    if math.isnan(x):
        return x
    if x > xp[-1]:
        return fp[-1]
    if x < xp[0]:
        return fp[0]
    j = bisect.bisect_right(xp, x) - 1
    if j == len(xp) - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    y = slope * (x - xp[j]) + fp[j]
    if math.isnan(y):
        y = slope * (x - xp[j + 1]) + fp[j + 1]
        if math.isnan(y) and fp[j] == fp[j + 1]:
            y = fp[j]
    return y
