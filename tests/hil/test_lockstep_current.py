"""The runtime's loop estimates the water current from telemetry alone and gives it to the
MPC, in lockstep (runtime/evaluation/lockstep.py): the same cross-current leg and up-current
goal as test_current.py (which runs it in real time with ``make hil``), on simulated time."""

from __future__ import annotations

import math

import numpy as np
import pytest

from seadrone.runtime.evaluation.hil import HilOptions
from seadrone.runtime.evaluation.lockstep import run_lockstep
from seadrone.runtime.evaluation.scenario import load_scenario

from .test_current import CURRENT_M_S, GOAL_XY_M, LEG_END_Y_M, SCENARIO, STATION_KEEPING_S

pytestmark = pytest.mark.hil


@pytest.fixture(scope="module")
def crossing_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("lockstep-current") / "cross_current.toml"
    path.write_text(SCENARIO)
    return run_lockstep(load_scenario(path), HilOptions(seed=0))


def test_loop_current_estimate_converges_to_the_stubs_current(crossing_run):
    current = crossing_run.summary["current"]
    assert current["estimated"] and current["valid"], current
    assert math.dist(current["enu_m_s"], (CURRENT_M_S, 0.0)) <= 0.05, current


def test_cross_current_leaves_no_standing_cross_track_error(crossing_run):
    xy = np.array([s[:2] for s in crossing_run.history.states])
    leg = (xy[:, 1] >= LEG_END_Y_M / 2.0) & (xy[:, 1] <= LEG_END_Y_M - 15.0)
    assert leg.sum() > 200, "the boat never flew the second half of the leg"
    cross_track_m = np.abs(xy[leg, 0])
    assert float(np.mean(cross_track_m)) <= 0.5, float(np.mean(cross_track_m))
    assert float(np.max(cross_track_m)) <= 1.5, float(np.max(cross_track_m))


def test_boat_holds_station_at_the_goal_bow_into_the_current(crossing_run):
    t = np.array(crossing_run.history.t_s)
    xy = np.array([s[:2] for s in crossing_run.history.states])
    last = t >= t[-1] - STATION_KEEPING_S
    off_goal_m = np.hypot(xy[last, 0] - GOAL_XY_M[0], xy[last, 1] - GOAL_XY_M[1])
    assert float(np.max(off_goal_m)) <= 0.5, float(np.max(off_goal_m))
