"""What the bridge knows about ArduPilot Rover: mode numbers, the parameters of the thrust
path and the values this command path is designed for (DESIGN.md "MAVLink"). One module, so
the runtime, ``doctor`` and the SITL stub cannot disagree; the stub's conformance notes are in
``firmware_bridge/ARDUPILOT.md``.
"""

from __future__ import annotations

import enum

from seadrone.firmware_bridge.mavlink.codec import mavlink2


class RoverMode(enum.IntEnum):
    """ArduPilot Rover's custom mode numbers (``HEARTBEAT.custom_mode``)."""

    MANUAL = 0
    ACRO = 1
    STEERING = 3
    HOLD = 4
    LOITER = 5
    FOLLOW = 6
    SIMPLE = 7
    DOCK = 8
    CIRCLE = 9
    AUTO = 10
    RTL = 11
    SMART_RTL = 12
    GUIDED = 15
    INITIALISING = 16


#: The MAV_TYPEs of ArduPilot Rover that the runtime drives: a boat, or a rover frame.
VEHICLE_TYPES: dict[int, str] = {
    mavlink2.MAV_TYPE_SURFACE_BOAT: "boat",
    mavlink2.MAV_TYPE_GROUND_ROVER: "rover",
}

#: Rover's skid-steering thrust path for port/starboard thrust: two paddles (RC1 -> left
#: throttle, RC3 -> right throttle) onto ThrottleLeft/ThrottleRight outputs.
PILOT_STEER_TYPE_TWO_PADDLES = 1
SERVO_FUNCTION_THROTTLE_LEFT = 73
SERVO_FUNCTION_THROTTLE_RIGHT = 74

#: Firmware lines the bridge knows. 4.7 renamed SYSID_THISMAV -> MAV_SYSID and SYSID_MYGCS ->
#: MAV_GCS_SYSID (libraries/GCS_MAVLink/GCS.cpp, PARAMETER_CONVERSION of March 2025).
FIRMWARE_VERSIONS = ("4.5", "4.6", "4.7")


def gcs_sysid_param(firmware: str) -> str:
    """The name of the GCS system id parameter on ``firmware``."""
    return "MAV_GCS_SYSID" if firmware == "4.7" else "SYSID_MYGCS"


def this_sysid_param(firmware: str) -> str:
    """The name of the vehicle's own system id parameter on ``firmware``."""
    return "MAV_SYSID" if firmware == "4.7" else "SYSID_THISMAV"


#: ArduPilot settings this command path needs (DESIGN.md "MAVLink"; ARDUPILOT.md says where in
#: Rover's source each effect comes from):
#:
#: - the thrust path: two paddles (RC1 -> left, RC3 -> right) through the skid mixer onto
#:   ThrottleLeft/Right on SERVO1/SERVO3, no slew on the common throttle (Rover slews only
#:   (L+R)/2, which distorts the differential), no dead band on RC1/RC3;
#: - the failsafe on a boat without an RC receiver: an expired override keeps its PWM there,
#:   so what brings the motors to neutral is the radio failsafe (FS_THR_ENABLE: no new RC
#:   input for 0.5 s zeroes the pilot input at once, FS_TIMEOUT later FS_ACTION = Hold), with
#:   MOT_SLEWRATE 0 so neutral is immediate (measured at the stub's outputs:
#:   tests/firmware_bridge/test_rover_failsafe.py); RC_OVERRIDE_TIME 0.5 s is what does it on
#:   a boat with a receiver; the GCS failsafe (our heartbeat and overrides) is the backstop.
RECOMMENDED_ARDUPILOT_PARAMS: dict[str, float] = {
    "PILOT_STEER_TYPE": 1.0,
    "SERVO1_FUNCTION": 73.0,
    "SERVO3_FUNCTION": 74.0,
    "MOT_SLEWRATE": 0.0,
    "RC1_DZ": 0.0,
    "RC3_DZ": 0.0,
    "RC_OVERRIDE_TIME": 0.5,
    "FS_THR_ENABLE": 1.0,
    "FS_TIMEOUT": 1.0,
    "FS_ACTION": 2.0,
    "FS_GCS_ENABLE": 1.0,
    "FS_GCS_TIMEOUT": 2.0,
}
