"""The COLREG planner's role behaviour, step by step (no solver, no closed loop)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from seadrone.firmware_bridge.vessel.settings import SettingsError
from seadrone.runtime.control.colreg import ColregConfig, ColregPlanner
from seadrone.runtime.control.controller import Vessel
from seadrone.runtime.control.deflection import STARBOARD
from seadrone.runtime.control.guidance import GuidanceConfig, RouteGuidance
from seadrone.runtime.control.solver import Obstacle
from seadrone.runtime.evaluation.scenario import load_scenario

OWN_RADIUS_M = 2.5
MIN_SEPARATION_M = 5.0
STEPS, STEP_S = 20, 0.5
SPEED_M_S = 1.8


def _route() -> RouteGuidance:
    return RouteGuidance.from_goal(
        (0.0, 0.0), [(0.0, 400.0, SPEED_M_S)], None, GuidanceConfig(cruise_speed_m_s=SPEED_M_S)
    )


def _planner() -> ColregPlanner:
    return ColregPlanner(ColregConfig(), OWN_RADIUS_M, MIN_SEPARATION_M)


def _step(planner, guidance, state, t_s, vessels):
    ref = guidance.reference(state, STEPS, STEP_S)
    base = OWN_RADIUS_M + MIN_SEPARATION_M + 0.5
    slots = [Obstacle(v.x_m, v.y_m, v.vx_m_s, v.vy_m_s, base + v.radius_m) for v in vessels]
    return ref, planner.decide(state, t_s, ref, guidance, vessels, slots, STEP_S)


def _north(y_m: float = 0.0) -> np.ndarray:
    return np.array([0.0, y_m, math.pi / 2, SPEED_M_S, 0.0, 0.0])


def _crossing(from_side: str, meet_y_m: float = 110.0, t_meet_s: float = 61.0) -> Vessel:
    """A 1.5 m/s vessel crossing the route at right angles, meeting the own ship."""
    sign = 1.0 if from_side == "starboard" else -1.0
    return Vessel(sign * 1.5 * t_meet_s, meet_y_m, -sign * 1.5, 0.0, 3.0)


def test_give_way_alters_to_starboard_and_passes_astern():
    planner, guidance = _planner(), _route()
    ref, out = _step(planner, guidance, _north(), 0.0, [_crossing("starboard")])
    (d,) = out.decisions
    assert d.role == "crossing_give_way" and d.action == "give_way"
    assert out.avoidance is not None and out.avoidance.side == STARBOARD
    assert out.avoidance.approach_deg >= 30.0  # substantial, readily apparent
    # Every node is right of the route (east of x = 0), the far ones clearly so.
    assert np.all(out.reference[:, 0] >= -1e-9)
    assert out.reference[-1, 0] > 3.0
    assert np.allclose(ref[:, 0], 0.0)


def test_head_on_alters_to_starboard():
    planner, guidance = _planner(), _route()
    head_on = Vessel(0.0, 200.0, 0.0, -1.5, 3.0)
    _, out = _step(planner, guidance, _north(), 0.0, [head_on])
    assert out.decisions[0].role == "head_on"
    assert out.avoidance is not None and out.avoidance.side == STARBOARD
    assert out.reference[-1, 0] > 3.0


def test_stand_on_keeps_the_reference_on_the_route_while_the_cpa_is_far_off():
    planner, guidance = _planner(), _route()
    # Collision course from port, but the CPA is 61 s away: beyond the action time (30 s).
    ref, out = _step(planner, guidance, _north(), 0.0, [_crossing("port")])
    (d,) = out.decisions
    assert d.role == "crossing_stand_on" and d.action == "stand_on"
    assert out.avoidance is None
    np.testing.assert_array_equal(out.reference, ref)  # not even deflected


def test_stand_on_acts_alone_late_and_never_to_port_for_a_port_vessel():
    planner, guidance = _planner(), _route()
    vessel = _crossing("port")
    for k in range(0, 400):  # 40 s at 10 Hz: the own ship keeps north, the vessel closes
        t = 0.1 * k
        moved = Vessel(vessel.x_m + vessel.vx_m_s * t, vessel.y_m, vessel.vx_m_s, 0.0, 3.0)
        ref, out = _step(planner, guidance, _north(SPEED_M_S * t), t, [moved])
        (d,) = out.decisions
        tcpa = d.assessment.tcpa_s
        if tcpa > planner.config.stand_on_action_time_s:
            assert d.action == "stand_on", t
            np.testing.assert_array_equal(out.reference, ref)
        if d.action == "stand_on_acting":
            break
    else:
        pytest.fail("the stand-on vessel never acted")
    assert tcpa <= planner.config.stand_on_action_time_s
    assert out.avoidance is not None and out.avoidance.side == STARBOARD
    assert np.all(out.reference[:, 0] >= -1e-9)  # no node to port of the route


def test_role_is_released_and_the_boat_rejoins_the_route():
    planner, guidance = _planner(), _route()
    _, out = _step(planner, guidance, _north(), 0.0, [_crossing("starboard")])
    assert out.avoidance is not None
    # Later: the boat is 30 m to starboard and the vessel far past on the port side.
    state = np.array([30.0, 150.0, math.pi / 2, SPEED_M_S, 0.0, 0.0])
    gone = Vessel(-120.0, 110.0, -1.5, 0.0, 3.0)
    _, out = _step(planner, guidance, state, 80.0, [gone])
    assert out.avoidance is None and out.rejoining
    assert out.decisions[0].role == "none"
    assert out.reference[-1, 0] < 30.0 - 3.0  # heading back towards x = 0


def test_vessels_without_ids_keep_their_roles_when_the_order_changes():
    planner, guidance = _planner(), _route()
    a, b = _crossing("starboard"), _crossing("port", meet_y_m=300.0, t_meet_s=160.0)
    _, out1 = _step(planner, guidance, _north(), 0.0, [a, b])
    _, out2 = _step(planner, guidance, _north(0.18), 0.1, [b, a])
    ids1 = {d.vessel_id: d.role for d in out1.decisions}
    ids2 = {d.vessel_id: d.role for d in out2.decisions}
    assert ids1 == ids2
    assert out2.decisions[1].role == "crossing_give_way"


def test_scenario_maneuver_keys(tmp_path: Path):
    text = """name = "m"
duration_s = 10.0
[start]
x = 0.0
y = 0.0
yaw_deg = 90.0
[goal]
x = 0.0
y = 50.0
[[obstacles]]
x = -10.0
y = 20.0
radius = 1.0
speed = 1.0
course_deg = 90.0
maneuver_at_s = 5.0
maneuver_course_deg = 180.0
"""
    f = tmp_path / "m.toml"
    f.write_text(text)
    (o,) = load_scenario(f).obstacles
    assert o.velocity_at(4.0) == pytest.approx((1.0, 0.0))
    assert o.velocity_at(6.0) == pytest.approx((0.0, -1.0), abs=1e-12)
    assert o.position_at(7.0) == pytest.approx((-5.0, 18.0))
    assert o.velocity_enu_m_s == pytest.approx((1.0, 0.0))
    f.write_text(text.replace("maneuver_at_s = 5.0\n", ""))
    with pytest.raises(SettingsError, match="maneuver_course_deg.*needs maneuver_at_s"):
        load_scenario(f)
    f.write_text(text.replace("maneuver_course_deg = 180.0\n", ""))
    with pytest.raises(SettingsError, match="maneuver_at_s"):
        load_scenario(f)
