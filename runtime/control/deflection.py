"""The planner layer: bends the guidance reference around obstacles before the MPC sees it.

The MPC's soft separation constraints keep the boat clear whatever the reference says, but a
reference that runs straight through an obstacle is a poor question to ask a local
optimiser: with the obstacle dead ahead, the cheapest answer near the straight line is to
stop in front of it. So each reference node that falls inside an obstacle's keep-out circle
(predicted to the node's time, clearance + ``reference_margin_m``) is moved out to the
circle, keeping its position along the route and choosing a side:

* for a stationary obstacle, the side the node is already on when it is clearly off the
  obstacle's centre line;
* for a moving vessel (faster than ``moving_speed_m_s``), and on the centre line, the side
  the planner prefers for that obstacle (``side`` per slot: +1 pass with
  the obstacle on own port side, i.e. alter to starboard, as COLREG Rules 14 and 17 ask;
  -1 the other way). The first choice is latched per obstacle so the side does not flip.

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


def deflect_reference(
    ref: np.ndarray,
    obstacles: Sequence[Obstacle],
    step_s: float,
    sides: Sequence[int],
    config: PlannerConfig,
) -> np.ndarray:
    """Return a copy of ``ref`` (rows x, y, yaw, u) bent around ``obstacles``.

    ``sides[j]`` is +1 (alter to starboard of obstacle j) or -1 (to port).

    Each node inside a keep-out circle needs a sideways shift (along the node's path normal)
    to reach the circle; the shift applied is the slope-limited envelope of those needs,
    ``max_j(need_j - m |s_k - s_j|)`` with ``m = max_deflection_slope`` and ``s`` the arc length
    along the reference: the bent path leaves the route along a straight line at no more than
    atan(m) to it, runs round the circle and comes back the same way (a taut string round the
    circle), instead of jumping onto it at the first node inside, which the hull can only
    follow by sliding sideways.
    """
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
    if moved.any():
        for k in range(n):
            if not moved[k] and not (k > 0 and moved[k - 1]) and not (k + 1 < n and moved[k + 1]):
                continue
            a, b = (k - 1, k + 1) if 0 < k < n - 1 else ((k, k + 1) if k == 0 else (k - 1, k))
            dx, dy = out[b, 0] - out[a, 0], out[b, 1] - out[a, 1]
            if dx * dx + dy * dy > 1e-6:
                out[k, 2] = math.atan2(dy, dx)
    return out
