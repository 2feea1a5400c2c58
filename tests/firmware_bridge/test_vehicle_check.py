"""The vehicle check before driving (issue 12 item 2, firmware_bridge/mavlink/vehicle_check.py):
Rover's parameters -> one verdict per parameter, naming the value found, the value needed
and why. Read from the stub over MAVLink (PARAM_REQUEST_READ, in process) as the session and
``doctor`` read them, and judged directly for the rules."""

from __future__ import annotations

import pytest

from seadrone.firmware_bridge.mavlink.ardupilot import RECOMMENDED_ARDUPILOT_PARAMS
from seadrone.firmware_bridge.mavlink.codec import mavlink2
from seadrone.firmware_bridge.mavlink.vehicle_check import (
    Severity,
    check_over_link,
    check_vehicle_params,
    params_needed,
    rc_scaling_error,
    read_and_check,
)
from seadrone.firmware_bridge.sitl.params import RECOMMENDED_BOAT_PARAMS, rover_parameters
from seadrone.firmware_bridge.sitl.stub import StubSettings
from seadrone.firmware_bridge.vessel.profile import load_profile

from .conftest import LOOPBACK, WAIT_S
from .rover_harness import Companion, make

PWM = load_profile("wamv").pwm


def stub_get(c: Companion):
    """``get(name)`` over MAVLink: PARAM_REQUEST_READ, the stub ticked, its PARAM_VALUE."""

    def get(name: str) -> float | None:
        c.received()
        c.send(mavlink2.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
        c.tick_for(0.04)
        for m in c.received("PARAM_VALUE"):
            if m.param_id == name:
                return float(m.param_value)
        return None  # Rover does not answer for a name it does not have

    return get


def defaults(firmware: str = "4.6") -> dict[str, float]:
    return {k: s.default for k, s in rover_parameters(firmware).items()}


def test_the_stub_at_rovers_defaults_fails_naming_pilot_steer_type_and_the_servo_functions():
    _, c = make()
    result = read_and_check(stub_get(c), PWM, gcs_sysid=255)
    assert not result.ok
    failed = result.names()
    assert {"PILOT_STEER_TYPE", "SERVO1_FUNCTION", "SERVO3_FUNCTION"} <= set(failed), failed
    # and the slew, the dead zones and the override timeout (3 s: too long with a receiver)
    assert {"MOT_SLEWRATE", "RC1_DZ", "RC3_DZ", "RC_OVERRIDE_TIME"} <= set(failed), failed
    v = {x.name: x for x in result.verdicts}
    assert v["PILOT_STEER_TYPE"].found == 0 and v["PILOT_STEER_TYPE"].needed.startswith("1")
    assert v["SERVO1_FUNCTION"].found == 26 and "73" in v["SERVO1_FUNCTION"].needed
    assert v["SERVO3_FUNCTION"].found == 70 and "74" in v["SERVO3_FUNCTION"].needed
    line = v["PILOT_STEER_TYPE"].line()
    assert line.startswith("PILOT_STEER_TYPE is 0, needs 1") and "steering" in line
    assert result.summary().startswith("vehicle parameters unfit: PILOT_STEER_TYPE is 0")
    # FS_GCS_ENABLE 0 (Rover's default) is a warning: a backstop, not what stops the boat;
    # AIS_TYPE 0 too: no traffic for the COLREG layer
    assert v["FS_GCS_ENABLE"].severity is Severity.WARN
    assert v["AIS_TYPE"].severity is Severity.WARN and "no AIS configured" in v["AIS_TYPE"].why


@pytest.mark.parametrize("firmware", ["4.5", "4.6", "4.7"])
def test_the_stub_with_the_recommended_parameters_passes(firmware):
    _, c = make(params=dict(RECOMMENDED_BOAT_PARAMS), firmware=firmware)
    result = read_and_check(stub_get(c), PWM, gcs_sysid=255)
    assert result.ok, result.summary()
    assert not result.warnings(), [w.line() for w in result.warnings()]
    names = {x.name for x in result.verdicts}
    gcs = "MAV_GCS_SYSID" if firmware == "4.7" else "SYSID_MYGCS"
    assert gcs in names
    # the ranges of the outputs that carry 73/74 were read and judged too
    assert {"SERVO1_MIN", "SERVO1_TRIM", "SERVO3_MAX", "SERVO3_REVERSED"} <= names


def test_recommended_parameters_alone_are_enough():
    found = {**defaults(), **RECOMMENDED_ARDUPILOT_PARAMS}
    r = check_vehicle_params(found, PWM, 255)
    assert r.ok and r.names(Severity.WARN) == ("AIS_TYPE",)  # the AIS receiver is hardware


def test_throttle_left_right_on_other_outputs_pass_and_their_ranges_are_checked():
    found = {**defaults(), **RECOMMENDED_ARDUPILOT_PARAMS}
    found.update(SERVO1_FUNCTION=26, SERVO3_FUNCTION=70, SERVO5_FUNCTION=73, SERVO6_FUNCTION=74)
    assert "SERVO5_MIN" in params_needed({"SERVO5_FUNCTION": 73.0})
    assert check_vehicle_params(found, PWM, 255).ok
    found["SERVO6_MAX"] = 2000
    r = check_vehicle_params(found, PWM, 255)
    assert r.names() == ("SERVO6_MAX",)
    (v,) = r.failures()
    assert v.found == 2000 and v.needed == "1900" and "thrust curve" in v.why


def test_rc_calibration_against_the_profiles_pwm_map():
    found = {**defaults(), **RECOMMENDED_ARDUPILOT_PARAMS}
    assert rc_scaling_error(found, 1, PWM) == 0.0
    found["RC1_TRIM"] = 1501  # one microsecond: a warning (< 0.5 %)
    r = check_vehicle_params(found, PWM, 255)
    assert r.ok and r.names(Severity.WARN) == ("RC1_TRIM", "AIS_TYPE")
    found["RC1_MAX"] = 2000  # full ahead becomes 80 %
    r = check_vehicle_params(found, PWM, 255)
    assert not r.ok and set(r.names()) == {"RC1_TRIM", "RC1_MAX"}
    found = {**defaults(), **RECOMMENDED_ARDUPILOT_PARAMS, "RC3_REVERSED": 1}
    assert check_vehicle_params(found, PWM, 255).names() == ("RC3_REVERSED",)


@pytest.mark.parametrize(
    ("changes", "failed"),
    [
        # no receiver: nothing but the radio failsafe stops a boat whose runtime died
        ({"FS_THR_ENABLE": 0}, {"FS_THR_ENABLE"}),
        # with a receiver: the override must expire soon enough
        ({"RC_OVERRIDE_TIME": 2.0}, {"RC_OVERRIDE_TIME"}),
        ({"RC_OVERRIDE_TIME": -1}, {"RC_OVERRIDE_TIME"}),
        ({"RC_OVERRIDE_TIME": 0}, {"RC_OVERRIDE_TIME"}),
        # the failsafe's action drives the motors
        ({"FS_ACTION": 1}, {"FS_ACTION"}),
        ({"FS_ACTION": 6}, {"FS_ACTION"}),
        # a slew is not modelled and also delays the stop
        ({"MOT_SLEWRATE": 100}, {"MOT_SLEWRATE"}),
        ({"MOT_SLEWRATE": 50}, {"MOT_SLEWRATE", "FS_THR_ENABLE", "RC_OVERRIDE_TIME"}),
        ({"SYSID_MYGCS": 254}, {"SYSID_MYGCS"}),
        ({"MOT_THR_MAX": 80}, {"MOT_THR_MAX"}),
    ],
)
def test_failsafe_and_thrust_path_rules(changes, failed):
    found = {**defaults(), **RECOMMENDED_ARDUPILOT_PARAMS, **changes}
    r = check_vehicle_params(found, PWM, 255)
    assert set(r.names()) == failed, [v.line() for v in r.failures()]
    for v in r.failures():
        assert v.found == changes.get(v.name, found[v.name]) and v.needed and v.why


def test_a_modelled_slew_passes_if_it_still_stops_in_time():
    found = {**defaults(), **RECOMMENDED_ARDUPILOT_PARAMS, "MOT_SLEWRATE": 200}
    assert not check_vehicle_params(found, PWM, 255).ok
    assert check_vehicle_params(found, PWM, 255, modelled_slew_pct_s=200).ok


def test_fs_action_nothing_and_no_gcs_failsafe_warn():
    found = {**defaults(), **RECOMMENDED_ARDUPILOT_PARAMS, "FS_ACTION": 0, "FS_GCS_ENABLE": 0}
    r = check_vehicle_params(found, PWM, 255)
    assert r.ok and set(r.names(Severity.WARN)) == {"FS_ACTION", "FS_GCS_ENABLE", "AIS_TYPE"}


def test_an_unanswered_parameter_fails_and_4_7_names_are_asked_when_the_old_ones_are_not():
    found = {**defaults("4.7"), **RECOMMENDED_ARDUPILOT_PARAMS}
    assert "SYSID_MYGCS" in params_needed({})
    assert params_needed({}, unanswered={"SYSID_MYGCS"})[-1] == "MAV_GCS_SYSID"
    del found["PILOT_STEER_TYPE"]
    r = read_and_check(found.get, PWM, 255)
    assert r.names() == ("PILOT_STEER_TYPE",)
    assert r.failures()[0].found is None
    assert r.failures()[0].line().startswith("PILOT_STEER_TYPE not answered, needs 1")


def test_check_over_a_real_link_as_the_session_would_call_it(stubs):
    """check_over_link on a runtime Link to the stub over UDP (the session's call)."""
    _, port = stubs.udp(settings=StubSettings())
    link = stubs.link(f"udpout:{LOOPBACK}:{port}")
    link.wait_vehicle(WAIT_S)
    result = check_over_link(link, PWM, gcs_sysid=255)
    assert not result.ok
    assert {"PILOT_STEER_TYPE", "SERVO1_FUNCTION", "SERVO3_FUNCTION"} <= set(result.names())
