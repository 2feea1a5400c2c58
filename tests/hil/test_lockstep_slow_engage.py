"""A slow engage does not fail the first step (issue 13): building the route and the
controller takes real time on the boat (0.1–0.2 s on a Pi, more on a loaded machine), and a
position fix that arrives meanwhile is newer than the step. The step must use the fix it read
with the state, not take the newer one for a fix stamped in the future ("position filter: no
plausible fix yet", a step error and a solver-failure neutral, on every real-time soak).

The real loop in lockstep with the stub; the slow engage waits on the rig's clock, so the
stub's telemetry arrives during it exactly as it does on the boat.
"""

from __future__ import annotations

from pathlib import Path

from seadrone.runtime.evaluation.lockstep import rig_for_scenario
from seadrone.runtime.evaluation.scenario import load_scenario
from tests.hil.conftest import LONG_RUN_SCENARIO

#: Longer than two position-fix periods of the stub's telemetry.
ENGAGE_S = 0.25


def test_a_fix_arriving_during_a_slow_engage_does_not_fail_the_first_step(tmp_path: Path):
    path = tmp_path / "long_run.toml"
    path.write_text(LONG_RUN_SCENARIO)
    r = rig_for_scenario(load_scenario(path), seed=7)
    engage = r.loop._engage
    slow = []

    def slow_engage(state, now_s):
        if r.loop.controller is None:
            slow.append(now_s)
            r.clock.sleep(ENGAGE_S)
        return engage(state, now_s)

    r.loop._engage = slow_engage  # type: ignore[method-assign]
    r.start()
    try:
        assert r.run_until(r.driving, 30.0), "the runtime never drove the boat"
        r.run_for(2.0)
        assert slow, "the engage was not slowed"
        errors = r.events("step_error")
        assert errors == [], errors[0]["exception"][-300:]
        reasons = [e["reason"] for e in r.events("neutral")]
        assert "solver_failure" not in reasons, reasons
        assert len(r.events("engaged")) == 1
    finally:
        r.stop()
