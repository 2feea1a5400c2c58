"""The runtime's loop estimates the water current from telemetry alone and gives it to the
MPC, in lockstep (runtime/evaluation/lockstep.py): the same cross-current leg and up-current
goal as test_current.py (which runs it in real time with ``make hil``), on simulated time."""

from __future__ import annotations

import pytest

from seadrone.runtime.evaluation.hil import HilOptions
from seadrone.runtime.evaluation.lockstep import run_lockstep
from seadrone.runtime.evaluation.scenario import load_scenario

from .test_current import (
    SCENARIO,
    check_current_estimate,
    check_no_standing_cross_track_error,
    check_station_at_the_goal,
)

pytestmark = pytest.mark.hil


@pytest.fixture(scope="module")
def crossing_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("lockstep-current") / "cross_current.toml"
    path.write_text(SCENARIO)
    return run_lockstep(load_scenario(path), HilOptions(seed=0))


def test_loop_current_estimate_converges_to_the_stubs_current(crossing_run):
    check_current_estimate(crossing_run)


def test_cross_current_leaves_no_standing_cross_track_error(crossing_run):
    check_no_standing_cross_track_error(crossing_run)


def test_boat_holds_station_at_the_goal_bow_into_the_current(crossing_run):
    check_station_at_the_goal(crossing_run)
