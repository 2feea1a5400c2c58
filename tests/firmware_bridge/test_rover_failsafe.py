"""Override expiry and Rover's radio / GCS failsafes at the stub's motor outputs, on a boat
without an RC receiver unless a test gives it one. The stub is ticked in-process: stub time
is the only clock, so the measured times are the stub's (Rover's) own."""

from __future__ import annotations

from seadrone.firmware_bridge.mavlink.ardupilot import RECOMMENDED_ARDUPILOT_PARAMS, RoverMode

from .rover_harness import armed_manual, drive, make

#: The issue's requirement: motors neutral within this long after the companion dies.
NEUTRAL_WITHIN_S = 1.5


def _time_to_neutral(stub, limit_s: float = 20.0) -> float | None:
    trim = (int(stub.param("SERVO1_TRIM")), int(stub.param("SERVO3_TRIM")))
    start = stub.time_s
    while stub.time_s - start < limit_s:
        stub.tick()
        if stub.servo_pwm_us == trim:  # the ESCs' command (their thrust then decays with lag)
            return stub.time_s - start
    return None


def test_companion_dies_recommended_parameters_neutral_within_1_5_s_then_hold():
    stub, c = make(params=dict(RECOMMENDED_ARDUPILOT_PARAMS))
    armed_manual(c)
    drive(c, 3.0, 1900, 1750)  # full ahead, turning: the worst case for a slewed throttle
    assert stub.servo_pwm_us == (1900, 1750)
    # The companion dies: no overrides, no heartbeats from now on.
    neutral_s = _time_to_neutral(stub)
    print(f"companion dead -> motors neutral (servo outputs) after {neutral_s} s")
    assert neutral_s is not None and neutral_s <= NEUTRAL_WITHIN_S
    # The radio failsafe (no new RC input for 0.5 s) zeroes the pilot input at once, ...
    assert neutral_s <= 0.5 + 2 * stub.settings.physics_step_s
    # ... and FS_TIMEOUT later FS_ACTION (Hold) changes the mode and clears the overrides.
    c.tick_for(RECOMMENDED_ARDUPILOT_PARAMS["FS_TIMEOUT"] + 0.1)
    assert stub.mode == RoverMode.HOLD
    assert [t for _, t in stub.failsafe_events] == ["Radio Failsafe"]
    # A companion that comes back finds HOLD: overrides do not move the boat until MANUAL.
    drive(c, 1.0, 1900, 1900)
    assert stub.servo_pwm_us == (1500, 1500)


def test_without_a_receiver_an_expired_override_stays_on_the_motors():
    """FS_THR_ENABLE 0 and no GCS failsafe: RC_OVERRIDE_TIME expires, but a Rover that has
    never seen a receiver keeps the last override PWM: the boat goes on at full thrust."""
    stub, c = make(params={**RECOMMENDED_ARDUPILOT_PARAMS, "FS_THR_ENABLE": 0, "FS_GCS_ENABLE": 0})
    armed_manual(c)
    drive(c, 1.0, 1800, 1700)
    c.tick_for(10.0)
    assert stub.counters.override_timeouts >= 2  # RC1 and RC3 expired ...
    assert stub.servo_pwm_us == (1800, 1700)  # ... and still drive the motors
    assert stub.mode == RoverMode.MANUAL and stub.thrust_n[0] > 100


def test_with_a_receiver_an_expired_override_returns_to_the_receivers_pwm():
    stub, c = make(
        params={**RECOMMENDED_ARDUPILOT_PARAMS, "FS_GCS_ENABLE": 0},
        rc_receiver={1: 1500, 3: 1500},
    )
    armed_manual(c)
    drive(c, 1.0, 1800, 1700)
    assert stub.servo_pwm_us == (1800, 1700)
    t = _time_to_neutral(stub)
    assert t is not None and abs(t - RECOMMENDED_ARDUPILOT_PARAMS["RC_OVERRIDE_TIME"]) < 0.1
    c.tick_for(5.0)
    assert stub.mode == RoverMode.MANUAL  # the receiver is there: no radio failsafe


def test_defaults_slew_the_stop_and_take_the_radio_failsafe_to_hold_after_2_s():
    """Rover's defaults with two paddles: FS_THR_ENABLE 1 still zeroes the input at 0.5 s,
    but MOT_SLEWRATE 100 ramps full throttle down over a second."""
    params = {"PILOT_STEER_TYPE": 1, "SERVO1_FUNCTION": 73, "SERVO3_FUNCTION": 74}
    stub, c = make(params=params)
    armed_manual(c)
    drive(c, 3.0, 1900, 1900)
    assert stub.servo_pwm_us == (1900, 1900)
    t = _time_to_neutral(stub)
    assert t is not None and 1.3 <= t <= 1.6, t
    c.tick_for(0.6)
    assert stub.mode == RoverMode.HOLD  # 0.5 s + FS_TIMEOUT 1.5 s


def test_gcs_failsafe_after_fs_gcs_timeout_counts_overrides_as_contact():
    params = {**RECOMMENDED_ARDUPILOT_PARAMS, "FS_THR_ENABLE": 0, "RC_OVERRIDE_TIME": -1}
    stub, c = make(params=params)
    armed_manual(c)
    # Overrides without heartbeats: contact all the same.
    for _ in range(60):
        c.override(1600, 1600)
        c.tick_for(0.1)
    assert stub.mode == RoverMode.MANUAL and stub.counters.gcs_failsafes == 0
    c.tick_for(params["FS_GCS_TIMEOUT"] + params["FS_TIMEOUT"] + 0.2)
    assert stub.mode == RoverMode.HOLD and stub.counters.gcs_failsafes == 1
    assert stub.servo_pwm_us == (1500, 1500)


def test_a_receiverless_rover_boots_into_the_radio_failsafe():
    """No RC input at all since boot: the radio failsafe is on from 0.5 s, HOLD after
    FS_TIMEOUT (as a real receiver-less Rover shows "Radio Failsafe" after boot)."""
    stub, c = make()
    c.tick_for(2.1)
    assert stub.mode == RoverMode.HOLD
    assert [t for _, t in stub.failsafe_events] == ["Radio Failsafe"]
    # Overrides clear it; MANUAL can then be set and stays.
    armed_manual(c)
    drive(c, 3.0, 1500, 1500)
    assert stub.mode == RoverMode.MANUAL


def test_no_rc_input_ever_and_no_radio_failsafe_is_full_reverse_on_two_paddles():
    """radio_in starts at 0; norm_input_dz(0) clamps to -1 (it does not clamp radio_in to
    RCn_MIN first). Only FS_THR_ENABLE (0 < FS_THR_VALUE 910) stands between that and the
    motors."""
    stub, c = make(params={**RECOMMENDED_ARDUPILOT_PARAMS, "FS_THR_ENABLE": 0})
    c.heartbeat()
    c.arm()
    c.set_mode(RoverMode.MANUAL)
    c.tick_for(1.0)
    assert stub.armed and stub.servo_pwm_us == (1100, 1100)
    safe, c2 = make(params=dict(RECOMMENDED_ARDUPILOT_PARAMS))
    c2.arm()
    c2.set_mode(RoverMode.MANUAL)
    c2.tick_for(1.0)
    assert safe.servo_pwm_us == (1500, 1500)
