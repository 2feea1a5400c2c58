"""Rover's MANUAL thrust path in the stub (firmware_bridge/sitl/vehicle.py), checked against
numbers worked out by hand from Rover's source (ARDUPILOT.md): RC scaling, PILOT_STEER_TYPE,
the skid mixer, MOT_SLEWRATE, SERVOn_FUNCTION and SERVOn ranges, then the profile's curve."""

from __future__ import annotations

import pytest

from seadrone.firmware_bridge.mavlink.ardupilot import RECOMMENDED_ARDUPILOT_PARAMS
from seadrone.firmware_bridge.mavlink.codec import mavlink2 as m
from seadrone.firmware_bridge.mavlink.mission import MissionItem
from seadrone.firmware_bridge.sitl import params as P
from seadrone.firmware_bridge.sitl.vehicle import (
    RcCalibration,
    ServoCalibration,
    norm_input_dz,
    pwm_from_angle,
    pwm_to_angle,
    skid_mix,
)

from .rover_harness import armed_manual, drive, make

DEFAULT_RC = RcCalibration(1100, 1500, 1900, 30)


def test_rc_angle_scaling_is_rovers_integer_arithmetic_with_the_dead_zone():
    # pwm_to_angle_dz_trim: 100 * (1750 - 1530) / (1900 - 1530) = 59.46 -> 59 (C truncation)
    assert pwm_to_angle(1750, DEFAULT_RC, 100) == 59
    assert pwm_to_angle(1520, DEFAULT_RC, 100) == 0  # inside RCn_DZ 30 about trim
    assert pwm_to_angle(1300, DEFAULT_RC, 100) == -45  # 100 * -170 / 370 = -45.9
    assert pwm_to_angle(2100, DEFAULT_RC, 4500) == 4500  # clamped to RCn_MAX first
    rev = RcCalibration(1100, 1500, 1900, 30, reversed=True)
    assert pwm_to_angle(1750, rev, 100) == -59
    assert norm_input_dz(1700, RcCalibration(1100, 1500, 1900, 0)) == pytest.approx(0.5)
    assert norm_input_dz(1545, DEFAULT_RC) == pytest.approx(15 / 370)


def test_skid_mixer_saturation_keeps_steering_and_gives_up_throttle():
    # output_skid_steering, MOT_STR_THR_MIX 0.5: t 0.8, s 0.5 -> s' = 0.5/1.3, t' = 1 - s'.
    left, right = skid_mix(0.5 * 4500, 80.0)
    assert left == pytest.approx(1.0)
    assert right == pytest.approx(1.0 - 2 * 0.5 / 1.3)
    assert skid_mix(0.0, -100.0) == pytest.approx((-1.0, -1.0))
    # MOT_THST_ASYM 2: reverse thrust is scaled up by the asymmetry.
    assert skid_mix(0.0, -30.0, thrust_asym=2.0) == pytest.approx((-0.6, -0.6))


def test_servo_pwm_from_the_scaled_output_is_trim_centred_and_truncated():
    cal = ServoCalibration(1000, 1500, 2000)
    assert pwm_from_angle(1000.0, 1000.0, cal) == 2000
    assert pwm_from_angle(-500.0, 1000.0, cal) == 1250
    assert pwm_from_angle(333.3, 1000.0, ServoCalibration()) == 1633  # 133.32 -> 133
    assert pwm_from_angle(100.0, 1000.0, ServoCalibration(reversed=True)) == 1460


def _recommended_stub(**extra: float):
    stub, c = make(params={**RECOMMENDED_ARDUPILOT_PARAMS, **extra})
    armed_manual(c)
    return stub, c


@pytest.mark.parametrize("port,starboard", [(1800, 1300), (1500, 1500), (1100, 1900), (1650, 1642)])
def test_recommended_parameters_put_port_and_starboard_pwm_on_the_motors(port, starboard):
    stub, c = _recommended_stub()
    drive(c, 1.0, port, starboard)
    got = stub.servo_pwm_us
    # Rover's float maths may lose a microsecond to truncation, never more.
    assert abs(got[0] - port) <= 1 and abs(got[1] - starboard) <= 1, got


def test_rovers_defaults_steer_with_rc1_and_throttle_with_rc3():
    """At Rover's defaults (PILOT_STEER_TYPE 0, SERVO1 steering 26, SERVO3 throttle 70,
    RC DZ 30, MOT_SLEWRATE 100) our port/starboard PWM moves the boat, wrongly."""
    stub, c = make()
    armed_manual(c)
    drive(c, 3.0, 1800, 1300)
    # Throttle -45 %, steering 3283 (reversed for reverse throttle, and back in
    # output_regular): SERVO1 = 1500 + 3283 * 400 / 4500, SERVO3 = 1500 - 45 * 4.
    assert stub.servo_pwm_us == (1791, 1320)
    assert stub.param("SERVO1_FUNCTION") == P.SERVO_FUNCTION_STEERING


def test_mot_slewrate_slews_only_the_common_throttle():
    stub, c = _recommended_stub(MOT_SLEWRATE=100)
    # Pure differential: throttle (L+R)/2 = 0, no slew, at once.
    drive(c, 0.1, 1900, 1100)
    assert stub.servo_pwm_us == (1900, 1100)
    drive(c, 0.5, 1500, 1500)
    # Both ahead: the common throttle climbs 100 %/s (2 % per 20 ms step).
    drive(c, 0.2, 1900, 1900)
    first = stub.servo_pwm_us
    assert 1500 < first[0] < 1900 and first[0] == first[1]
    drive(c, 1.2, 1900, 1900)
    assert stub.servo_pwm_us == (1900, 1900)


def test_disarmed_motors_sit_at_servo_trim_or_no_pulses_with_mot_safe_disarm():
    stub, c = make(params={**RECOMMENDED_ARDUPILOT_PARAMS, "SERVO1_TRIM": 1490})
    drive(c, 0.5, 1800, 1800)
    assert not stub.armed and stub.servo_pwm_us == (1490, 1500)
    stub, c = make(params={**RECOMMENDED_ARDUPILOT_PARAMS, "MOT_SAFE_DISARM": 1})
    drive(c, 0.5, 1800, 1800)
    assert stub.servo_pwm_us == (0, 0)
    assert stub.thrust_n.tolist() == [0.0, 0.0]


def test_skid_outputs_on_whichever_servos_carry_73_and_74():
    params = {
        **RECOMMENDED_ARDUPILOT_PARAMS,
        "SERVO1_FUNCTION": 0,
        "SERVO3_FUNCTION": 0,
        "SERVO5_FUNCTION": 73,
        "SERVO6_FUNCTION": 74,
    }
    stub, c = make(params=params, thruster_outputs=(5, 6))
    armed_manual(c)
    drive(c, 0.5, 1700, 1600)
    assert stub.servo_pwm_us == (1700, 1600)
    assert stub.servo_outputs[1] == 0 and stub.servo_outputs[3] == 0


def test_the_recommended_parm_file_equals_the_recommended_parameters():
    parm = P.load_parm(P.RECOMMENDED_PARM_FILE)
    assert parm.pop("FRAME_CLASS") == 2
    assert parm == P.RECOMMENDED_BOAT_PARAMS
    assert {k: v for k, v in parm.items() if k != "AIS_TYPE"} == RECOMMENDED_ARDUPILOT_PARAMS


def test_parm_files_and_firmware_names(tmp_path):
    f = tmp_path / "boat.parm"
    f.write_text("# a comment\nPILOT_STEER_TYPE 1\nSERVO1_FUNCTION,73\n\nSIM_TIDE_SPEED 0.5\n")
    assert P.parse_parm(f.read_text()) == {
        "PILOT_STEER_TYPE": 1.0,
        "SERVO1_FUNCTION": 73.0,
        "SIM_TIDE_SPEED": 0.5,
    }
    stub, _ = make(params_file=str(f))
    assert stub.param("PILOT_STEER_TYPE") == 1 and stub.param("SERVO1_FUNCTION") == 73
    with pytest.raises(P.ParmFileError):
        P.parse_parm("JUSTANAME\n")
    new, _ = make(firmware="4.7")
    assert new.param("MAV_GCS_SYSID") == 255 and new.param("MAV_SYSID") == 1
    with pytest.raises(KeyError):
        new.param("SYSID_MYGCS")
    old, _ = make(firmware="4.5")
    assert old.param("SYSID_MYGCS") == 255
    with pytest.raises(ValueError):
        make(firmware="4.7", params={"SYSID_MYGCS": 1})


def test_parameters_and_mission_survive_a_restart_in_the_storage_file(tmp_path):
    storage = str(tmp_path / "eeprom.json")
    stub, c = make(storage_file=storage)
    c.send(m.MAVLink_param_set_message(1, 1, b"MOT_SLEWRATE", 0.0, m.MAV_PARAM_TYPE_INT16))
    c.send(m.MAVLink_param_set_message(1, 1, b"RC1_DZ", 12.7, m.MAV_PARAM_TYPE_INT16))
    c.send(m.MAVLink_mission_count_message(1, 1, 1, 0))
    stub.tick()
    item = MissionItem.waypoint(0, 63.44, 10.40)
    c.send(item.to_message(1, 1))
    stub.tick()
    assert stub.param("RC1_DZ") == 13  # an integer parameter takes the value as an integer
    again, _ = make(storage_file=storage)
    assert again.param("MOT_SLEWRATE") == 0 and again.param("RC1_DZ") == 13
    assert [(i.x, i.y) for i in again.mission] == [(item.x, item.y)]
