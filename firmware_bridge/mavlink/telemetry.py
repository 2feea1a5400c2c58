"""MAVLink telemetry (NED, geodetic) -> the controller's local ENU state.

Frames are converted here, at the bridge (DESIGN.md), with the functions and symbols of
:mod:`seadrone.firmware_bridge.vessel.frames`: ATTITUDE.yaw (NED) -> ENU yaw, yawspeed -> r,
GLOBAL_POSITION_INT's NED ground velocity -> body surge/sway rotated by yaw.

GPS gives the velocity over ground. With no current estimate (``V_c = 0``, the default) the
``u, v`` here are over ground too; give :class:`TelemetrySettings` a current to get them
through the water, which is what the vessel model's ``u, v`` mean.

Position comes from GLOBAL_POSITION_INT through pymap3d's geodetic->ENU about the origin (the
configured one, or the first fix). LOCAL_POSITION_NED is used, when fresh, only for its
velocity (float m/s instead of cm/s integers): its origin is the autopilot's EKF origin, which
need not be ours.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from seadrone.firmware_bridge.mavlink.codec import Message, mavlink2
from seadrone.firmware_bridge.vessel.frames import (
    GeodeticOrigin,
    body_velocity_from_ground,
    course_rad_to_yaw_rad,
    geodetic_to_enu_m,
    velocity_ned_to_enu,
    yaw_ned_to_enu_rad,
    yaw_rate_enu_from_ned,
)

# --- the state estimate from messages ---------------------------------------------------

#: What the runtime asks the vehicle for (message id -> Hz). LINK_BUDGET.md is computed from
#: these; tests check that they fit half of a 57600 baud link.
DEFAULT_MESSAGE_RATES_HZ: dict[int, float] = {
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 2.0,
    mavlink2.MAVLINK_MSG_ID_AIS_VESSEL: 2.0,  # one vessel per message (ArduPilot AP_AIS::send)
}

#: Consecutive, self-consistent backward ``time_boot_ms`` frames taken as a vehicle reboot.
REBOOT_FRAMES = 3

_GPI = "GLOBAL_POSITION_INT"
_ATT = "ATTITUDE"
_LPN = "LOCAL_POSITION_NED"


@dataclass(frozen=True)
class TelemetrySettings:
    """``origin`` None means "the first fix"; ages are how old a message may be before the
    state counts as stale; ``current_enu_m_s`` is subtracted from the ground velocity.

    ``max_ais_contacts``: AIS contacts held (by MMSI). When a flood of new MMSIs takes the
    store past twice this, it is cut back to the ``max_ais_contacts`` nearest the own ship's
    last state (amortised: one sort per ``max_ais_contacts`` new vessels); contacts older
    than the caller's ``max_age_s`` are dropped at the same time. 256: eight times the
    tracker's 32 nearest, 64 kB."""

    origin: GeodeticOrigin | None = None
    max_position_age_s: float = 0.5
    max_attitude_age_s: float = 0.5
    max_local_age_s: float = 0.5
    use_local_velocity: bool = True
    current_enu_m_s: tuple[float, float] = (0.0, 0.0)
    max_ais_contacts: int = 256


@dataclass(frozen=True)
class VesselState:
    """The controller's state ``[x, y, yaw, u, v, r]`` (ENU, FLU) and its age.

    ``received_s`` is the arrival time (link clock) of the oldest message it was built from,
    ``position_received_s`` that of the position fix it holds (None: not known, use
    ``received_s``).
    """

    x_m: float
    y_m: float
    yaw_rad: float
    u_m_s: float
    v_m_s: float
    r_rad_s: float
    received_s: float
    position_received_s: float | None = None

    def as_array(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m, self.yaw_rad, self.u_m_s, self.v_m_s, self.r_rad_s])


class StaleTelemetry(RuntimeError):
    """The state cannot be trusted; ``reasons`` says why (one line each)."""

    def __init__(self, reasons: list[str]) -> None:
        self.reasons = reasons
        super().__init__("; ".join(reasons))


#: AIS dimension limits (ITU-R M.1371 message 5 fields: to bow / stern 9 bits, 0..511 m, to
#: port / starboard 6 bits, 0..63 m; MAVLink's AIS_VESSEL carries them as uint16 / uint8).
#: A report beyond these, or a hull longer than ``MAX_AIS_LENGTH_M`` (the largest ships
#: afloat are ~460 m) or wider than ``MAX_AIS_BEAM_M``, is implausible: its dimensions are
#: discarded (counted in ``Telemetry.implausible_ais``) and the vessel gets the tracker's
#: default radius, so one absurd report (radius 62 km, 40 m away) cannot fill the planner's
#: world with an obstacle no solve can get out of.
MAX_AIS_TO_BOW_STERN_M = 511
MAX_AIS_TO_SIDE_M = 63
MAX_AIS_LENGTH_M = 500.0
MAX_AIS_BEAM_M = 80.0
#: AIS_VESSEL.heading (cdeg) at or above this is "not available".
_AIS_HEADING_UNKNOWN_CDEG = 36000
#: A vessel this slow (0.5 kn) is at anchor or moored: it reports every 3 min (ITU-R M.1371
#: Class A) and Rover re-sends its last report every 30 s with a growing ``tslc``, so its
#: contact is kept up to :data:`AIS_STATIONARY_MAX_AGE_S` whatever ``max_age_s`` says.
AIS_STATIONARY_SPEED_M_S = 0.5 * 1852.0 / 3600.0
#: 3 min between reports at anchor, plus Rover's 30 s re-send (AP_AIS.cpp), plus margin.
AIS_STATIONARY_MAX_AGE_S = 240.0
#: Two AIS_VESSELs of one MMSI at one position dated within this of each other are one
#: report (tslc is whole seconds; Class A reports at most every 2 s).
AIS_RESEND_TOLERANCE_S = 1.5


@dataclass(frozen=True)
class AisContact:
    """One AIS_VESSEL report in the local frame. ``course_rad`` is nautical (0 = north,
    clockwise); ``yaw_rad`` is the same direction in ENU.

    ``x_m, y_m`` is the reported position, the GNSS antenna; ``to_bow_m`` .. ``to_starboard_m``
    are the antenna's distances to the hull's ends and sides (0 each = not known) and
    ``heading_rad`` the nautical heading (None: not known). The hull is a rectangle of
    ``length_m = to_bow + to_stern`` by ``beam_m = to_port + to_starboard``; the planner's
    circle (:attr:`centre_xy_m`, :attr:`radius_m`) is:

    * orientation known (heading, else course over ground): centred on the rectangle's centre,
      ``(to_bow - to_stern) / 2`` ahead of the antenna and ``(to_starboard - to_port) / 2`` to
      starboard, radius half the diagonal ``hypot(length, beam) / 2`` (the circumscribed
      circle);
    * orientation unknown: centred on the antenna with the radius of the circle about it that
      encloses the hull in any orientation, ``hypot(max(bow, stern), max(port, starboard))``;
    * no dimensions: ``radius_m`` None (the tracker's default radius applies).
    """

    mmsi: int
    x_m: float
    y_m: float
    course_rad: float
    speed_m_s: float
    length_m: float
    beam_m: float
    name: str
    #: When the vessel made this report (link clock): the AIS_VESSEL's arrival less its
    #: ``tslc`` (ArduPilot re-sends an unchanged vessel every 30 s with the seconds since
    #: its last report), so a re-send is the same report, not a fresh one.
    received_s: float
    to_bow_m: float = 0.0
    to_stern_m: float = 0.0
    to_port_m: float = 0.0
    to_starboard_m: float = 0.0
    heading_rad: float | None = None
    course_known: bool = False
    #: When the AIS_VESSEL carrying it arrived (link clock).
    arrived_s: float = math.nan

    @property
    def stationary(self) -> bool:
        """At anchor or moored by its speed (reports every 3 min)."""
        return self.speed_m_s < AIS_STATIONARY_SPEED_M_S

    def max_age_s(self, moving_max_age_s: float) -> float:
        """How old this report may be before it is forgotten."""
        if self.stationary:
            return max(moving_max_age_s, AIS_STATIONARY_MAX_AGE_S)
        return moving_max_age_s

    @property
    def yaw_rad(self) -> float:
        return course_rad_to_yaw_rad(self.course_rad)

    @property
    def _orientation_rad(self) -> float | None:
        """Nautical direction of the bow: the heading, else the course (None: unknown)."""
        if self.heading_rad is not None:
            return self.heading_rad
        return self.course_rad if self.course_known else None

    @property
    def has_dimensions(self) -> bool:
        return self.length_m > 0.0 or self.beam_m > 0.0

    @property
    def centre_xy_m(self) -> tuple[float, float]:
        """ENU centre of the hull circle (see the class docstring)."""
        bow = self._orientation_rad
        if bow is None or not self.has_dimensions:
            return self.x_m, self.y_m
        ahead = 0.5 * (self.to_bow_m - self.to_stern_m)
        to_starboard = 0.5 * (self.to_starboard_m - self.to_port_m)
        # Nautical bow direction b: ahead = (sin b, cos b) in ENU, starboard = (cos b, -sin b).
        sb, cb = math.sin(bow), math.cos(bow)
        return (
            self.x_m + ahead * sb + to_starboard * cb,
            self.y_m + ahead * cb - to_starboard * sb,
        )

    @property
    def radius_m(self) -> float | None:
        """The obstacle radius the planner uses about :attr:`centre_xy_m` (class docstring)."""
        if not self.has_dimensions:
            return None
        if self._orientation_rad is not None:
            return 0.5 * math.hypot(self.length_m, self.beam_m)
        return math.hypot(
            max(self.to_bow_m, self.to_stern_m), max(self.to_port_m, self.to_starboard_m)
        )


def ais_dimensions_plausible(bow: float, stern: float, port: float, starboard: float) -> bool:
    """Within what an AIS report can carry and what a ship can be (module constants)."""
    return (
        0 <= bow <= MAX_AIS_TO_BOW_STERN_M
        and 0 <= stern <= MAX_AIS_TO_BOW_STERN_M
        and 0 <= port <= MAX_AIS_TO_SIDE_M
        and 0 <= starboard <= MAX_AIS_TO_SIDE_M
        and bow + stern <= MAX_AIS_LENGTH_M
        and port + starboard <= MAX_AIS_BEAM_M
    )


@dataclass
class _Seen:
    msg: Message
    received_s: float


@dataclass
class Telemetry:
    """Turns vehicle messages into a :class:`VesselState`, refusing stale or missing data.

    Feed it with ``link.add_listener(telemetry.update)``; ask ``fresh(now_s)`` /
    ``stale_reasons(now_s)``, then ``state(now_s)`` (raises :class:`StaleTelemetry`).
    Thread-safe enough for one writer (the link thread) and one reader: every update swaps
    whole records.
    """

    settings: TelemetrySettings = field(default_factory=TelemetrySettings)
    origin: GeodeticOrigin | None = None
    _seen: dict[str, _Seen] = field(default_factory=dict, init=False, repr=False)
    _problems: dict[str, str] = field(default_factory=dict, init=False, repr=False)
    _contacts: dict[int, AisContact] = field(default_factory=dict, init=False, repr=False)
    implausible_ais: int = field(default=0, init=False)
    backwards: int = field(default=0, init=False)  # messages dropped for an older time_boot_ms
    _boot_ms: dict[str, int] = field(default_factory=dict, init=False, repr=False)
    _backwards_chain: dict[str, tuple[int, int]] = field(
        default_factory=dict, init=False, repr=False
    )
    trimmed_ais: int = field(default=0, init=False)
    ais_messages: int = field(default=0, init=False)  # AIS_VESSEL frames taken (re-sends too)
    ais_resends: int = field(default=0, init=False)  # ... that repeated a report already held
    ais_out_of_order: int = field(default=0, init=False)  # ... older than the one held
    _own_xy_m: tuple[float, float] = field(default=(0.0, 0.0), init=False, repr=False)
    _ais_max_age_s: float = field(default=math.inf, init=False, repr=False)
    _ais_positions: dict[int, tuple[int, int]] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.origin is None:
            self.origin = self.settings.origin

    def update(self, msg: Message, received_s: float) -> None:
        """Take one message (any type; the ones not used are ignored)."""
        msg_type = msg.get_type()
        if msg_type == _GPI:
            problem = _check_global_position(msg)
            if problem is None and self.origin is None:
                self.origin = GeodeticOrigin(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
        elif msg_type == _ATT:
            problem = _check_attitude(msg)
        elif msg_type == _LPN:
            problem = _check_finite(msg, ("vx", "vy"))
        elif msg_type == "AIS_VESSEL":
            self._update_ais(msg, received_s)
            return
        else:
            return
        if problem is None and not self._time_moves_on(msg_type, msg):
            self.backwards += 1  # older than the last one used: out of order or replayed
            return
        if problem is None:
            self._seen[msg_type] = _Seen(msg, received_s)
            self._problems.pop(msg_type, None)
        else:
            self._problems[msg_type] = problem

    def _time_moves_on(self, msg_type: str, msg: Message) -> bool:
        """Vehicle timestamps are monotonic: a message whose ``time_boot_ms`` is older than
        the last one used of its type is dropped, unless ``REBOOT_FRAMES`` in a row move
        forward among themselves (the vehicle rebooted: its clock starts again)."""
        t = int(getattr(msg, "time_boot_ms", 0))
        last = self._boot_ms.get(msg_type)
        chain = self._backwards_chain.pop(msg_type, None)
        if last is None or t >= last:
            self._boot_ms[msg_type] = t
            return True
        count = chain[1] + 1 if chain is not None and t >= chain[0] else 1
        if count >= REBOOT_FRAMES:
            self._boot_ms[msg_type] = t
            return True
        self._backwards_chain[msg_type] = (t, count)
        return False

    def stale_reasons(self, now_s: float) -> list[str]:
        """Why :meth:`state` would refuse now (empty when fresh)."""
        reasons = []
        needed = (
            (_GPI, self.settings.max_position_age_s),
            (_ATT, self.settings.max_attitude_age_s),
        )
        for msg_type, max_age_s in needed:
            seen = self._seen.get(msg_type)
            if msg_type in self._problems:
                reasons.append(f"{msg_type}: {self._problems[msg_type]}")
            elif seen is None:
                reasons.append(f"{msg_type}: none received")
            elif now_s - seen.received_s > max_age_s:
                reasons.append(
                    f"{msg_type}: {now_s - seen.received_s:.2f} s old (max {max_age_s:.2f} s)"
                )
        if self.origin is None:
            reasons.append("no origin: no valid position fix yet")
        return reasons

    def fresh(self, now_s: float) -> bool:
        return not self.stale_reasons(now_s)

    def state(self, now_s: float) -> VesselState:
        """The current ENU state; raises :class:`StaleTelemetry` unless every input is fresh."""
        reasons = self.stale_reasons(now_s)
        if reasons:
            raise StaleTelemetry(reasons)
        assert self.origin is not None
        gpi, att = self._seen[_GPI], self._seen[_ATT]
        x_m, y_m, _ = geodetic_to_enu_m(
            gpi.msg.lat * 1e-7, gpi.msg.lon * 1e-7, gpi.msg.alt * 1e-3, self.origin
        )
        yaw_rad = yaw_ned_to_enu_rad(float(att.msg.yaw))
        oldest_s = min(gpi.received_s, att.received_s)
        local = self._seen.get(_LPN)
        if (
            self.settings.use_local_velocity
            and local is not None
            and now_s - local.received_s <= self.settings.max_local_age_s
        ):
            velocity_enu = velocity_ned_to_enu(float(local.msg.vx), float(local.msg.vy))
        else:
            velocity_enu = velocity_ned_to_enu(gpi.msg.vx * 0.01, gpi.msg.vy * 0.01)
        u_m_s, v_m_s = body_velocity_from_ground(
            velocity_enu, yaw_rad, np.asarray(self.settings.current_enu_m_s)
        )
        self._own_xy_m = (x_m, y_m)
        return VesselState(
            x_m,
            y_m,
            yaw_rad,
            u_m_s,
            v_m_s,
            yaw_rate_enu_from_ned(float(att.msg.yawspeed)),
            oldest_s,
            gpi.received_s,
        )

    def age_s(self, msg_type: str, now_s: float) -> float:
        """Seconds since the last good message of a type (inf if never)."""
        seen = self._seen.get(msg_type)
        return math.inf if seen is None else now_s - seen.received_s

    def traffic(self, now_s: float, max_age_s: float = 45.0) -> list[AisContact]:
        """AIS contacts whose report (dated by ``tslc``) is at most ``max_age_s`` old (a
        vessel at anchor: :data:`AIS_STATIONARY_MAX_AGE_S`), by MMSI; older ones are
        forgotten. 45 s: Rover re-sends an unchanged vessel every 30 s, plus margin."""
        self._ais_max_age_s = max_age_s
        contacts = list(self._contacts.items())
        fresh = [(m, c) for m, c in contacts if now_s - c.received_s <= c.max_age_s(max_age_s)]
        if len(fresh) < len(contacts):
            for m, c in contacts:
                # Only if unchanged: the link thread may have replaced it meanwhile.
                if now_s - c.received_s > c.max_age_s(max_age_s) and self._contacts.get(m) is c:
                    self._contacts.pop(m, None)
                    self._ais_positions.pop(m, None)
        return [c for _, c in sorted(fresh)]

    def _update_ais(self, msg: Message, received_s: float) -> None:
        self.ais_messages += 1
        if self.origin is None:
            return  # cannot place it yet; the next report will do
        # AP_AIS::send: tslc = seconds since the vessel's last report (an unchanged vessel is
        # re-sent every 30 s); the report is dated by it. Whole seconds: Rover truncates.
        tslc = getattr(msg, "tslc", 0)
        tslc_s = float(tslc) if isinstance(tslc, int | float) and 0 <= tslc < 65535 else 0.0
        report_s = received_s - tslc_s
        mmsi = int(msg.MMSI)
        held = self._contacts.get(mmsi)
        if held is not None:
            # The same report re-sent: the same position, and its date moves by under the
            # 1 s that truncating tslc costs (a vessel reports every 2 s at the most).
            if (
                self._ais_positions.get(mmsi) == (msg.lat, msg.lon)
                and abs(report_s - held.received_s) < AIS_RESEND_TOLERANCE_S
            ):
                self.ais_resends += 1
                return
            if report_s < held.received_s - AIS_RESEND_TOLERANCE_S:
                self.ais_out_of_order += 1
                return
        flags = int(msg.flags)
        lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return
        x_m, y_m, _ = geodetic_to_enu_m(lat, lon, self.origin.altitude_m, self.origin)
        cog_ok = bool(flags & mavlink2.AIS_FLAGS_VALID_COG) and msg.COG < 36000
        speed_ok = bool(flags & mavlink2.AIS_FLAGS_VALID_VELOCITY)
        dims = (
            float(msg.dimension_bow),
            float(msg.dimension_stern),
            float(msg.dimension_port),
            float(msg.dimension_starboard),
        )
        dims_ok = bool(flags & mavlink2.AIS_FLAGS_VALID_DIMENSIONS)
        if dims_ok and not ais_dimensions_plausible(*dims):
            self.implausible_ais += 1
            dims_ok = False
        bow, stern, port, starboard = dims if dims_ok else (0.0, 0.0, 0.0, 0.0)
        heading_ok = 0 <= msg.heading < _AIS_HEADING_UNKNOWN_CDEG
        name = msg.name if isinstance(msg.name, str) else ""
        self._ais_positions[mmsi] = (int(msg.lat), int(msg.lon))
        self._contacts[mmsi] = AisContact(
            mmsi=mmsi,
            x_m=x_m,
            y_m=y_m,
            course_rad=math.radians(msg.COG * 0.01) if cog_ok else 0.0,
            # Unknown course or speed: report it as stationary rather than invent motion.
            speed_m_s=msg.velocity * 0.01 if (speed_ok and cog_ok) else 0.0,
            length_m=bow + stern,
            beam_m=port + starboard,
            name=name.strip(),
            received_s=report_s,
            to_bow_m=bow,
            to_stern_m=stern,
            to_port_m=port,
            to_starboard_m=starboard,
            heading_rad=math.radians(msg.heading * 0.01) if heading_ok else None,
            course_known=cog_ok,
            arrived_s=received_s,
        )
        cap = self.settings.max_ais_contacts
        if len(self._contacts) > 2 * cap:
            self._trim_contacts(cap, received_s)

    def _trim_contacts(self, keep: int, now_s: float) -> None:
        """Keep the ``keep`` contacts nearest the own ship (fresh ones only)."""
        own_x, own_y = self._own_xy_m
        max_age_s = self._ais_max_age_s
        kept = sorted(
            (c for c in self._contacts.values() if now_s - c.received_s <= c.max_age_s(max_age_s)),
            key=lambda c: math.hypot(c.x_m - own_x, c.y_m - own_y),
        )[:keep]
        self.trimmed_ais += len(self._contacts) - len(kept)
        self._contacts = {c.mmsi: c for c in kept}
        self._ais_positions = {m: p for m, p in self._ais_positions.items() if m in self._contacts}


def _check_finite(msg: Message, names: tuple[str, ...]) -> str | None:
    for name in names:
        if not math.isfinite(float(getattr(msg, name))):
            return f"non-finite {name}"
    return None


def _check_global_position(msg: Message) -> str | None:
    # ArduPilot sends lat = lon = 0 until it has a position estimate.
    if msg.lat == 0 and msg.lon == 0:
        return "no position fix (lat = lon = 0)"
    if not (-900_000_000 <= msg.lat <= 900_000_000 and -1_800_000_000 <= msg.lon <= 1_800_000_000):
        return f"position out of range (lat {msg.lat}, lon {msg.lon} degE7)"
    return None


def _check_attitude(msg: Message) -> str | None:
    return _check_finite(msg, ("yaw", "yawspeed"))
