"""Issue 12's must-show: with the stub at ArduPilot Rover's own defaults and
``apply_recommended_params = true`` the runtime sets the vehicle up, the thesis scenarios are
reached, and the thrust reaching the stub's motors (after Rover's RC input scaling, skid
mixer, slew and SERVO ranges, through the profile's PWM map and curve, before the thruster
lag) equals the MPC's request within 2 N at every command (lockstep, simulated time).

The 2 N is not slack picked to pass: PWM is whole microseconds twice on the way. The runtime
rounds its PWM to the nearest µs (≤ 0.5 µs) and Rover's ``SRV_Channel::pwm_from_angle``
truncates toward trim after single-precision arithmetic (< 1 µs: the µs is lost in about half
the outputs), so the error is below 1.5 µs times the curve's steepest step (1.244 N/µs on the
VRX curve, just outside its dead band): 1.87 N. The test checks the measured figure against
that bound as well as against 2 N. One scenario runs by default (seconds); the other six
with ``SEADRONE_HIL_FULL=1`` (``make hil``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from seadrone.firmware_bridge.vessel.profile import load_profile
from seadrone.runtime.evaluation.hil import HilOptions
from seadrone.runtime.evaluation.lockstep import run_lockstep
from seadrone.runtime.evaluation.scenario import load_scenario

pytestmark = pytest.mark.hil

THESIS = Path(__file__).resolve().parents[2] / "scenarios" / "thesis"
DEFAULT = ["stationary_obstacle_180kg"]
FULL = [
    "no_obstacle_2",  # flown in lockstep in make test by test_lockstep_scenarios.py (wamv)
    "no_obstacle_1",
    "stationary_obstacle_250kg",
    "multiple_stationary_obstacles",
    "head_on",
    "moving_obstacle_crossing",
]
MUST_SHOW_N = 2.0
#: The runtime's rounding (0.5 µs) plus Rover's truncation toward trim (< 1 µs).
QUANTISATION_US = 1.5


def _quantisation_bound_n(profile_name: str) -> float:
    profile = load_profile(profile_name)
    pwm = np.arange(profile.pwm.min_us, profile.pwm.max_us + 1)
    thrust = [profile.curve.thrust_n(profile.pwm.command(int(u))) for u in pwm]
    return QUANTISATION_US * float(np.max(np.abs(np.diff(thrust))))


@pytest.mark.parametrize(
    "stem", DEFAULT + [pytest.param(s, marks=pytest.mark.hil_full) for s in FULL]
)
def test_rover_defaults_set_up_by_the_runtime_put_the_mpcs_thrust_on_the_motors(stem):
    run = run_lockstep(load_scenario(THESIS / f"{stem}.toml"), HilOptions(seed=0), True)
    r = run.result
    tp = r["thrust_path"]
    assert r["stub_params"] == "rover_defaults"
    assert r["reached"] and r["collisions"] == 0, r
    # Every command the runtime wrote was read by the stub, in order, with the same PWM.
    assert tp["unpaired"] == 0, tp
    assert tp["steps"] >= 0.8 * r["steps"], tp  # the engaged steps, set-up neutral aside
    bound_n = _quantisation_bound_n(r["profile"])
    assert bound_n < MUST_SHOW_N
    assert tp["max_error_n"] <= bound_n, tp
    print(f"{stem}: {tp}")
