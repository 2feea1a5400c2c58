"""The reference bent round obstacles (runtime/control/deflection.py): clear of every keep-out
circle, the same curve whichever part of it the horizon window holds, and one the hull can
follow (no heading jumps)."""

from __future__ import annotations

import math

import numpy as np

from seadrone.runtime.control.deflection import STARBOARD, PlannerConfig, deflect_reference
from seadrone.runtime.control.solver import Obstacle

STEP_S = 0.5
SPEED = 1.5
NODES = 21


def _window(x0_m: float) -> np.ndarray:
    """The route reference along the x axis (heading east) from x0 at the route speed."""
    ref = np.zeros((NODES, 4))
    ref[:, 0] = x0_m + np.arange(NODES) * SPEED * STEP_S
    ref[:, 3] = SPEED
    return ref


def _bent(x0_m: float, obstacles: list[Obstacle]) -> np.ndarray:
    return deflect_reference(
        _window(x0_m), obstacles, STEP_S, [STARBOARD] * len(obstacles), PlannerConfig()
    )


def test_every_node_is_outside_the_keep_out_circle_of_a_stationary_obstacle():
    cfg = PlannerConfig()
    o = Obstacle(0.0, -1.0, 0.0, 0.0, 6.0)
    for x0 in np.arange(-40.0, 30.0, 1.3):
        out = _bent(float(x0), [o])
        d = np.hypot(out[:, 0] - o.x_m, out[:, 1] - o.y_m)
        # Within 5 cm: the needs are sampled every ``extension_spacing_m`` (0.5 m) of arc.
        assert float(np.min(d)) >= o.clearance_m + cfg.reference_margin_m - 0.05, x0


def test_the_bent_reference_is_the_same_curve_wherever_the_window_starts():
    # The window moves with the boat; judged on the window alone, the string snapped back
    # onto the route once the circle had passed behind the first node.
    o = Obstacle(0.0, -1.0, 0.0, 0.0, 6.0)
    seen: dict[float, list[float]] = {}
    for x0 in np.arange(-45.0, 30.0, 0.75):
        out = _bent(float(x0), [o])
        for x, y in zip(np.round(_window(float(x0))[:, 0], 2), out[:, 1], strict=True):
            seen.setdefault(float(x), []).append(float(y))
    spread = max(max(v) - min(v) for v in seen.values())
    assert spread < 0.05, spread
    assert max(max(v) for v in seen.values()) > 5.0  # it was bent round the circle


def test_the_heading_turns_gradually_onto_and_off_the_detour():
    o = Obstacle(0.0, -1.0, 0.0, 0.0, 6.0)
    worst = 0.0
    for x0 in np.arange(-45.0, 30.0, 1.1):
        yaw = _bent(float(x0), [o])[:, 2]
        worst = max(worst, float(np.max(np.abs(np.diff(yaw)))))
    # 0.75 m between nodes; curvature <= 2 m / L = 1/12 per metre: 3.6 degrees a node.
    assert math.degrees(worst) < 5.0, math.degrees(worst)


def test_between_two_close_circles_on_one_side_the_reference_stays_out():
    a = Obstacle(0.0, -1.0, 0.0, 0.0, 6.0)
    b = Obstacle(30.0, -1.0, 0.0, 0.0, 6.0)
    out = _bent(7.5, [a, b])  # the window lies between the two
    assert float(np.min(out[:, 1])) > 3.0, out[:, 1]
    alone = _bent(7.5, [a])
    assert float(np.min(alone[:, 1])) < 0.5  # without the second it goes back to the route


def test_an_obstacle_far_from_the_reference_leaves_it_as_it_is():
    ref = _window(0.0)
    far = [Obstacle(100.0, 80.0, 0.5, 0.0, 10.0), Obstacle(300.0, 50.0, 0.0, -1.0, 10.0)]
    out = deflect_reference(ref, far, STEP_S, [STARBOARD, STARBOARD], PlannerConfig())
    np.testing.assert_array_equal(out, ref)
