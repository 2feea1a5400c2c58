"""The runtime's loop estimates the water current from telemetry alone and gives it to the
MPC (issue 5, offset-free tracking on the boat, not only in `simulate`): a straight 150 m leg
across a 0.3 m/s current in the stub, then 10 m up-current to a goal held bow into the
current, flown by the runtime against the stub: in lockstep (runtime/evaluation/lockstep.py,
simulated time) in `make test`, and as `seadrone run` over a pty at 115200 baud in real time
(about 100 s of boat time) with ``make hil``.

The stub's plant drifts with the current and reports GNSS position and velocity over ground
with noise; the runtime never sees the true current.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from seadrone.runtime.evaluation.hil import HilOptions, run_hil
from seadrone.runtime.evaluation.lockstep import run_lockstep
from seadrone.runtime.evaluation.scenario import load_scenario

pytestmark = pytest.mark.hil

CURRENT_M_S = 0.3
LEG_END_Y_M = 150.0
GOAL_XY_M = (-10.0, LEG_END_Y_M)
STATION_KEEPING_S = 30.0  # the last seconds of the run, long after arrival (~112 s)

SCENARIO = f"""
name = "hil-cross-current"
vessel = "wamv"
duration_s = 170.0

[start]
x = 0.0
y = 0.0
yaw_deg = 90.0
u = 1.5

[[waypoints]]
x = 0.0
y = {LEG_END_Y_M}
speed = 1.5

# The goal lies up-current: a boat without sway thrust can hold station only bow into the
# current, so the last leg turns to face it.
[[waypoints]]
x = {GOAL_XY_M[0]}
y = {GOAL_XY_M[1]}

[environment]
current_speed = {CURRENT_M_S}
current_toward_deg = 90.0          # toward the east: straight across the leg
"""


@pytest.fixture(
    scope="module",
    params=["lockstep", pytest.param("realtime", marks=pytest.mark.hil_full)],
)
def crossing_run(request, tmp_path_factory):
    work = tmp_path_factory.mktemp(f"current-{request.param}")
    path = work / "cross_current.toml"
    path.write_text(SCENARIO)
    if request.param == "lockstep":
        return run_lockstep(load_scenario(path), HilOptions(seed=0))
    options = HilOptions(deadline_s=0.25, log_dir=str(work / "run"))
    return run_hil(load_scenario(path), options)


def test_loop_current_estimate_converges_to_the_stubs_current(crossing_run):
    current = crossing_run.summary["current"]
    assert current["estimated"] and current["valid"], current
    error_m_s = math.dist(current["enu_m_s"], (CURRENT_M_S, 0.0))
    assert error_m_s <= 0.05, current


def test_cross_current_leaves_no_standing_cross_track_error(crossing_run):
    # The leg is x = 0 (north); the current pushes east. Once the estimate is valid (after
    # 10 s at the earliest) the boat holds the line: score the second half of the leg.
    xy = np.array([s[:2] for s in crossing_run.history.states])
    leg = (xy[:, 1] >= LEG_END_Y_M / 2.0) & (xy[:, 1] <= LEG_END_Y_M - 15.0)
    assert leg.sum() > 200, "the boat never flew the second half of the leg"
    cross_track_m = np.abs(xy[leg, 0])
    assert float(np.mean(cross_track_m)) <= 0.5, float(np.mean(cross_track_m))
    assert float(np.max(cross_track_m)) <= 1.5, float(np.max(cross_track_m))


def test_boat_holds_station_at_the_goal_bow_into_the_current(crossing_run):
    # Holding a point in a current means making way through the water: the boat stays on the
    # goal. (`reached` also asks for rest, <= 1 deg/s of yaw rate, which the noise-driven thrust
    # corrections of station keeping in a current exceed: README, HIL.)
    t = np.array(crossing_run.history.t_s)
    xy = np.array([s[:2] for s in crossing_run.history.states])
    last = t >= t[-1] - STATION_KEEPING_S
    off_goal_m = np.hypot(xy[last, 0] - GOAL_XY_M[0], xy[last, 1] - GOAL_XY_M[1])
    assert float(np.max(off_goal_m)) <= 0.5, float(np.max(off_goal_m))
