"""The route the controller flies: where the boat starts, the waypoints in order, the goal pose
and when it counts as reached. Built from a scenario (evaluation) or from the boat's mission
(the service); the control core knows nothing else about either.

=====================  ====================================================================
``start_state``        ``x, y, yaw, u, v, r`` at the start (m, m, rad ENU, m/s, m/s, rad/s)
``waypoints``          ENU waypoints in order, the last one at the goal
``goal``               the goal pose; ``yaw_rad`` None when the final heading is free
``min_separation_m``   the hull-to-hull clearance declared for the route
tolerances             goal position (m) and wrapped heading (deg) errors that count as there
=====================  ====================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from seadrone.runtime.control.situation import wrap_deg_180

StartState = tuple[float, float, float, float, float, float]

#: Documented defaults (README "Scenario files").
DEFAULT_POSITION_TOLERANCE_M = 0.5
DEFAULT_HEADING_TOLERANCE_DEG = 5.0
DEFAULT_MIN_SEPARATION_M = 3.0


@dataclass(frozen=True)
class Pose:
    x_m: float
    y_m: float
    yaw_rad: float | None


@dataclass(frozen=True)
class Waypoint:
    x_m: float
    y_m: float
    speed_m_s: float | None = None


class GoalSpec(Protocol):
    """What a goal test needs (a :class:`Route` or an evaluation scenario)."""

    @property
    def goal(self) -> Pose: ...
    @property
    def position_tolerance_m(self) -> float: ...
    @property
    def heading_tolerance_deg(self) -> float: ...


@dataclass(frozen=True)
class Route:
    start_state: StartState
    goal: Pose
    waypoints: tuple[Waypoint, ...]
    min_separation_m: float
    position_tolerance_m: float
    heading_tolerance_deg: float

    def __post_init__(self) -> None:
        if not self.waypoints:
            raise ValueError("a route needs at least one waypoint")


def goal_errors(spec: GoalSpec, state: np.ndarray) -> tuple[float, float | None]:
    """Position error (m) and wrapped heading error (deg, None without a goal heading)."""
    pos = math.hypot(state[0] - spec.goal.x_m, state[1] - spec.goal.y_m)
    if spec.goal.yaw_rad is None:
        return pos, None
    return pos, abs(wrap_deg_180(math.degrees(state[2] - spec.goal.yaw_rad)))


def within_goal(spec: GoalSpec, state: np.ndarray) -> bool:
    pos, head = goal_errors(spec, state)
    return pos <= spec.position_tolerance_m and (head is None or head <= spec.heading_tolerance_deg)
