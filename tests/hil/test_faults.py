"""The runtime process (`seadrone run --sim-arm`) against the stub over a pty, with faults.

Each test starts the runtime towards a far goal, waits until it drives the boat, then breaks
something and checks what reaches the thrusters (the stub's end of the line and its servos).

`make test` runs the faults that need a real process (SIGKILL, SIGTERM's handler); the
telemetry pause and the line cut run in lockstep there (test_lockstep_faults.py) and in real
time here with ``make hil`` (``hil_full``).
"""

from __future__ import annotations

import signal
import time

import pytest

from seadrone.firmware_bridge.mavlink.ardupilot import RoverMode

from .conftest import WAIT_S, wait_until

pytestmark = pytest.mark.hil

#: The design's limit from telemetry stopping to neutral on the wire.
STALE_TO_NEUTRAL_S = 0.5


def _neutral(o, neutral_us: int) -> bool:
    return o.port_us == neutral_us and o.starboard_us == neutral_us


def test_runtime_killed_mid_run_stub_override_timeout_brings_thrust_to_neutral(rig):
    r = rig()
    r.wait_driving()
    n = r.neutral_us
    assert wait_until(lambda: r.stub.servo_pwm_us != (n, n))
    r.proc.send_signal(signal.SIGKILL)
    r.proc.wait(timeout=WAIT_S)
    killed_stub_s = r.stub.time_s
    override_time_s = r.stub.param("RC_OVERRIDE_TIME")
    assert override_time_s == 0.5  # as DESIGN.md recommends; the rig's stub is set up so
    assert wait_until(lambda: r.stub.servo_pwm_us == (n, n), timeout_s=5.0)
    # Measured on the stub's own clock, which is the one its timeout runs on: from the
    # kill (the last override arrived just before it) to neutral on the servos.
    neutral_after_s = r.stub.time_s - killed_stub_s
    print(f"killed -> neutral servos after {neutral_after_s:.3f} s of stub time")
    assert neutral_after_s <= override_time_s + 0.1, neutral_after_s
    assert r.stub.counters.override_timeouts >= 1
    # Rover: the radio failsafe (no RC input for 0.5 s) zeroed the input; FS_TIMEOUT later
    # its FS_ACTION is HOLD.
    assert wait_until(lambda: r.stub.mode == RoverMode.HOLD, timeout_s=5.0)


@pytest.mark.hil_full
def test_telemetry_stops_runtime_commands_neutral_within_half_a_second_and_recovers(rig):
    r = rig()
    r.wait_driving()
    time.sleep(1.0)
    n = r.neutral_us
    r.line.paused = True
    paused_s = time.monotonic()
    assert wait_until(
        lambda: any(_neutral(o, n) for o in r.line.overrides_since(paused_s)), timeout_s=5.0
    )
    first_neutral = next(o for o in r.line.overrides_since(paused_s) if _neutral(o, n))
    stale_to_neutral_s = first_neutral.received_s - paused_s
    print(f"telemetry stopped -> neutral on the wire after {stale_to_neutral_s:.3f} s")
    assert stale_to_neutral_s <= STALE_TO_NEUTRAL_S
    time.sleep(1.0)  # still silent, but shorter than the 3 s after which the link is "lost"
    assert all(_neutral(o, n) for o in r.line.overrides_since(first_neutral.received_s))
    r.line.paused = False
    resumed_s = time.monotonic()
    assert wait_until(
        lambda: any(not _neutral(o, n) for o in r.line.overrides_since(resumed_s)),
        timeout_s=5.0,
    )
    back = next(o for o in r.line.overrides_since(resumed_s) if not _neutral(o, n))
    print(f"telemetry back -> thrust again after {back.received_s - resumed_s:.3f} s")
    assert r.proc.poll() is None
    reasons = [e["reason"] for e in r.events("neutral")]
    assert "stale_telemetry" in reasons
    assert r.events("resumed")[-1]["after"] == "stale_telemetry"


@pytest.mark.hil_full
def test_serial_link_cut_and_restored_runtime_reconnects_without_restarting(rig):
    r = rig()
    r.wait_driving()
    n = r.neutral_us
    pid = r.proc.pid
    r.line.cut()
    r.wait_event("link", timeout_s=10.0)  # the first "link" event is the loss
    time.sleep(1.5)  # gone for a while: the stub's override times out (HOLD)
    assert r.stub.servo_pwm_us == (n, n)
    r.line.restore()
    restored_s = time.monotonic()
    assert wait_until(
        lambda: any(not _neutral(o, n) for o in r.line.overrides_since(restored_s)),
        timeout_s=30.0,
    ), "\n".join(r.out.lines[-15:])
    back = next(o for o in r.line.overrides_since(restored_s) if not _neutral(o, n))
    print(f"line restored -> thrust again after {back.received_s - restored_s:.3f} s")
    assert r.proc.poll() is None and r.proc.pid == pid
    assert [e["up"] for e in r.events("link")][:2] == [False, True]
    assert r.stub.mode == RoverMode.MANUAL  # --sim-arm re-armed after the reconnection
    assert r.stop() == 0
    link = r.events("summary")[-1]["link"]
    assert link["transport_losses"] >= 1 and link["transport_opens"] >= 2
    assert r.events("summary")[-1]["vehicle_setups"] >= 2


def test_sigterm_sends_neutral_then_release_and_exits_cleanly_with_logged_reason(rig):
    r = rig()
    r.wait_driving()
    n = r.neutral_us
    sent_s = time.monotonic()
    r.proc.send_signal(signal.SIGTERM)
    assert r.proc.wait(timeout=WAIT_S) == 0
    assert wait_until(lambda: any(o.port_us == 0 for o in r.line.overrides_since(sent_s)), 5.0)
    after = r.line.overrides_since(sent_s)
    last_two = [(o.port_us, o.starboard_us) for o in after[-2:]]
    assert last_two == [(n, n), (0, 0)]  # neutral, then channels released to the radio
    r.out.join(5.0)
    shutdown = r.events("shutdown")[-1]
    assert shutdown["reason"] == "SIGTERM"
    assert shutdown["neutral_sent"] and shutdown["released"]
    summary = r.events("summary")[-1]
    assert summary["exit_reason"] == "SIGTERM"
