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

#: ArduPilot settings this command path is designed for (DESIGN.md): overrides expire after
#: half a second if the companion stops, no dead band around neutral on the thrust channels,
#: and a GCS failsafe (HOLD) when our heartbeat stops.
RECOMMENDED_ARDUPILOT_PARAMS: dict[str, float] = {
    "RC_OVERRIDE_TIME": 0.5,
    "RC1_DZ": 0.0,
    "RC3_DZ": 0.0,
    "FS_GCS_ENABLE": 1.0,
}
