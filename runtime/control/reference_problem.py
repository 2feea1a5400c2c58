"""The reference problem: one fixed, casadi-free MPC problem that every build of the solver
must answer the same way (``doctor`` on the boat, ``deploy/reference_solve.py`` under qemu,
``tests/design/test_generated_vs_interpreted.py`` against CasADi's interpreted solve).

A boat under way mid-manoeuvre (state below, ENU), the goal 60 m ahead at 45°, one stationary
obstacle near the route with a 7.5 m clearance.
"""

from __future__ import annotations

import math

import numpy as np

from seadrone.runtime.control.guidance import GuidanceConfig, RouteGuidance
from seadrone.runtime.control.solver import Obstacle

#: x, y (m), yaw (rad), u, v (m/s), r (rad/s)
STATE = (2.0, 1.0, 0.4, 1.2, 0.05, 0.02)
GOAL_XY_M = (45.0, 40.0)
GOAL_YAW_RAD = math.radians(45)
OBSTACLE = Obstacle(15.0, 10.0, 0.0, 0.0, 7.5)


def reference_guidance() -> RouteGuidance:
    return RouteGuidance.from_goal((0.0, 0.0), [(*GOAL_XY_M, None)], GOAL_YAW_RAD, GuidanceConfig())


def reference_problem() -> tuple[np.ndarray, RouteGuidance, list[Obstacle]]:
    """The state, the route's guidance (it gives the reference for any state) and the
    obstacles."""
    return np.array(STATE), reference_guidance(), [OBSTACLE]
