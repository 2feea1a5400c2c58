"""Thrust in newtons -> RC_CHANNELS_OVERRIDE for ArduPilot Rover's skid-steering boat.

::

    thrust_port_n, thrust_starboard_n
        │  guard(): the only way to PWM. Non-finite / out-of-range / a neutral reason
        │           -> neutral; otherwise the profile's ThrusterCurve inverse, then PwmMap
        ▼
    GuardedPwm(port_us, starboard_us, reason)        (always within [min_us, max_us])
        │  rc_override_message()
        ▼
    RC_CHANNELS_OVERRIDE: ch1 = port, ch3 = starboard, ch2, ch4..8 = 65535 (ignore),
                          ch9..18 = 0 (ignore, MAVLink 2 extension rule)

``PILOT_STEER_TYPE=1`` ("two paddles") makes RC1 the left (port) thruster and RC3 the right
(starboard) one; ``SERVO1_FUNCTION=73`` / ``SERVO3_FUNCTION=74`` send them to the motors.

Thrust slightly outside the profile's limits (by at most ``tolerance_n``, a solver's rounding)
is saturated; further out it is a fault and gives neutral, because a controller that asks for
300 N from a 250 N motor has lost track of its model.
"""

from __future__ import annotations

import enum
import logging
import math
import numbers
from dataclasses import dataclass
from typing import Protocol

from seadrone.firmware_bridge.mavlink.ardupilot import RoverMode
from seadrone.firmware_bridge.mavlink.codec import Message, mavlink2
from seadrone.firmware_bridge.vessel.profile import VesselProfile

log = logging.getLogger(__name__)

RC_IGNORE = 65535  # channels 1-8: "leave this channel as it is"
RC_RELEASE = 0  # channels 1-8: "hand this channel back to the radio"
RC_EXT_IGNORE = 0  # channels 9-18: 0 (or 65535) means ignore; 65534 would release
PORT_CHANNEL = 1
STARBOARD_CHANNEL = 3


class NeutralReason(enum.Enum):
    """Why neutral thrust is on the wire instead of the controller's request."""

    INVALID_INPUT = "non-finite or out-of-range thrust request"
    STALE_TELEMETRY = "stale telemetry"
    SOLVER_FAILURE = "solver failure"
    DISARMED = "vehicle disarmed"
    WRONG_MODE = "vehicle not in MANUAL"
    SHUTDOWN = "shutdown"
    LINK_LOST = "vehicle link lost"
    VEHICLE_SETUP = "vehicle set-up in progress"
    ENGAGING = "building the controller for the route"
    NO_MISSION = "no mission to fly"
    STEP_OVERRUN = "control step overran the fallback horizon"
    UNSAFE_PARAMS = "vehicle failsafe parameters unsafe"
    VEHICLE_CONFIG = "vehicle parameters would not put our thrust on the motors"
    NO_FENCE = "fence required but not downloaded from the vehicle"
    ROUTE_THROUGH_HAZARD = "route crosses a hazard or leaves the fence"


@dataclass(frozen=True)
class GuardedPwm:
    """The PWM pair that :func:`guard` allowed on the wire, and why it is neutral (if so)."""

    port_us: int
    starboard_us: int
    reason: NeutralReason | None = None
    detail: str = ""

    @property
    def neutral(self) -> bool:
        return self.reason is not None


def _neutral(profile: VesselProfile, reason: NeutralReason, detail: str) -> GuardedPwm:
    n = profile.pwm.neutral_us
    return GuardedPwm(n, n, reason, detail)


def guard(
    thrust_port_n: float,
    thrust_starboard_n: float,
    profile: VesselProfile,
    reason: NeutralReason | None = None,
    tolerance_n: float = 1.0,
) -> GuardedPwm:
    """The single path from thrust to PWM. Pure: logging is the caller's (see
    :class:`ThrustCommander`).

    ``reason`` forces neutral (stale telemetry, solver failure, ...). Otherwise both values
    must be finite numbers within the profile's ``thrust_limits_n`` +- ``tolerance_n``.
    """
    if reason is not None:
        return _neutral(profile, reason, reason.value)
    lo_n, hi_n = profile.thrust_limits_n
    pwm_us: list[int] = []
    for side, value in (("port", thrust_port_n), ("starboard", thrust_starboard_n)):
        # Only real numbers: a string or a bool here is a caller's bug, not a thrust.
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return _neutral(profile, NeutralReason.INVALID_INPUT, f"{side} thrust {value!r}")
        t = float(value)
        if not math.isfinite(t) or not lo_n - tolerance_n <= t <= hi_n + tolerance_n:
            return _neutral(
                profile,
                NeutralReason.INVALID_INPUT,
                f"{side} thrust {t!r} N outside [{lo_n:g}, {hi_n:g}] N",
            )
        command = profile.curve.command(min(hi_n, max(lo_n, t)))
        pwm_us.append(profile.pwm.pwm_us(command))
    # PwmMap clamps its command to [-1, 1]; this clamp only matters if a profile's curve
    # and map disagree, and it keeps the contract "always within [min_us, max_us]" local.
    lo_us, hi_us = profile.pwm.min_us, profile.pwm.max_us
    port_us, starboard_us = (min(hi_us, max(lo_us, p)) for p in pwm_us)
    return GuardedPwm(port_us, starboard_us)


def rc_override_message(pwm: GuardedPwm, target_system: int, target_component: int) -> Message:
    """The RC_CHANNELS_OVERRIDE frame for a guarded PWM pair (ch1 port, ch3 starboard)."""
    ch = [RC_IGNORE] * 8 + [RC_EXT_IGNORE] * 10
    ch[PORT_CHANNEL - 1] = pwm.port_us
    ch[STARBOARD_CHANNEL - 1] = pwm.starboard_us
    return mavlink2.MAVLink_rc_channels_override_message(target_system, target_component, *ch)


def rc_release_message(target_system: int, target_component: int) -> Message:
    """Hand channels 1 and 3 back to the radio (0 = release); the rest are ignored."""
    ch = [RC_IGNORE] * 8 + [RC_EXT_IGNORE] * 10
    ch[PORT_CHANNEL - 1] = RC_RELEASE
    ch[STARBOARD_CHANNEL - 1] = RC_RELEASE
    return mavlink2.MAVLink_rc_channels_override_message(target_system, target_component, *ch)


class VehicleLike(Protocol):
    """What the commander needs from :class:`~.link.Link`."""

    def send(self, msg: Message) -> bool: ...


class VehicleGate(Protocol):
    """The vehicle facts that decide between thrust and neutral: ``link.vehicle()``
    (a :class:`~.link.VehicleStatus`) is one."""

    @property
    def alive(self) -> bool: ...

    @property
    def armed(self) -> bool: ...

    @property
    def custom_mode(self) -> int: ...


class ThrustCommander:
    """Sends thrust to the vehicle, always through :func:`guard`.

    ``send_thrust`` also turns the vehicle's own state into a neutral reason when a ``gate``
    is given (link lost, disarmed, not in MANUAL), so the log says why the boat is not moving.
    A change of reason is logged once, not at every control step. When the transport is
    down the link's ``send`` raises ``LinkDownError``; that propagates to the caller.

    ::

        commander = ThrustCommander(link, profile)
        commander.send_thrust(40.0, 55.0, gate=link.vehicle())
        commander.send_neutral(NeutralReason.SOLVER_FAILURE)
    """

    def __init__(
        self,
        vehicle: VehicleLike,
        profile: VesselProfile,
        target_system: int = 1,
        target_component: int = 1,
    ) -> None:
        self.vehicle = vehicle
        self.profile = profile
        self.target_system = target_system
        self.target_component = target_component
        self.last: GuardedPwm | None = None

    def send_thrust(
        self, thrust_port_n: float, thrust_starboard_n: float, gate: VehicleGate | None = None
    ) -> GuardedPwm:
        reason = None
        if gate is not None:
            if not gate.alive:
                reason = NeutralReason.LINK_LOST
            elif not gate.armed:
                reason = NeutralReason.DISARMED
            elif gate.custom_mode != RoverMode.MANUAL:
                reason = NeutralReason.WRONG_MODE
        return self._send(guard(thrust_port_n, thrust_starboard_n, self.profile, reason))

    def send_neutral(self, reason: NeutralReason) -> GuardedPwm:
        return self._send(guard(0.0, 0.0, self.profile, reason))

    def release(self) -> None:
        """Give channels 1 and 3 back to the radio (after a neutral command at shutdown)."""
        self.vehicle.send(rc_release_message(self.target_system, self.target_component))

    def _send(self, pwm: GuardedPwm) -> GuardedPwm:
        previous = self.last.reason if self.last is not None else None
        if pwm.reason != previous:
            if pwm.reason is None:
                log.info("thrust commands resumed")
            else:
                log.warning("neutral thrust: %s", pwm.detail)
        self.last = pwm
        self.vehicle.send(rc_override_message(pwm, self.target_system, self.target_component))
        return pwm
