"""Thrust -> PWM through the thruster curve, and the guard that is the only path to the wire."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from seadrone.firmware_bridge.mavlink.actuators import (
    RC_IGNORE,
    NeutralReason,
    ThrustCommander,
    guard,
    rc_override_message,
)
from seadrone.firmware_bridge.mavlink.codec import Codec, mavlink2
from seadrone.firmware_bridge.vessel.profile import load_profile

deterministic = settings(derandomize=True, deadline=None, database=None, max_examples=400)
PROFILES = [load_profile("wamv"), load_profile("thesis")]


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.name)
def test_pwm_is_monotone_in_thrust(profile):
    lo, hi = profile.thrust_limits_n
    thrusts = np.linspace(lo, hi, 801)
    pwms = [guard(t, t, profile).port_us for t in thrusts]
    assert all(b >= a for a, b in zip(pwms, pwms[1:], strict=False))
    assert pwms[0] == profile.pwm.min_us
    assert pwms[-1] == profile.pwm.max_us
    assert guard(0.0, 0.0, profile).port_us == profile.pwm.neutral_us


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.name)
def test_curve_inverse_reproduces_thrust_within_half_a_newton(profile):
    curve = profile.curve
    lo, hi = profile.thrust_limits_n
    # The VRX forward branch starts at ~1.2 N just above its +-0.01 dead band, so thrusts
    # in (0, that) are not attainable; outside that gap the inverse must be within 0.5 N.
    gap_top_n = curve.thrust_n(0.01 + 1e-9)
    for t in np.linspace(lo, hi, 801):
        got = curve.thrust_n(curve.command(float(t)))
        if 0.0 < t < gap_top_n:
            assert 0.0 <= got <= gap_top_n
        else:
            assert got == pytest.approx(t, abs=0.5)


def test_thrust_map_is_not_the_linear_guess():
    # Regression for the thesis code's linear thrust->command scaling: on the VRX curve half
    # the maximum forward thrust is clearly not at half the command range.
    profile = PROFILES[0]
    _, hi = profile.thrust_limits_n
    linear_cmd = 0.5
    assert abs(profile.curve.command(0.5 * hi) - linear_cmd) > 0.02


def test_guard_refuses_nan_inf_and_far_out_of_range_with_a_reason():
    profile = PROFILES[0]
    lo, hi = profile.thrust_limits_n
    for bad in (math.nan, math.inf, -math.inf, hi + 50.0, lo - 50.0, "12", None):
        out = guard(bad, 10.0, profile)  # type: ignore[arg-type]
        assert out.reason is NeutralReason.INVALID_INPUT
        assert (out.port_us, out.starboard_us) == (profile.pwm.neutral_us,) * 2
        assert out.detail


def test_guard_saturates_rounding_overshoot():
    profile = PROFILES[0]
    _, hi = profile.thrust_limits_n
    out = guard(hi + 0.5, hi, profile)
    assert out.reason is None
    assert out.port_us == profile.pwm.max_us


@pytest.mark.parametrize("reason", list(NeutralReason))
def test_every_neutral_reason_gives_neutral_pwm(reason):
    profile = PROFILES[0]
    out = guard(100.0, 100.0, profile, reason)
    assert out.neutral and out.reason is reason
    assert out.port_us == out.starboard_us == profile.pwm.neutral_us


def test_override_puts_port_on_channel_1_and_starboard_on_channel_3():
    profile = PROFILES[0]
    msg = rc_override_message(guard(100.0, -50.0, profile), 1, 1)
    assert msg.chan1_raw > profile.pwm.neutral_us > msg.chan3_raw
    for i in (2, 4, 5, 6, 7, 8):
        assert getattr(msg, f"chan{i}_raw") == RC_IGNORE
    for i in range(9, 19):
        assert getattr(msg, f"chan{i}_raw") == 0


finite_or_not = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-300.0, 300.0),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 1e308, -1e308, 5e-324]),
)


@deterministic
@given(
    finite_or_not, finite_or_not, st.sampled_from([None, *NeutralReason]), st.sampled_from(PROFILES)
)
def test_no_nan_inf_or_out_of_range_value_ever_reaches_the_encoded_message(
    port, starboard, reason, profile
):
    codec = Codec(255, 191)
    frame = codec.encode(rc_override_message(guard(port, starboard, profile, reason), 1, 1))
    decoded = Codec(1, 1).decode(frame)
    assert len(decoded) == 1 and decoded[0].get_type() == "RC_CHANNELS_OVERRIDE"
    msg = decoded[0]
    for value in (msg.chan1_raw, msg.chan3_raw):
        assert profile.pwm.min_us <= value <= profile.pwm.max_us
    if reason is not None or not (math.isfinite(port) and math.isfinite(starboard)):
        assert msg.chan1_raw == msg.chan3_raw == profile.pwm.neutral_us
    assert [getattr(msg, f"chan{i}_raw") for i in (2, 4, 5, 6, 7, 8)] == [RC_IGNORE] * 6


class Recorder:
    def __init__(self) -> None:
        self.sent: list = []

    def send(self, msg) -> bool:
        self.sent.append(msg)
        return True


class Gate:
    def __init__(self, alive: bool = True, armed: bool = True, custom_mode: int = 0) -> None:
        self.alive, self.armed, self.custom_mode = alive, armed, custom_mode


@pytest.mark.parametrize(
    ("gate", "reason"),
    [
        (Gate(alive=False), NeutralReason.LINK_LOST),
        (Gate(armed=False), NeutralReason.DISARMED),
        (Gate(custom_mode=4), NeutralReason.WRONG_MODE),
        (Gate(), None),
    ],
)
def test_commander_turns_vehicle_state_into_neutral_reasons(gate, reason, caplog):
    profile = PROFILES[0]
    rec = Recorder()
    commander = ThrustCommander(rec, profile)
    out = commander.send_thrust(80.0, 80.0, gate=gate)
    assert out.reason is reason
    assert rec.sent[-1].get_type() == "RC_CHANNELS_OVERRIDE"
    if reason is not None:
        assert reason.value in caplog.text
        assert rec.sent[-1].chan1_raw == profile.pwm.neutral_us


def test_commander_logs_a_reason_once_not_every_step(caplog):
    rec = Recorder()
    commander = ThrustCommander(rec, PROFILES[0])
    for _ in range(10):
        commander.send_neutral(NeutralReason.STALE_TELEMETRY)
    assert caplog.text.count("stale telemetry") == 1
    assert len(rec.sent) == 10


def test_release_sends_zero_on_thrust_channels_only():
    rec = Recorder()
    ThrustCommander(rec, PROFILES[0]).release()
    msg = rec.sent[-1]
    assert msg.chan1_raw == msg.chan3_raw == 0
    assert msg.chan2_raw == RC_IGNORE
    assert msg.get_type() == mavlink2.MAVLink_rc_channels_override_message.msgname
