"""Situation assessment: CPA/TCPA, COLREG encounter types, sides, and role hysteresis."""

from __future__ import annotations

import math
from typing import get_args

import numpy as np
import pytest

from seadrone.runtime.control.situation import (
    Assessor,
    AssessorConfig,
    Encounter,
    EncounterConfig,
    RiskConfig,
    classify_encounter,
    course_deg_from_velocity,
    cpa,
    own_side,
    relative_bearing_deg,
    risk_of_collision,
    side_at_cpa,
    wrap_deg_180,
)
from seadrone.runtime.control.tracks import Track

OWN_HEADINGS_DEG = [0.0, 37.0, 90.0, 179.5, 180.0, 180.5, 269.9, 270.0, 270.1, 333.0]
SWAP = {"crossing_give_way": "crossing_stand_on", "crossing_stand_on": "crossing_give_way"}


def _unit(course_deg: float) -> np.ndarray:
    """ENU unit vector of a nautical course."""
    c = math.radians(course_deg)
    return np.array([math.sin(c), math.cos(c)])


def _yaw_rad(heading_deg: float) -> float:
    return math.radians(90.0 - heading_deg)


def picture(
    bearing_deg: float,
    range_m: float,
    rel_course_deg: float,
    other_speed_m_s: float,
    own_speed_m_s: float,
    own_heading_deg: float = 0.0,
    origin: tuple[float, float] = (0.0, 0.0),
) -> tuple:
    """Arguments of classify_encounter for a geometry given relative to own heading."""
    own_xy = np.asarray(origin, dtype=float)
    other_xy = own_xy + range_m * _unit(own_heading_deg + bearing_deg)
    other_v = other_speed_m_s * _unit(own_heading_deg + rel_course_deg)
    return own_xy, _yaw_rad(own_heading_deg), own_speed_m_s, other_xy, other_v


# bearing, range, relative course, other speed, own speed -> encounter
CASES: list[tuple[str, tuple[float, float, float, float, float], Encounter]] = [
    ("head_on_dead_ahead", (0.0, 200.0, 180.0, 2.0, 2.0), "head_on"),
    ("head_on_nearly_ahead", (-6.0, 200.0, 176.0, 1.5, 2.0), "head_on"),
    ("crossing_from_starboard", (45.0, 100.0, 270.0, 2.0, 2.0), "crossing_give_way"),
    ("crossing_from_starboard_bow", (20.0, 150.0, 240.0, 1.0, 2.0), "crossing_give_way"),
    ("crossing_from_port", (315.0, 100.0, 90.0, 2.0, 2.0), "crossing_stand_on"),
    ("crossing_from_port_bow", (340.0, 150.0, 120.0, 1.0, 2.0), "crossing_stand_on"),
    ("overtaking_slower_vessel_ahead", (5.0, 100.0, 10.0, 1.0, 3.0), "overtaking"),
    ("overtaking_on_its_port_quarter", (30.0, 80.0, 20.0, 0.5, 3.0), "overtaking"),
    ("overtaken_from_dead_astern", (180.0, 100.0, 0.0, 3.0, 1.0), "overtaken"),
    ("overtaken_from_starboard_quarter", (140.0, 80.0, 330.0, 3.0, 1.0), "overtaken"),
    ("overtaken_from_port_quarter", (220.0, 80.0, 30.0, 3.0, 1.0), "overtaken"),
    ("none_faster_vessel_ahead_pulling_away", (0.0, 100.0, 0.0, 3.0, 1.0), "none"),
    ("none_crossing_already_passed", (135.0, 100.0, 90.0, 2.0, 2.0), "none"),
    ("none_vessel_at_rest", (10.0, 100.0, 0.0, 0.0, 2.0), "none"),
    ("none_same_velocity", (60.0, 50.0, 0.0, 2.0, 2.0), "none"),
]


def test_cpa_matches_brute_force_sampled_minimum() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        own_xy, other_xy = rng.uniform(-500, 500, 2), rng.uniform(-500, 500, 2)
        own_v, other_v = rng.uniform(-5, 5, 2), rng.uniform(-5, 5, 2)
        cpa_m, tcpa_s = cpa(own_xy, own_v, other_xy, other_v)
        horizon_s = 2.0 * tcpa_s + 50.0
        t = np.linspace(0.0, horizon_s, 200_001)
        gap = (other_xy - own_xy) + np.outer(t, other_v - own_v)
        dist = np.hypot(gap[:, 0], gap[:, 1])
        k = int(np.argmin(dist))
        assert cpa_m <= dist[k] + 1e-9
        assert cpa_m == pytest.approx(dist[k], abs=1e-3)
        assert tcpa_s == pytest.approx(t[k], abs=2 * horizon_s / 200_000 + 1e-3)


def test_tcpa_clipped_to_zero_when_range_already_opening() -> None:
    cpa_m, tcpa_s = cpa((0, 0), (0, 1), (0, -30), (0, 0))
    assert tcpa_s == 0.0
    assert cpa_m == pytest.approx(30.0)


def test_zero_relative_velocity_keeps_current_range() -> None:
    cpa_m, tcpa_s = cpa((0, 0), (1.5, -2.0), (30, 40), (1.5, -2.0))
    assert (cpa_m, tcpa_s) == (pytest.approx(50.0), 0.0)


def test_collision_course_has_zero_cpa_at_the_meeting_time() -> None:
    cpa_m, tcpa_s = cpa((0, 0), (0, 2), (60, 60), (-2, 0))
    assert cpa_m == pytest.approx(0.0, abs=1e-9)
    assert tcpa_s == pytest.approx(30.0)


def test_risk_needs_close_cpa_within_the_time_window() -> None:
    cfg = RiskConfig(safety_distance_m=20.0, time_window_s=100.0)
    assert risk_of_collision(10.0, 50.0, cfg)
    assert not risk_of_collision(25.0, 50.0, cfg)
    assert not risk_of_collision(10.0, 150.0, cfg)
    assert not risk_of_collision(25.0, 50.0, cfg, combined_radius_m=0.0)
    assert risk_of_collision(25.0, 50.0, cfg, combined_radius_m=6.0)  # hulls count


def test_bearing_and_course_conventions() -> None:
    # Own heading north (ENU yaw 90°): a vessel to the east is on the starboard beam.
    assert relative_bearing_deg((0, 0), math.pi / 2, (10, 0)) == pytest.approx(90.0)
    assert relative_bearing_deg((0, 0), math.pi / 2, (-10, 0)) == pytest.approx(270.0)
    assert relative_bearing_deg((0, 0), 0.0, (0, 10)) == pytest.approx(270.0)  # heading east
    assert course_deg_from_velocity((1, 0)) == pytest.approx(90.0)
    assert course_deg_from_velocity((0, -1)) == pytest.approx(180.0)
    assert course_deg_from_velocity((-1, 0)) == pytest.approx(270.0)
    assert wrap_deg_180(180.0) == 180.0
    assert wrap_deg_180(-180.0) == 180.0
    assert wrap_deg_180(190.0) == pytest.approx(-170.0)


@pytest.mark.parametrize("name,geometry,expected", CASES, ids=[c[0] for c in CASES])
def test_each_encounter_type_is_the_same_at_every_own_heading(
    name: str, geometry: tuple[float, float, float, float, float], expected: str
) -> None:
    for heading_deg in OWN_HEADINGS_DEG:
        for origin in [(0.0, 0.0), (-1234.5, 987.6)]:
            args = picture(*geometry, own_heading_deg=heading_deg, origin=origin)
            assert classify_encounter(*args) == expected, (name, heading_deg, origin)


def test_every_result_is_a_documented_encounter_name() -> None:
    names = set(get_args(Encounter))
    assert names == {
        "head_on",
        "crossing_give_way",
        "crossing_stand_on",
        "overtaking",
        "overtaken",
        "none",
    }
    assert {expected for _, _, expected in CASES} == names


def test_rotating_random_pictures_keeps_the_encounter() -> None:
    rng = np.random.default_rng(11)
    for _ in range(300):
        geometry = (
            rng.uniform(0, 360),
            rng.uniform(20, 400),
            rng.uniform(0, 360),
            rng.uniform(0.3, 4),
            rng.uniform(0, 4),
        )
        base = classify_encounter(*picture(*geometry))
        for heading_deg in rng.uniform(-720, 720, 4):
            assert classify_encounter(*picture(*geometry, own_heading_deg=heading_deg)) == base


def test_mirroring_left_right_swaps_give_way_and_stand_on() -> None:
    rng = np.random.default_rng(3)
    seen = set()
    for _ in range(400):
        bearing, rel_course = rng.uniform(0, 360), rng.uniform(0, 360)
        range_m = rng.uniform(20, 400)
        speeds = (rng.uniform(0.3, 4), rng.uniform(0, 4))
        heading = rng.uniform(0, 360)
        result = classify_encounter(*picture(bearing, range_m, rel_course, *speeds, heading))
        mirrored = classify_encounter(*picture(-bearing, range_m, -rel_course, *speeds, -heading))
        assert mirrored == SWAP.get(result, result)
        seen.add(result)
    assert {"crossing_give_way", "crossing_stand_on", "overtaking", "overtaken"} <= seen


def test_overtaking_and_overtaken_are_mutual() -> None:
    rng = np.random.default_rng(5)
    for _ in range(400):
        own_xy, other_xy = rng.uniform(-200, 200, 2), rng.uniform(-200, 200, 2)
        own_yaw, own_speed = rng.uniform(-math.pi, math.pi), rng.uniform(0.3, 4)
        other_v = rng.uniform(-4, 4, 2)
        own_v = own_speed * np.array([math.cos(own_yaw), math.sin(own_yaw)])
        other_yaw = math.atan2(other_v[1], other_v[0])
        mine = classify_encounter(own_xy, own_yaw, own_speed, other_xy, other_v)
        theirs = classify_encounter(other_xy, other_yaw, float(np.hypot(*other_v)), own_xy, own_v)
        if mine == "overtaking":
            assert theirs == "overtaken"
        if mine == "overtaken":
            assert theirs == "overtaking"


def test_overtaking_a_vessel_dead_ahead_needs_courses_within_67_5_deg() -> None:
    # Own ship in the other's stern sector (> 112.5° from its bow) <=> |Δcourse| < 180 - 112.5.
    assert classify_encounter(*picture(0.0, 100.0, 67.0, 1.0, 3.0)) == "overtaking"
    assert classify_encounter(*picture(0.0, 100.0, -67.0, 1.0, 3.0)) == "overtaking"
    assert classify_encounter(*picture(0.0, 100.0, 68.0, 1.0, 3.0)) == "crossing_give_way"


def test_head_on_sector_and_reciprocal_tolerance_are_parameters() -> None:
    wide = EncounterConfig(head_on_half_angle_deg=15.0, reciprocal_course_tolerance_deg=20.0)
    args = picture(12.0, 200.0, 165.0, 2.0, 2.0)
    assert classify_encounter(*args) == "crossing_give_way"
    assert classify_encounter(*args, config=wide) == "head_on"
    with pytest.raises(ValueError, match="stern_sector_from_deg"):
        EncounterConfig(stern_sector_from_deg=200.0)


def test_head_on_across_the_yaw_wrap_at_plus_minus_180_deg() -> None:
    # Own ship heads west: ENU yaw pi, -pi, 3pi are one heading; the other is met end-on with
    # bearings just either side of the bow (0/360 wrap of the relative bearing).
    for yaw in (math.pi, -math.pi, 3 * math.pi, math.pi - 1e-9, -math.pi + 1e-9):
        for offset_m in (-5.0, 5.0):
            other_xy = (-200.0, offset_m)
            assert classify_encounter((0, 0), yaw, 2.0, other_xy, (2.0, 0.0)) == "head_on"
    # The same crossing seen with yaw written as 179.9° or -180.1°.
    for yaw_deg in (179.9, -180.1, 539.9):
        yaw = math.radians(yaw_deg)
        assert classify_encounter((0, 0), yaw, 2.0, (-80, 80), (0, -2)) == "crossing_give_way"
        assert classify_encounter((0, 0), yaw, 2.0, (-80, -80), (0, 2)) == "crossing_stand_on"


def test_own_side_says_port_or_starboard_from_the_heading() -> None:
    east = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    assert own_side(east, (10, 5)) == "port"
    assert own_side(east, (10, -5)) == "starboard"
    assert own_side(east, (-10, -5)) == "starboard"
    west = [0.0, 0.0, math.pi, 1.0, 0.0, 0.0]
    assert own_side(west, (-10, -5)) == "port"
    assert own_side([0, 0, -math.pi, 1, 0, 0], (-10, -5)) == "port"
    with pytest.raises(ValueError, match="own_state"):
        own_side([0, 0, 0], (1, 1))


def test_side_at_cpa_is_where_the_vessel_passes() -> None:
    # Own north at 2 m/s; the other crosses from the east heading west and passes astern:
    # at the CPA (t = 20 s) it is 10 m east and 10 m south of own ship, on the starboard side.
    north = _yaw_rad(0.0)
    assert side_at_cpa((0, 0), north, (0, 2), (50, 30), (-2, 0)) == "starboard"
    # Starting further north it crosses ahead and passes on the port side.
    assert side_at_cpa((0, 0), north, (0, 2), (50, 70), (-2, 0)) == "port"
    # Mirror image: from the west, passing astern -> port.
    assert side_at_cpa((0, 0), north, (0, 2), (-50, 30), (2, 0)) == "port"


def _track(
    x: float, y: float, vx: float, vy: float, radius_m: float = 0.0, track_id: int = 1
) -> Track:
    return Track(
        id=track_id,
        time_s=0.0,
        last_update_s=0.0,
        x_m=x,
        y_m=y,
        vx_m_s=vx,
        vy_m_s=vy,
        radius_m=radius_m,
        source="test",
        updates=1,
    )


def _state(x: float, y: float, heading_deg: float, speed_m_s: float) -> list[float]:
    return [x, y, _yaw_rad(heading_deg), speed_m_s, 0.0, 0.0]


JITTER_CFG = AssessorConfig(risk=RiskConfig(safety_distance_m=40.0), release_distance_m=60.0)


@pytest.mark.parametrize("boundary", ["dead_ahead", "head_on_edge", "stern_sector_edge"])
def test_role_does_not_flip_when_geometry_jitters_at_a_sector_boundary(boundary: str) -> None:
    assessor = Assessor(JITTER_CFG)
    geometries, roles = set(), set()
    for k in range(40):
        jitter_deg = 0.3 if k % 2 else -0.3
        if boundary == "dead_ahead":  # crossing vessel dead ahead, own yaw noisy
            state, other = _state(0, 0, jitter_deg, 2.0), _track(0.0, 150.0, 0.5, 0.0)
        elif boundary == "head_on_edge":  # reciprocal course at the 10° head-on limit
            b = math.radians(10.0 + jitter_deg)
            state = _state(0, 0, 0.0, 2.0)
            other = _track(200 * math.sin(b), 200 * math.cos(b), 0.0, -2.0)
        else:  # closing from the starboard quarter at 112.5° (overtaken | give way)
            b = math.radians(112.5 + jitter_deg)
            d_hat = np.array([math.sin(b), math.cos(b)])
            v = np.array([0.0, 1.0]) - 2.0 * d_hat  # straight at own ship
            state, other = _state(0, 0, 0.0, 1.0), _track(*(60 * d_hat), *v)
        (a,) = assessor.assess(state, [other])
        assert a.risk
        geometries.add(a.geometry)
        roles.add(a.role)
    assert len(geometries) == 2, geometries  # the geometry does flip ...
    assert len(roles) == 1 and roles <= geometries  # ... the role does not


def test_role_is_released_once_passed_and_clear() -> None:
    # Own north at 2 m/s from the origin, the other west at 2 m/s from (60, 60): they would
    # meet at t = 30 s. Past the CPA the range is sqrt(2)(2t - 60), above the default release
    # distance (the risk safety distance, 20 m) from t = 37.1 s on.
    assessor = Assessor()
    roles = {}
    for t in range(0, 101):
        state = _state(0.0, 2.0 * t, 0.0, 2.0)
        (a,) = assessor.assess(state, [_track(60.0 - 2.0 * t, 60.0, -2.0, 0.0)])
        roles[t] = a.role
        if 30 < t <= 37:
            assert a.geometry == "none"  # opening, yet the role is held
    assert all(roles[t] == "crossing_give_way" for t in range(0, 38))
    assert all(roles[t] == "none" for t in range(38, 101))
    assert assessor.role(1) == "none"


def test_no_role_without_risk_of_collision() -> None:
    assessor = Assessor()
    # A crossing that passes 200 m ahead: the geometry is a crossing, but no role.
    (a,) = assessor.assess(_state(0, 0, 0.0, 1.0), [_track(200.0, 400.0, -1.0, 0.0)])
    assert a.geometry == "crossing_give_way"
    assert not a.risk and a.role == "none"


def test_roles_are_kept_per_vessel_and_dropped_when_the_vessel_is_gone() -> None:
    assessor = Assessor()
    state = _state(0, 0, 0.0, 2.0)
    starboard = _track(60.0, 60.0, -2.0, 0.0, track_id=1)
    port = _track(-60.0, 60.0, 2.0, 0.0, track_id=2)
    ahead = _track(3.0, 200.0, 0.0, -2.0, track_id=3)
    out = assessor.assess(state, [starboard, port, ahead])
    assert [a.role for a in out] == ["crossing_give_way", "crossing_stand_on", "head_on"]
    assert [a.side for a in out] == ["starboard", "port", "starboard"]
    assessor.assess(state, [port])
    assert assessor.role(1) == "none" and assessor.role(2) == "crossing_stand_on"


def test_assessor_uses_sway_in_own_velocity() -> None:
    # Heading north but sliding west (v > 0 is to port) at 1 m/s: a vessel moving west at
    # 1 m/s keeps station relative to us, so its range stays put only if sway counts.
    state = [0.0, 0.0, math.pi / 2, 0.0, 1.0, 0.0]
    (a,) = Assessor().assess(state, [_track(-5.0, 30.0, -1.0, 0.0)])
    assert a.cpa_m == pytest.approx(math.hypot(5.0, 30.0)) and a.tcpa_s == 0.0
    assert a.geometry == "none"
