"""Faults against the real runtime (ControlLoop, Link, VehicleSession) and the stub in
lockstep (runtime/evaluation/lockstep.py): simulated time, deterministic, seconds of wall
time. Moved here from the real-time pty runs of test_faults.py (telemetry paused, line cut
and restored, SIGTERM); the SIGKILL fault needs a process and stays there.

Every time below is the stub's (simulated) clock, the one its failsafes run on.
"""

from __future__ import annotations

import pytest

from seadrone.firmware_bridge.mavlink.ardupilot import RoverMode

#: The design's limit from telemetry stopping to neutral on the wire.
STALE_TO_NEUTRAL_S = 0.5


@pytest.fixture
def lockstep_rig(driving_rig):
    return lambda **safety: driving_rig(safety_overrides=safety)


def _neutral(o, n: int) -> bool:
    return o.port_us == n and o.starboard_us == n


def test_set_up_and_arming_are_neutral_with_their_own_reasons_not_link_lost(lockstep_rig):
    r = lockstep_rig()
    neutral = [(e["reason"], e["detail"]) for e in r.events("neutral")]
    assert ("vehicle_setup", "vehicle set-up in progress") in neutral, neutral
    assert all(reason != "link_lost" for reason, _ in neutral if "set-up" in _), neutral
    assert r.events("vehicle_setup")[0]["ok"] is True


def test_telemetry_stops_runtime_commands_neutral_within_half_a_second_and_recovers(
    lockstep_rig,
):
    r = lockstep_rig()
    n = r.config.vehicle.profile.pwm.neutral_us
    r.run_for(1.0)
    r.line.paused = True
    paused_s = r.stub.time_s
    assert r.run_until(lambda: any(_neutral(o, n) for o in r.line.overrides_since(paused_s)), 5)
    first = next(o for o in r.line.overrides_since(paused_s) if _neutral(o, n))
    stale_to_neutral_s = first.stub_s - paused_s
    print(f"telemetry stopped -> neutral on the wire after {stale_to_neutral_s:.3f} s")
    assert stale_to_neutral_s <= STALE_TO_NEUTRAL_S
    r.run_for(1.0)  # still silent, but shorter than the 3 s after which the link is "lost"
    assert all(_neutral(o, n) for o in r.line.overrides_since(first.stub_s))
    r.line.paused = False
    resumed_s = r.stub.time_s
    assert r.run_until(
        lambda: any(not _neutral(o, n) for o in r.line.overrides_since(resumed_s)), 5.0
    )
    reasons = [e["reason"] for e in r.events("neutral")]
    assert "stale_telemetry" in reasons
    assert r.events("resumed")[-1]["after"] == "stale_telemetry"


def test_serial_link_cut_and_restored_runtime_reconnects_without_restarting(lockstep_rig):
    r = lockstep_rig()
    n = r.config.vehicle.profile.pwm.neutral_us
    loop = r.loop
    r.line.cut = True
    assert r.run_until(lambda: bool(r.events("link")), 10.0)  # the first "link" event: loss
    r.run_for(1.5)  # gone for a while: the stub's override times out (HOLD)
    assert r.stub.servo_pwm_us == (n, n)
    assert r.stub.mode == RoverMode.HOLD
    r.line.cut = False
    restored_s = r.stub.time_s
    assert r.run_until(
        lambda: any(not _neutral(o, n) for o in r.line.overrides_since(restored_s)), 30.0
    )
    assert r.loop is loop
    assert [e["up"] for e in r.events("link")][:2] == [False, True]
    assert r.stub.mode == RoverMode.MANUAL  # --sim-arm re-armed after the reconnection
    r.stop()
    s = r.summary()
    assert s["link"]["transport_losses"] >= 1 and s["link"]["transport_opens"] >= 2
    assert s["vehicle_setups"] >= 2


def test_sigterm_sends_neutral_then_release_with_logged_reason(lockstep_rig):
    r = lockstep_rig()
    n = r.config.vehicle.profile.pwm.neutral_us
    sent_s = r.stub.time_s
    r.stop("SIGTERM")
    after = r.line.overrides_since(sent_s)
    assert [(o.port_us, o.starboard_us) for o in after[-2:]] == [(n, n), (0, 0)]
    shutdown = r.events("shutdown")[-1]
    assert shutdown["reason"] == "SIGTERM"
    assert shutdown["neutral_sent"] and shutdown["released"]
    assert r.summary("SIGTERM")["exit_reason"] == "SIGTERM"
    assert r.stub.servo_pwm_us == (n, n)


def test_vehicle_lost_and_back_is_link_lost_then_set_up_again(lockstep_rig):
    """The stub goes silent for longer than the vehicle timeout (as a rebooting control
    unit does) while the line stays: neutral for a lost link, then a new set-up."""
    r = lockstep_rig()
    r.line.paused = True
    r.run_for(r.config.link.vehicle_timeout_s + 1.0)
    assert [e["alive"] for e in r.events("vehicle")][-1] is False
    assert "link_lost" in [e["reason"] for e in r.events("neutral")]
    r.line.paused = False
    assert r.run_until(lambda: r.session.setups >= 2 and r.driving(), 20.0)
