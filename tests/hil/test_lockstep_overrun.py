"""Always something on the wire (issue 13 item 2), in lockstep: an overrunning or failing
step still refreshes the override at the control period, the last solved plan is replayed
decaying for at most ``[safety] fallback_horizon_s`` (1 s), then neutral; non-finite input
is neutral at once.

A slow solve is injected by waiting on the rig's clock inside ``solve`` (simulated time
passes, the stub and the sender thread run meanwhile, exactly as a slow Ipopt call lets
wall time pass on the boat). Every time below is the stub's clock.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from seadrone.runtime.evaluation.lockstep import LockstepRig

PERIOD_S = 0.1
HORIZON_S = 1.0
#: The sender steps in 1.25 periods after the loop's last write; lockstep steps are 0.02 s.
MAX_GAP_S = 0.15


@pytest.fixture
def rig(driving_rig):
    return driving_rig(settle_s=2.0)


class _Injected:
    """Wraps the rig's solver: ``delay_s`` of clock time per solve, or a failure, or NaN."""

    def __init__(self, rig: LockstepRig) -> None:
        self.rig = rig
        self.solver = rig.solver
        self.original = rig.solver.solve
        self.delay_s = 0.0
        self.fail = False
        self.nan = False
        self.started_s: list[float] = []
        rig.solver.solve = self  # type: ignore[method-assign]

    def __call__(self, state, *args, **kwargs):
        if self.delay_s:
            self.started_s.append(self.rig.stub.time_s)
            self.rig.clock.sleep(self.delay_s)
        if self.fail:
            self.started_s.append(self.rig.stub.time_s)
            elapsed_s = kwargs.get("elapsed_s", args[-1])
            return self.solver._fallback(elapsed_s, "injected", time.perf_counter(), 1, 2)
        if self.nan:
            self.started_s.append(self.rig.stub.time_s)
            state = np.array(state, dtype=float)
            state[5] = np.nan
        return self.original(state, *args, **kwargs)


def _neutral(rig, o) -> bool:
    n = rig.config.vehicle.profile.pwm.neutral_us
    return o.port_us == n and o.starboard_us == n


def _gaps(overrides) -> list[float]:
    return [b.stub_s - a.stub_s for a, b in zip(overrides, overrides[1:], strict=False)]


def test_steps_of_350_ms_still_refresh_the_override_at_10_hz_with_thrust(rig):
    inj = _Injected(rig)
    inj.delay_s = 0.35  # 3.5 control periods per step, for 3 s
    t0 = rig.stub.time_s
    rig.run_for(3.0)
    inj.delay_s = 0.0
    window = [o for o in rig.line.overrides_since(t0 + 0.2) if o.stub_s <= t0 + 3.0]
    gaps = _gaps(window)
    rate_hz = (len(window) - 1) / (window[-1].stub_s - window[0].stub_s)
    print(f"overrunning steps: {rate_hz:.2f} Hz, max gap {max(gaps):.3f} s")
    assert max(gaps) <= MAX_GAP_S
    assert rate_hz >= 9.0
    assert sum(not _neutral(rig, o) for o in window) >= 0.9 * len(window)  # replay, not neutral
    assert rig.loop.sender.replays >= 15
    assert rig.events("overrun")
    assert rig.loop.summary("x")["deadline_misses"] >= 5


def test_a_step_stuck_for_3_s_replays_then_goes_neutral_within_the_horizon_at_10_hz(rig):
    inj = _Injected(rig)
    inj.delay_s = 3.0
    t0 = rig.stub.time_s
    rig.run_until(lambda: bool(inj.started_s), 1.0)  # the stuck step runs inside this
    inj.delay_s = 0.0
    stall_s = inj.started_s[0]
    during = [o for o in rig.line.overrides_since(stall_s) if o.stub_s <= stall_s + 3.0]
    gaps = _gaps(during)
    first_neutral = next(o for o in during if _neutral(rig, o))
    to_neutral_s = first_neutral.stub_s - stall_s
    print(
        f"stuck step: {len(during)} overrides in 3 s, max gap {max(gaps):.3f} s, "
        f"neutral {to_neutral_s:.3f} s after the step began"
    )
    assert max(gaps) <= MAX_GAP_S
    assert len(during) >= 29
    assert to_neutral_s <= HORIZON_S + 0.02
    assert not _neutral(rig, during[0])  # replayed first (decaying), not neutral at once
    assert all(_neutral(rig, o) for o in during if o.stub_s >= first_neutral.stub_s)
    reasons = [e["reason"] for e in rig.events("neutral")]
    assert "step_overrun" in reasons
    # The step that finished 3 s late does not send its stale plan; the next one drives.
    resumed_s = rig.stub.time_s
    assert rig.run_until(
        lambda: any(not _neutral(rig, o) for o in rig.line.overrides_since(resumed_s)), 2.0
    )
    assert t0 <= stall_s


def test_failed_solves_replay_the_last_plan_decaying_for_at_most_1_s_then_neutral(rig):
    inj = _Injected(rig)
    inj.fail = True
    rig.run_for(3.0)
    inj.fail = False
    first_fail_s = inj.started_s[0]
    after = [o for o in rig.line.overrides_since(first_fail_s) if o.stub_s <= first_fail_s + 3.0]
    first_neutral = next(o for o in after if _neutral(rig, o))
    # the last solved plan was one period before the first failed step
    to_neutral_s = first_neutral.stub_s - (first_fail_s - PERIOD_S)
    print(f"failed solves: neutral {to_neutral_s:.3f} s after the last solved plan")
    assert to_neutral_s <= HORIZON_S + 0.02
    assert all(_neutral(rig, o) for o in after if o.stub_s >= first_neutral.stub_s)
    assert max(_gaps(after)) <= MAX_GAP_S
    neutral = [e for e in rig.events("neutral") if e["reason"] == "solver_failure"]
    assert neutral and "fallback horizon" in neutral[-1]["detail"]


def test_non_finite_input_is_neutral_at_once(rig):
    inj = _Injected(rig)
    inj.nan = True
    rig.run_for(0.5)
    inj.nan = False
    first_s = inj.started_s[0]
    after = rig.line.overrides_since(first_s)
    assert _neutral(rig, after[0]), after[:3]
    assert all(_neutral(rig, o) for o in after if o.stub_s <= first_s + 0.45)
    neutral = [e for e in rig.events("neutral") if e["reason"] == "solver_failure"]
    assert neutral and "invalid input" in neutral[-1]["detail"]
