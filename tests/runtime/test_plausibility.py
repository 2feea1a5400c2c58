"""Plausibility before use (issue 13, item 1): a measurement the boat cannot have produced is
rejected before it reaches the position filter, the estimator or the guidance; a few in a row
give a neutral reason; a sustained real jump is accepted after consistent fixes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from seadrone.firmware_bridge.vessel.frames import ground_velocity_from_body
from seadrone.firmware_bridge.vessel.plant import Plant
from seadrone.firmware_bridge.vessel.profile import load_profile
from seadrone.runtime.control.controller import Controller, ControllerConfig
from seadrone.runtime.control.route import Pose, Route, Waypoint
from seadrone.runtime.control.solver import MpcSolver
from seadrone.runtime.control.state_filter import (
    Plausibility,
    PositionFilter,
    PositionFilterConfig,
    envelope_from_profile,
)

WAMV = load_profile("wamv")


def test_envelope_comes_from_the_profile_physics():
    env = envelope_from_profile(WAMV)
    # Terminal surge at 2 x 242.7 N: 72.4 u^2 + 51.3 u = 485.3 -> 2.26 m/s; x 1.5 + 2 m/s.
    assert env.max_speed_m_s == pytest.approx(1.5 * 2.259 + 2.0, abs=0.01)
    # Steady yaw rate at full differential thrust 1.027 x 342.7 / 400 = 0.88 rad/s; x 2 + 0.2.
    assert env.max_yaw_rate_rad_s == pytest.approx(2 * 0.880 + 0.2, abs=0.01)


def _feed(p: Plausibility, x: float, y: float, t: float, r: float = 0.0, v=(1.0, 0.0)):
    state = np.array([x, y, 0.0, v[0], v[1], r])
    return p.check(state, np.asarray(v, float), t, t)


def test_a_gyro_reporting_1e30_rad_s_is_rejected_then_neutral_after_three():
    p = Plausibility.for_profile(WAMV)
    assert _feed(p, 0.0, 0.0, 0.0, r=0.1).r_rad_s == 0.1
    verdicts = [_feed(p, 0.1 * k, 0.0, 0.1 * k, r=1e30) for k in range(1, 4)]
    assert all(v.r_rad_s == 0.1 for v in verdicts)  # the last plausible yaw rate, held
    assert [v.neutral_reason is None for v in verdicts] == [True, True, False]
    assert "yaw rate" in (verdicts[-1].neutral_reason or "")
    assert verdicts[0].new_streak and not verdicts[1].new_streak
    assert p.counts["yaw_rate"] == 3
    ok = _feed(p, 0.4, 0.0, 0.4, r=0.05)
    assert ok.neutral_reason is None and ok.r_rad_s == 0.05 and not ok.rejected
    # NaN is as implausible as 1e30.
    assert _feed(p, 0.5, 0.0, 0.5, r=math.nan).rejected


def test_a_speed_beyond_the_envelope_is_rejected_and_the_last_plausible_one_used():
    p = Plausibility.for_profile(WAMV)
    _feed(p, 0.0, 0.0, 0.0, v=(1.0, 0.5))
    v = _feed(p, 0.1, 0.05, 0.1, v=(40.0, 0.0))
    assert v.rejected and v.ground_enu_m_s.tolist() == [1.0, 0.5]
    assert p.counts["velocity"] == 1


def test_one_glitched_fix_is_rejected_counted_and_the_estimate_coasts():
    f = PositionFilter(PositionFilterConfig(), max_speed_m_s=5.4)
    v = np.array([1.5, 0.0])
    for k in range(20):
        f.update(1.5 * 0.1 * k, 0.0, v, 0.1 * k, 0.1 * k)
    x, _ = f.update(1.5 * 2.0 + 25.0, 0.0, v, 2.0, 2.0)  # 25 m ahead in 0.1 s
    assert not f.last_accepted and f.rejected == 1 and f.rejected_in_a_row == 1
    assert x == pytest.approx(3.0, abs=0.01)  # the prediction, not the glitch
    x, _ = f.update(1.5 * 2.1, 0.0, v, 2.1, 2.1)
    assert f.last_accepted and f.rejected_in_a_row == 0 and f.restarts == 0
    assert x == pytest.approx(3.15, abs=0.01)


def test_a_fix_stamped_in_the_future_is_rejected():
    f = PositionFilter()
    f.update(0.0, 0.0, np.zeros(2), 0.0, 0.0)
    f.update(0.0, 0.0, np.zeros(2), 5.0, 1.0)
    assert f.rejected == 1 and not f.last_accepted


def test_a_real_jump_is_accepted_after_consistent_fixes_and_scattered_glitches_never_are():
    cfg = PositionFilterConfig(reacquire_fixes=5, neutral_after=3)
    p = Plausibility(PositionFilter(cfg, 5.4))
    for k in range(10):
        _feed(p, 0.1 * k, 0.0, 0.1 * k)
    # A datum switch: from now on the receiver reports 40 m north, consistently.
    verdicts = [_feed(p, 0.1 * k, 40.0, 0.1 * k) for k in range(10, 16)]
    reasons = [v.neutral_reason for v in verdicts]
    assert reasons[:2] == [None, None] and reasons[2] and reasons[3]  # neutral after 3
    assert reasons[4] is None and verdicts[4].xy_m[1] == pytest.approx(40.0)  # the 5th: restart
    assert p.position_filter.restarts == 1 and verdicts[5].fix_used
    # Scattered glitches (each somewhere else) never agree with each other: no restart.
    rng = np.random.default_rng(13)
    q = Plausibility(PositionFilter(cfg, 5.4))
    for k in range(10):
        _feed(q, 0.1 * k, 0.0, 0.1 * k)
    for k in range(10, 40):
        gx, gy = rng.uniform(-500, 500, 2)
        _feed(q, gx, gy, 0.1 * k)
    assert q.position_filter.restarts == 0 and q.position_filter.rejected == 30


def test_a_fix_reacquired_after_a_long_outage_within_reach_is_accepted_at_once():
    f = PositionFilter(max_speed_m_s=5.4)
    v = np.array([1.5, 0.0])
    f.update(0.0, 0.0, v, 0.0, 0.0)
    # 20 s without fixes; the boat drifted 10 m off the dead-reckoned 30 m (within reach).
    x, y = f.update(30.0, 10.0, v, 20.0, 20.0)
    assert f.last_accepted and f.restarts == 1 and (x, y) == (30.0, 10.0)


# --- closed loop: one glitched fix on an L-shaped route ---------------------------------


def _l_route_run(glitch_step: int | None, solver: MpcSolver) -> tuple[np.ndarray, np.ndarray]:
    """Truth plant -> seeded GNSS noise -> Plausibility -> controller, 50 s on an L route.
    Returns (progress along the route, thrust) per step."""
    rng = np.random.default_rng(1313)
    cfg = ControllerConfig()
    route = Route(
        start_state=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        goal=Pose(40.0, 40.0, None),
        waypoints=(Waypoint(40.0, 0.0, 1.5), Waypoint(40.0, 40.0, 1.5)),
        min_separation_m=3.0,
        position_tolerance_m=0.5,
        heading_tolerance_deg=5.0,
    )
    solver.reset()
    ctrl = Controller.for_route(route, WAMV, solver, cfg)
    plant = Plant(WAMV, np.zeros(6), np.zeros(2))
    gate = Plausibility.for_profile(WAMV)
    period = cfg.control_period_s
    progress, thrust = [], []
    for k in range(500):
        t = k * period
        truth = plant.state.copy()
        fix = truth[:2] + rng.normal(0.0, 0.2, 2)
        if k == glitch_step:
            fix = fix + np.array([25.0, 0.0])  # one glitched frame, 25 m along the first leg
        ground = np.asarray(ground_velocity_from_body(truth[3], truth[4], truth[2]))
        measured = truth.copy()
        measured[:2] = fix
        verdict = gate.check(measured, ground, t, t)
        assert verdict.neutral_reason is None
        x = measured
        x[0], x[1] = verdict.xy_m
        x[5] = verdict.r_rad_s
        plan = ctrl.step(x, t, [], np.zeros(2))
        ctrl.prepare()
        progress.append(ctrl.guidance.progress(float(x[0]), float(x[1])).along_m)
        thrust.append(plan.thrust_n.copy())
        plant.step(plan.thrust_n, period)
    if glitch_step is not None:
        assert gate.counts["position"] == 1 and gate.position_filter.restarts == 0
    return np.array(progress), np.array(thrust)


def test_one_glitched_fix_moves_neither_route_progress_nor_thrust_beyond_20_n():
    solver = MpcSolver.load(WAMV)
    clean_s, clean_n = _l_route_run(None, solver)
    glitch_s, glitch_n = _l_route_run(150, solver)  # at 15 s, mid first leg
    assert clean_s[-1] > 45.0  # round the corner and up the second leg
    assert np.max(np.abs(glitch_s - clean_s)) < 0.1
    assert np.max(np.abs(glitch_n - clean_n)) <= 20.0
