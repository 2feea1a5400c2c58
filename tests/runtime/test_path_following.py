"""Path following with the MPC (issue: lawn-mower survey bounds, current rejection, and the
comparison with the line-of-sight baseline), scored by the same code as the baseline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from seadrone.runtime.baseline import path_following_metrics, simulate_baseline
from seadrone.runtime.scenario import load_scenario
from seadrone.runtime.simulate import simulate

PATHS = Path(__file__).resolve().parents[2] / "scenarios" / "paths"


@pytest.fixture(scope="module")
def mpc_runs():
    cache: dict = {}

    def run(name: str):
        if name not in cache:
            sc = load_scenario(PATHS / f"{name}.toml")
            r = simulate(sc)
            cache[name] = (sc, r, path_following_metrics(sc, r.history))
        return cache[name]

    return run


@pytest.mark.slow
def test_lawnmower_survey_tracks_its_legs_within_bounds_without_current(mpc_runs):
    sc, run, m = mpc_runs("lawnmower")
    assert run.result["reached"]
    assert m["mean_cross_track_straight_m"] <= 0.3
    assert m["max_cross_track_m"] <= 1.5
    assert abs(m["mean_speed_over_ground_straight_m_s"] - 1.5) <= 0.15


@pytest.mark.slow
def test_lawnmower_survey_in_a_cross_current_is_held_by_the_current_estimate(mpc_runs):
    sc, run, m = mpc_runs("lawnmower_current")
    assert run.result["reached"]
    assert m["mean_cross_track_m"] <= 0.5
    assert run.result["current_estimate_error_m_s"] <= 0.05
    est = np.array(run.result["current_estimate_enu_m_s"])
    np.testing.assert_allclose(est, sc.current_enu_m_s, atol=0.05)


@pytest.mark.slow
def test_without_the_estimate_the_current_leaves_a_larger_error(mpc_runs):
    """The estimate is what makes the bound possible: switch it off and the error grows."""
    sc, run, m = mpc_runs("sharp_turn_current")
    blind = simulate(sc, estimate_current=False)
    m_blind = path_following_metrics(sc, blind.history)
    assert m_blind["mean_cross_track_m"] > 1.5 * m["mean_cross_track_m"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sharp_turn", "sharp_turn_current", "figure_eight"])
def test_mpc_cross_track_is_at_least_twice_better_than_line_of_sight(mpc_runs, name):
    sc, run, m = mpc_runs(name)
    base = simulate_baseline(sc)
    assert run.result["reached"] and base["reached"]
    assert base["mean_cross_track_m"] >= 2.0 * m["mean_cross_track_m"]


@pytest.mark.slow
def test_a_closed_route_is_not_reached_at_its_start(mpc_runs):
    sc, run, _ = mpc_runs("figure_eight")
    assert run.result["reached"] and run.result["time_to_goal_s"] > 100.0
    assert run.result["path_length_m"] > 200.0
