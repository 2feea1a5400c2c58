"""The planner layer: bends the guidance reference around obstacles before the MPC sees it.

The MPC's soft separation constraints keep the boat clear whatever the reference says, but a
reference that runs straight through an obstacle is a poor question to ask a local
optimiser: with the obstacle dead ahead, the cheapest answer near the straight line is to
stop in front of it. So the reference is shifted sideways wherever it (or its continuation
beyond the horizon) comes inside an obstacle's keep-out circle (predicted to the point's
time, clearance + ``reference_margin_m``), along a smooth curve (``deflect_reference``,
docs/colreg.md#the-reference-around-obstacles-deflectionpy), on a side:

* for a stationary obstacle, the side the route already passes it on when it is clearly off
  the obstacle's centre line;
* for a moving vessel (faster than ``moving_speed_m_s``), and on the centre line, the side
  the planner prefers for that obstacle (``side`` per slot: +1 pass with
  the obstacle on own port side, i.e. alter to starboard, as COLREG Rules 14 and 17 ask;
  -1 the other way).

Headings of moved nodes follow the bent path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from seadrone.runtime.control.solver import Obstacle

STARBOARD = 1  # alter to starboard: the obstacle passes down the own port side
PORT = -1


@dataclass(frozen=True)
class PlannerConfig:
    reference_margin_m: float = 1.0
    centre_line_band_m: float = 0.5  # closer than this to the centre line: use the preference
    moving_speed_m_s: float = 0.25  # slower than this an obstacle is treated as stationary
    # The bent reference leaves and rejoins the path at no more than atan(this) (27°).
    max_deflection_slope: float = 0.5
    # Spacing of the needs sampled on the reference's continuation beyond the horizon.
    extension_spacing_m: float = 0.5
    # The taut string is rounded over this length (``_smooth_shift``): its heading is
    # continuous and its curvature at most 2 max_deflection_slope / this.
    smoothing_length_m: float = 12.0
    # Between two circles on the same side the string is spanned at this slope as well.
    gap_slope: float = 0.1


def deflect_reference(
    ref: np.ndarray,
    obstacles: Sequence[Obstacle],
    step_s: float,
    sides: Sequence[int],
    config: PlannerConfig,
) -> np.ndarray:
    """Return a copy of ``ref`` (rows x, y, yaw, u) bent around ``obstacles``.

    ``sides[j]`` is +1 (alter to starboard of obstacle j) or -1 (to port).

    Stationary obstacles (no faster than ``moving_speed_m_s``) are passed along one smooth
    curve round all of them (``_round_stationary``). Moving vessels are the COLREG
    planner's, whose offset tracks keep them further off than the keep-out circle; for them
    the reference keeps the slope-limited envelope of the needs of the horizon's nodes
    (``_on_window``), as before: the smooth curve has not been measured on the Imazu set and
    the Monte-Carlo encounters yet (docs/colreg.md).
    """
    moving = [
        j
        for j, o in enumerate(obstacles)
        if math.hypot(o.vx_m_s, o.vy_m_s) > config.moving_speed_m_s
    ]
    still = [j for j in range(len(obstacles)) if j not in moving]
    out = _on_window(
        ref, [obstacles[j] for j in moving], step_s, [sides[j] for j in moving], config
    )
    if still:
        out = _round_stationary(
            out, [obstacles[j] for j in still], step_s, [sides[j] for j in still], config
        )
    return out


def _on_window(
    ref: np.ndarray,
    obstacles: Sequence[Obstacle],
    step_s: float,
    sides: Sequence[int],
    config: PlannerConfig,
) -> np.ndarray:
    """``ref`` bent round moving vessels on the horizon's nodes alone: each node inside a
    keep-out circle needs a sideways shift to reach it; the shift applied is the
    slope-limited envelope of those needs, ``max_j(need_j - m |s_k - s_j|)`` with ``m =
    max_deflection_slope`` and ``s`` the arc length along the reference (a taut string round
    the circle, leaving and rejoining the route at no more than atan(m))."""
    out = ref.copy()
    n = len(ref)
    if n == 0:
        return out
    moved = np.zeros(n, dtype=bool)
    m = config.max_deflection_slope
    for j, o in enumerate(obstacles):
        radius = o.clearance_m + config.reference_margin_m
        moving = math.hypot(o.vx_m_s, o.vy_m_s) > config.moving_speed_m_s
        need = np.zeros(n)
        for k in range(n):
            t = k * step_s
            ox, oy = o.x_m + o.vx_m_s * t, o.y_m + o.vy_m_s * t
            dx, dy = out[k, 0] - ox, out[k, 1] - oy
            if dx * dx + dy * dy >= radius * radius:
                continue
            yaw = ref[k, 2]
            tx, ty = math.cos(yaw), math.sin(yaw)
            along = dx * tx + dy * ty
            lateral = -dx * ty + dy * tx  # + to the left of the path direction
            if not moving and abs(lateral) > config.centre_line_band_m:
                side_sign = 1.0 if lateral > 0 else -1.0
            else:
                side_sign = -1.0 if sides[j] == STARBOARD else 1.0  # starboard = right = -left
            lat_new = side_sign * math.sqrt(max(radius * radius - along * along, 0.0))
            need[k] = lat_new - lateral
        if not need.any():
            continue
        seg = np.hypot(np.diff(out[:, 0]), np.diff(out[:, 1]))
        s = np.concatenate([[0.0], np.cumsum(seg)])
        spread = np.abs(s[:, None] - s[None, :]) * m  # (k, j)
        left = np.max(np.where(need > 0.0, need, 0.0)[None, :] - spread, axis=1)
        right = np.min(np.where(need < 0.0, need, 0.0)[None, :] + spread, axis=1)
        shift = np.maximum(left, 0.0) + np.minimum(right, 0.0)
        yaw = ref[:, 2]
        out[:, 0] -= shift * np.sin(yaw)
        out[:, 1] += shift * np.cos(yaw)
        moved |= shift != 0.0
    _follow_headings(out, moved)
    return out


def _follow_headings(out: np.ndarray, moved: np.ndarray) -> None:
    """Headings of moved nodes (and their neighbours) follow the bent path, in place."""
    n = len(out)
    if moved.any():
        for k in range(n):
            if not moved[k] and not (k > 0 and moved[k - 1]) and not (k + 1 < n and moved[k + 1]):
                continue
            a, b = (k - 1, k + 1) if 0 < k < n - 1 else ((k, k + 1) if k == 0 else (k - 1, k))
            dx, dy = out[b, 0] - out[a, 0], out[b, 1] - out[a, 1]
            if dx * dx + dy * dy > 1e-6:
                out[k, 2] = math.atan2(dy, dx)


def _round_stationary(
    ref: np.ndarray,
    obstacles: Sequence[Obstacle],
    step_s: float,
    sides: Sequence[int],
    config: PlannerConfig,
) -> np.ndarray:
    """``ref`` bent round stationary obstacles along one smooth curve (``deflect_reference``).

    Each point inside a keep-out circle needs a sideways shift (along the path normal) to
    reach the circle; the shift applied is a smooth upper envelope of those needs along the
    arc length s (``_smooth_shift``: widened, spanned by a taut string of slope
    ``max_deflection_slope`` and, across gaps, ``gap_slope``, averaged over
    ``smoothing_length_m``). The needs are also taken on the reference's straight
    continuation behind its first node and beyond its last (``_extension``), as far as a
    need can reach: the horizon is a 15 m window that moves with the boat, and judged on the
    window alone the string snapped back onto the route as soon as a circle's end left it
    behind the boat (a 5-7 m sideways jump of the first nodes, thesis multiple-stationary
    scenario: the hull slid at 0.9 m/s) and saw a circle ahead only once it was inside it.
    """
    out = ref.copy()
    n = len(ref)
    if n == 0:
        return out
    m = config.max_deflection_slope
    yaw = ref[:, 2]
    sin_yaw, cos_yaw = np.sin(yaw), np.cos(yaw)
    seg = np.hypot(np.diff(ref[:, 0]), np.diff(ref[:, 1]))
    s_nodes = np.concatenate([[0.0], np.cumsum(seg)])
    if not obstacles:
        return out
    # The farthest a need is felt along s: down the slope, then the smoothing either side.
    # (the gap between two circles is spanned at the gentler gap slope: as far as that).
    least = max(min(m, config.gap_slope), 1e-6)
    radii = [o.clearance_m + config.reference_margin_m for o in obstacles]
    reach = max(radii) * (1.0 + 2.0 / least) + config.smoothing_length_m
    near = [j for j, o in enumerate(obstacles) if _may_touch(ref, step_s, reach, o, radii[j])]
    if not near:
        return out
    ext = _extension(ref, s_nodes, step_s, reach, config.extension_spacing_m)
    px = np.concatenate([ext[0][0], ref[:, 0], ext[1][0]])
    py = np.concatenate([ext[0][1], ref[:, 1], ext[1][1]])
    t = np.concatenate([ext[0][2], np.arange(n) * step_s, ext[1][2]])
    s = np.concatenate([ext[0][3], s_nodes, ext[1][3]])
    cy = np.concatenate([ext[0][4], cos_yaw, ext[1][4]])
    sy = np.concatenate([ext[0][5], sin_yaw, ext[1][5]])
    # The needs of all obstacles together, per side: one string round all of them (where two
    # circles are close the string spans the gap instead of dipping back to the route).
    left_need = np.zeros(len(px))
    right_need = np.zeros(len(px))
    for j in near:
        o, radius = obstacles[j], radii[j]
        dx = px - (o.x_m + o.vx_m_s * t)
        dy = py - (o.y_m + o.vy_m_s * t)
        inside = dx * dx + dy * dy < radius * radius
        if not inside.any():
            continue
        along = dx * cy + dy * sy
        lateral = -dx * sy + dy * cy  # + to the left of the path direction
        # The side the point already passes it on; on its centre line, the preferred one.
        preferred = -1.0 if sides[j] == STARBOARD else 1.0  # starboard = right = -left
        own_side = np.where(lateral > 0.0, 1.0, -1.0)
        side_sign = np.where(np.abs(lateral) > config.centre_line_band_m, own_side, preferred)
        lat_new = side_sign * np.sqrt(np.maximum(radius * radius - along * along, 0.0))
        need = np.where(inside, lat_new - lateral, 0.0)
        left_need = np.maximum(left_need, need)
        right_need = np.minimum(right_need, need)
    if not (left_need.any() or right_need.any()):
        return out
    shift = _smooth_shift(s, left_need, s_nodes, m, config) - _smooth_shift(
        s, -right_need, s_nodes, m, config
    )
    out[:, 0] -= shift * sin_yaw
    out[:, 1] += shift * cos_yaw
    _follow_headings(out, shift != 0.0)
    return out


def _may_touch(ref: np.ndarray, step_s: float, reach_m: float, o: Obstacle, radius: float) -> bool:
    """Whether the obstacle comes within ``radius`` of the reference or of its straight
    continuation either way out to ``reach_m`` (``_extension``): the nodes one by one, the
    continuations by the closest approach of two constant velocities over their time span.
    The common case (no obstacle near) costs no array work."""
    n = len(ref)
    r2 = radius * radius
    for k in range(n):
        t = k * step_s
        dx = float(ref[k, 0]) - o.x_m - o.vx_m_s * t
        dy = float(ref[k, 1]) - o.y_m - o.vy_m_s * t
        if dx * dx + dy * dy < r2:
            return True
    for k, sign in ((0, -1.0), (n - 1, 1.0)):
        speed = float(ref[k, 3])
        if speed <= 1e-3:
            continue
        yaw = float(ref[k, 2])
        t0 = k * step_s
        # Relative position at t0 and relative velocity (own along the continuation).
        px = float(ref[k, 0]) - o.x_m - o.vx_m_s * t0
        py = float(ref[k, 1]) - o.y_m - o.vy_m_s * t0
        wx = speed * math.cos(yaw) - o.vx_m_s
        wy = speed * math.sin(yaw) - o.vy_m_s
        span = reach_m / speed  # the continuation's duration
        w2 = wx * wx + wy * wy
        tau = 0.0 if w2 < 1e-12 else -(px * wx + py * wy) / w2
        tau = min(max(tau, -span), 0.0) if sign < 0.0 else min(max(tau, 0.0), span)
        cx, cy = px + wx * tau, py + wy * tau
        if cx * cx + cy * cy < r2:
            return True
    return False


_Ext = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _extension(
    ref: np.ndarray, s_nodes: np.ndarray, step_s: float, reach_m: float, spacing_m: float
) -> tuple[_Ext, _Ext]:
    """Points (x, y, t, s, cos yaw, sin yaw) on the straight continuation of the reference
    behind its first node and beyond its last, out to ``reach_m``, at the node speeds (a
    node at rest has no continuation that way)."""
    d = np.arange(spacing_m, reach_m + 1e-9, spacing_m)
    n = len(ref)
    ends = []
    for k, sign in ((0, -1.0), (n - 1, 1.0)):
        speed = float(ref[k, 3])
        if speed <= 1e-3 or len(d) == 0:
            e = np.zeros(0)
            ends.append((e, e, e, e, e, e))
            continue
        c, sn = math.cos(float(ref[k, 2])), math.sin(float(ref[k, 2]))
        dd = d[::-1] if sign < 0.0 else d
        x = ref[k, 0] + sign * dd * c
        y = ref[k, 1] + sign * dd * sn
        t = k * step_s + sign * dd / speed
        s = s_nodes[k] + sign * dd
        ends.append((x, y, t, s, np.full(len(d), c), np.full(len(d), sn)))
    return ends[0], ends[1]


def _smooth_shift(
    s_pts: np.ndarray,
    need: np.ndarray,
    s_nodes: np.ndarray,
    slope: float,
    config: PlannerConfig,
) -> np.ndarray:
    """The sideways shift (>= 0) at the nodes (arc lengths ``s_nodes``) from the needs
    ``need`` (>= 0) at the non-decreasing arc lengths ``s_pts``: the needs are widened by a
    running maximum over the smoothing length L, spanned by the taut string of slope
    ``slope`` and averaged over L. The average of a string spanned over the widened needs
    is still above every need (each need is under the string over the whole window it is
    averaged over); the average of a function of slope <= m has a continuous slope, <= m,
    and a curvature <= 2 m / L: a curve the hull can follow at speed, where the taut string
    itself had corners where it left the route, met the circle and came back (the heading
    jumped by up to 2 atan(m) = 53 degrees at one node)."""
    if not need.any():
        return np.zeros(len(s_nodes))
    h = config.extension_spacing_m
    if float(s_pts[-1] - s_pts[0]) < h:
        return np.full(len(s_nodes), float(np.max(need)))  # a reference at rest: all at one place
    starts = np.concatenate(([0], np.flatnonzero(s_pts[1:] > s_pts[:-1]) + 1))
    uniq = s_pts[starts]
    grid = np.arange(float(uniq[0]), float(uniq[-1]) + 0.5 * h, h)
    w = max(1, int(round(0.5 * config.smoothing_length_m / h)))
    at = np.interp(grid, uniq, np.maximum.reduceat(need, starts))
    zeros = np.zeros(w)
    wide = _running_max(np.concatenate((zeros, at, zeros)), 2 * w + 1)
    up = np.maximum.accumulate(wide + slope * grid) - slope * grid
    down = np.maximum.accumulate((wide - slope * grid)[::-1])[::-1] + slope * grid
    # Between two circles the string is also spanned at the gap slope g from both sides
    # (min of the two): where they are close, the reference stays out rather than dipping
    # back towards the route and out again (two turns of up to 2 atan(m) each).
    g = config.gap_slope
    up_g = np.maximum.accumulate(wide + g * grid) - g * grid
    down_g = np.maximum.accumulate((wide - g * grid)[::-1])[::-1] + g * grid
    string = np.maximum(np.maximum(up, down), np.maximum(np.minimum(up_g, down_g), 0.0))
    c = np.concatenate(([0.0], np.cumsum(np.concatenate((zeros, string, zeros)))))
    mean = (c[2 * w + 1 :] - c[: -(2 * w + 1)]) / (2 * w + 1)
    return np.asarray(np.interp(s_nodes, grid, mean))


def _running_max(x: np.ndarray, width: int) -> np.ndarray:
    """max(x[i : i + width]) for every i (len(x) - width + 1 values), by doubling."""
    out = x
    span = 1
    while 2 * span <= width:
        out = np.maximum(out[:-span], out[span:])
        span *= 2
    rest = width - span
    if rest > 0:
        out = np.maximum(out[:-rest], out[rest:])
    return out[: len(x) - width + 1]
