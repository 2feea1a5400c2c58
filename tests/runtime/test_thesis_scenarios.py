"""Every thesis scenario, closed loop against the truth plant, on both profiles, on the card's
own backend (generated Ipopt). The runs are shared with test_fast_solver.py's comparison of
the fast backends (tests/runtime/conftest.py): the thesis profile's, and the wamv's turn on
the spot of no_obstacle_1."""

from __future__ import annotations

from pathlib import Path

import pytest

from seadrone.runtime.evaluation.scenario import load_scenario

THESIS = Path(__file__).resolve().parents[2] / "scenarios" / "thesis"
FILES = sorted(THESIS.glob("*.toml"))


@pytest.fixture
def results(closed_loop):
    return lambda path, vessel: closed_loop(path, vessel, "ipopt")


@pytest.mark.slow
@pytest.mark.parametrize("vessel", ["thesis", "wamv"])
@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_thesis_scenario_reaches_its_goal_without_collision(results, path, vessel):
    r = results(path, vessel)
    sc = load_scenario(path)
    assert r["reached"], r
    assert r["collisions"] == 0
    assert r["solver_failures"] == 0
    if sc.obstacles:
        assert r["min_separation_m"] >= sc.min_separation_m
        for o in r["obstacles"]:
            assert o["min_separation_m"] >= sc.min_separation_m


@pytest.mark.slow
@pytest.mark.parametrize("vessel", ["thesis", "wamv"])
@pytest.mark.parametrize("name", ["no_obstacle_1", "no_obstacle_2"])
def test_no_obstacle_tests_end_within_10_cm_and_2_degrees_at_rest(results, name, vessel):
    """The thesis reports (30.13, 40.37, 259°) for test 1; its code stalls 0.3-0.7 m off."""
    r = results(THESIS / f"{name}.toml", vessel)
    assert r["reached"]
    assert r["position_error_m"] <= 0.1
    assert r["heading_error_deg"] <= 2.0


@pytest.mark.slow
def test_the_crossing_vessel_is_passed_astern_on_the_own_starboard_side(results):
    r = results(THESIS / "moving_obstacle_crossing.toml", "thesis")
    (o,) = r["obstacles"]
    assert o["encounter"] == "crossing_give_way"
    assert o["own_side"] == "port"  # it crossed ahead of us, right to left: we went astern


@pytest.mark.slow
def test_the_head_on_vessel_passes_port_to_port(results):
    r = results(THESIS / "head_on.toml", "thesis")
    (o,) = r["obstacles"]
    assert o["encounter"] == "head_on"
    assert o["own_side"] == "port"


@pytest.mark.slow
def test_multiple_stationary_obstacles_are_passed_on_a_curve_the_hull_can_follow(results):
    """Issue 14: max |sway| <= 0.5 m/s and a thruster at a limit <= 5 % of the time (the
    reference bent onto each keep-out circle slid the hull at 0.92 m/s)."""
    r = results(THESIS / "multiple_stationary_obstacles.toml", "thesis")
    assert r["smoothness"]["max_sway_m_s"] <= 0.5, r["smoothness"]
    assert r["smoothness"]["thrust_at_limit_fraction"] <= 0.05, r["smoothness"]
