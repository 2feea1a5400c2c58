"""The CasADi model and the numpy truth plant against closed-form physics and each other."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from seadrone.design import model as vm
from seadrone.firmware_bridge.vessel.plant import Plant, vessel_derivatives


def casadi_rollout(profile, x0, thrust, seconds, dt=0.1):
    F = vm.discrete_dynamics(dt, 1)
    x = ca.DM(x0)
    for _ in range(int(round(seconds / dt))):
        x = F(x, ca.DM(thrust), ca.DM([0, 0]), ca.DM(profile.model_vector()))
    return np.array(x).ravel()


def steady_surge_speed(profile, total_thrust_n):
    """Root of X_u u + X_|u|u u^2 = T (u > 0)."""
    a, b = profile.surge_quadratic_kg_m, profile.surge_linear_kg_s
    if a == 0:
        return total_thrust_n / b
    return (-b + math.sqrt(b * b + 4 * a * total_thrust_n)) / (2 * a)


@pytest.mark.parametrize("name", ["wamv", "thesis"])
def test_equal_thrust_reaches_the_closed_form_steady_surge_speed(name, request):
    profile = request.getfixturevalue("wamv" if name == "wamv" else "thesis_profile")
    expected = steady_surge_speed(profile, 200.0)
    x = casadi_rollout(profile, [0, 0, 0.3, 0, 0, 0], [100.0, 100.0], 60.0)
    assert x[3] == pytest.approx(expected, rel=1e-3)
    assert abs(x[4]) < 1e-9 and abs(x[5]) < 1e-9  # no sway, no turn
    assert math.atan2(x[1], x[0]) == pytest.approx(0.3, abs=1e-9)  # straight along the yaw
    plant = Plant(profile, np.array([0, 0, 0.3, 0, 0, 0.0]))
    for _ in range(600):
        plant.step(np.array([100.0, 100.0]), 0.1)
    assert plant.state[3] == pytest.approx(expected, rel=1e-3)


def test_opposite_thrust_turns_on_the_spot_counter_clockwise_for_more_starboard(wamv):
    x = casadi_rollout(wamv, [0, 0, 0, 0, 0, 0], [-50.0, 50.0], 30.0)
    r_expected = wamv.arm_m * 100.0 / wamv.yaw_linear_kg_m2_s  # N_r r = d_p (T_s - T_p)
    assert x[5] == pytest.approx(r_expected, rel=1e-4)
    assert x[5] > 0  # ENU: counter-clockwise, the bow swings to port
    assert abs(x[0]) < 1e-9 and abs(x[1]) < 1e-9 and abs(x[3]) < 1e-9 and abs(x[4]) < 1e-9


def test_zero_thrust_decays_to_rest(wamv):
    x = casadi_rollout(wamv, [0, 0, 0, 1.5, 0.3, 0.4], [0.0, 0.0], 120.0)
    assert np.all(np.abs(x[3:]) < 1e-3)


def test_casadi_model_matches_the_independent_numpy_plant(wamv, thesis_profile):
    rng = np.random.default_rng(7)
    xs, th, cur = ca.SX.sym("x", 6), ca.SX.sym("t", 2), ca.SX.sym("c", 2)
    theta = ca.SX.sym("m", vm.NMODEL)
    f = ca.Function("f", [xs, th, cur, theta], [vm.vessel_ode(xs, th, cur, theta)])
    for profile in (wamv, thesis_profile):
        for _ in range(50):
            state = rng.uniform([-50, -50, -4, -1, -1, -1], [50, 50, 4, 2.5, 1, 1])
            thrust = rng.uniform(-100, 250, 2)
            current = rng.uniform(-0.5, 0.5, 2)
            a = np.array(f(state, thrust, current, profile.model_vector())).ravel()
            b = vessel_derivatives(state, thrust, profile, current)
            # smooth |.| differs from |.| by at most eps^2 / (2|s|) relative
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)


def test_one_rk4_step_of_the_prediction_agrees_with_a_finely_integrated_plant(wamv):
    """The OCP's single 0.5 s RK4 interval against 500 small plant steps."""
    F = vm.discrete_dynamics(0.5, 1)
    x0 = np.array([0, 0, 0.5, 1.2, 0.1, 0.2])
    thrust = np.array([150.0, 60.0])
    a = np.array(F(x0, thrust, [0.1, -0.2], wamv.model_vector())).ravel()
    from dataclasses import replace

    plant = Plant(
        replace(wamv, thruster_time_constant_s=0.0), x0, np.array([0.1, -0.2]), max_substep_s=0.001
    )
    plant.thrust_n = thrust.copy()
    b = plant.step(thrust, 0.5)
    np.testing.assert_allclose(a, b, atol=1e-3)  # RK4 truncation over 0.5 s is ~2e-4


def test_sway_is_driven_by_the_coriolis_term_with_fossens_sign(wamv):
    """Turning to port at speed, the hull skids outward (to starboard): v < 0 in FLU.

    The thesis prints ``- m11 u r`` on the left of its sway equation; with that sign the
    boat would skid into the turn.
    """
    d = vessel_derivatives(np.array([0, 0, 0, 2.0, 0.0, 0.3]), np.zeros(2), wamv, np.zeros(2))
    assert d[4] < 0.0
