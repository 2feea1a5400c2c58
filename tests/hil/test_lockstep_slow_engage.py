"""A slow engage neither fails nor delays a step (issue 13, "a step that outlasts its
period"): building the controller for a long survey takes longer than a period (the
guidance's path and speed profile), so it is built on a thread of the loop's clock while the
steps go on at the period with neutral (``engaging``); a position fix that arrives meanwhile
belongs to a later step, never to a "future-stamped" fix of this one (which had failed the
first step of every real-time soak: "position filter: no plausible fix yet").

The real loop in lockstep with the stub; the slow build waits on the rig's clock, so the
stub's telemetry arrives and the loop steps during it exactly as on the boat.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from seadrone.firmware_bridge.mavlink.telemetry import VesselState
from seadrone.runtime.control.controller import Controller
from seadrone.runtime.evaluation.lockstep import rig_for_scenario
from seadrone.runtime.evaluation.scenario import load_scenario
from seadrone.runtime.service.loop import ControlLoop
from tests.hil.conftest import LONG_RUN_SCENARIO

#: Several periods of the loop and of the stub's position fixes.
BUILD_S = 0.45
PERIOD_S = 0.1


def test_a_slow_controller_build_keeps_the_steps_on_their_period(tmp_path: Path, monkeypatch):
    path = tmp_path / "long_run.toml"
    path.write_text(LONG_RUN_SCENARIO)
    r = rig_for_scenario(load_scenario(path), seed=7)
    original = Controller.for_route
    steps_during_build: list[int] = []

    def slow_for_route(*args, **kwargs):
        before = r.loop.stats.steps
        r.clock.sleep(BUILD_S)
        steps_during_build.append(r.loop.stats.steps - before)
        return original(*args, **kwargs)

    monkeypatch.setattr(Controller, "for_route", slow_for_route)
    r.start()
    try:
        assert r.run_until(r.driving, 30.0), "the runtime never drove the boat"
        r.run_for(2.0)
        assert steps_during_build, "the build was not slowed"
        assert r.events("step_error") == []
        reasons = [e["reason"] for e in r.events("neutral")]
        assert "solver_failure" not in reasons and "engaging" in reasons, reasons
        assert len(r.events("engaged")) == 1
        # The loop stepped at its period while the build ran (not one long step), and the
        # override was refreshed by the loop itself, not by the sender's overrun cover.
        assert steps_during_build[0] >= round(BUILD_S / PERIOD_S) - 1, steps_during_build
        assert r.loop.stats.overruns == 0 and r.loop.sender.overruns == 0
    finally:
        r.stop()


@pytest.mark.parametrize(("fix_s", "expected_s"), [(0.95, 0.95), (1.05, 1.0)])
def test_the_fix_time_is_the_read_states_own_and_never_after_the_step(fix_s, expected_s):
    state = VesselState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.9, position_received_s=fix_s)
    assert ControlLoop._position_received_s(state, 1.0) == expected_s
