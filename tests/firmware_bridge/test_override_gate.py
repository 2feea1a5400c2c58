"""The stub's RC-override rules (ArduPilot's): system-id gate, ignore/release values,
expiry after RC_OVERRIDE_TIME -> neutral thrust and, with FS_GCS_ENABLE, HOLD."""

from __future__ import annotations

from seadrone.firmware_bridge.mavlink.ardupilot import RoverMode
from seadrone.firmware_bridge.mavlink.codec import mavlink2 as m
from seadrone.firmware_bridge.sitl.stub import StubSettings

from .conftest import WAIT_S, quiet_world, wait_until

NEUTRAL = 1500
IGNORE = 65535


def channels(ch1: int = IGNORE, ch3: int = IGNORE) -> list[int]:
    ch = [IGNORE] * 8 + [0] * 10
    ch[0], ch[2] = ch1, ch3
    return ch


def armed_stub(stubs, gcs, source_system: int = 255, **params: float):
    settings = StubSettings(params={"RC1_DZ": 0, "RC3_DZ": 0, **params})
    stub, port = stubs.udp(quiet_world(), settings)
    conn = gcs(port, source_system=source_system)
    conn.mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=WAIT_S) is not None
    assert stub.armed and stub.mode == RoverMode.MANUAL
    return stub, conn


def test_override_from_the_gcs_sysid_drives_port_on_1_and_starboard_on_3(stubs, gcs):
    stub, conn = armed_stub(stubs, gcs)
    conn.mav.rc_channels_override_send(1, 1, *channels(1800, 1300))
    assert wait_until(lambda: stub.servo_pwm_us == (1800, 1300))
    servo = None
    while servo is None or servo.servo1_raw != 1800:
        servo = conn.recv_match(type="SERVO_OUTPUT_RAW", blocking=True, timeout=WAIT_S)
        assert servo is not None
    assert servo.servo3_raw == 1300
    # Forward port, reverse starboard: the thrusters obey the profile's curve (with lag).
    assert wait_until(lambda: stub.thrust_n[0] > 100.0 and stub.thrust_n[1] < -10.0)


def test_override_from_a_wrong_sysid_is_refused(stubs, gcs):
    stub, conn = armed_stub(stubs, gcs, source_system=42)
    for _ in range(5):
        conn.mav.rc_channels_override_send(1, 1, *channels(1900, 1900))
    assert wait_until(lambda: stub.counters.overrides_wrong_sysid >= 5)
    assert stub.counters.overrides_accepted == 0
    assert stub.servo_pwm_us == (NEUTRAL, NEUTRAL)


def test_override_for_another_vehicle_is_refused(stubs, gcs):
    stub, conn = armed_stub(stubs, gcs)
    conn.mav.rc_channels_override_send(7, 1, *channels(1900, 1900))
    assert wait_until(lambda: stub.counters.overrides_wrong_target == 1)
    assert stub.servo_pwm_us == (NEUTRAL, NEUTRAL)


def test_65535_keeps_a_channel_and_0_releases_it(stubs, gcs):
    stub, conn = armed_stub(stubs, gcs)
    conn.mav.rc_channels_override_send(1, 1, *channels(1800, 1700))
    assert wait_until(lambda: stub.servo_pwm_us == (1800, 1700))
    conn.mav.rc_channels_override_send(1, 1, *channels(IGNORE, 1200))
    assert wait_until(lambda: stub.servo_pwm_us == (1800, 1200))
    conn.mav.rc_channels_override_send(1, 1, *channels(0, IGNORE))
    assert wait_until(lambda: stub.servo_pwm_us == (NEUTRAL, 1200))
    assert stub.counters.override_timeouts == 0  # a release is not a failsafe


def test_override_expiry_gives_neutral_and_hold_with_fs_gcs_enabled(stubs, gcs):
    stub, conn = armed_stub(stubs, gcs, RC_OVERRIDE_TIME=0.5, FS_GCS_ENABLE=1)
    conn.mav.rc_channels_override_send(1, 1, *channels(1800, 1800))
    assert wait_until(lambda: stub.servo_pwm_us == (1800, 1800))
    assert wait_until(lambda: stub.mode == RoverMode.HOLD)
    assert stub.servo_pwm_us == (NEUTRAL, NEUTRAL)
    assert stub.counters.override_timeouts == 1
    # In HOLD a fresh override does not move the boat.
    conn.mav.rc_channels_override_send(1, 1, *channels(1800, 1800))
    assert wait_until(lambda: stub.counters.overrides_accepted == 2)
    assert stub.servo_pwm_us == (NEUTRAL, NEUTRAL)


def test_override_expiry_without_fs_gcs_gives_neutral_and_keeps_the_mode(stubs, gcs):
    stub, conn = armed_stub(stubs, gcs, RC_OVERRIDE_TIME=0.5)
    conn.mav.rc_channels_override_send(1, 1, *channels(1800, 1800))
    assert wait_until(lambda: stub.servo_pwm_us == (1800, 1800))
    assert wait_until(lambda: stub.counters.override_timeouts == 1)
    assert stub.servo_pwm_us == (NEUTRAL, NEUTRAL)
    assert stub.mode == RoverMode.MANUAL


def test_rc_override_time_zero_disables_overrides(stubs, gcs):
    stub, conn = armed_stub(stubs, gcs, RC_OVERRIDE_TIME=0)
    conn.mav.rc_channels_override_send(1, 1, *channels(1800, 1800))
    assert wait_until(lambda: stub.counters.overrides_disabled == 1)
    assert stub.servo_pwm_us == (NEUTRAL, NEUTRAL)


def test_thrusters_only_move_when_armed_and_in_manual(stubs, gcs):
    stub, conn = armed_stub(stubs, gcs, RC_OVERRIDE_TIME=-1)
    conn.mav.command_long_send(
        1,
        1,
        m.MAV_CMD_DO_SET_MODE,
        0,
        m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        RoverMode.GUIDED,
        0,
        0,
        0,
        0,
        0,
    )
    assert wait_until(lambda: stub.mode == RoverMode.GUIDED)
    conn.mav.rc_channels_override_send(1, 1, *channels(1800, 1800))
    assert wait_until(lambda: stub.counters.overrides_accepted == 1)
    assert stub.servo_pwm_us == (NEUTRAL, NEUTRAL)
    conn.set_mode("MANUAL")
    assert wait_until(lambda: stub.servo_pwm_us == (1800, 1800))
    conn.mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
    assert wait_until(lambda: not stub.armed)
    assert wait_until(lambda: stub.servo_pwm_us == (NEUTRAL, NEUTRAL))


def test_gcs_heartbeat_loss_switches_to_hold_with_fs_gcs_enabled(stubs, gcs):
    stub, conn = armed_stub(stubs, gcs, FS_GCS_ENABLE=1, FS_GCS_TIMEOUT=2.0, RC_OVERRIDE_TIME=-1)
    # The test GCS stopped sending heartbeats after connecting.
    assert wait_until(lambda: stub.mode == RoverMode.HOLD)
    assert stub.counters.gcs_failsafes == 1
