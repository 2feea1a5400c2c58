"""Flight logs for system identification: the runtime's step log or a plain ``.tlog``.

Both become one :class:`FlightLog`: what the sensors measured (GNSS position and ground
velocity, compass yaw, gyro yaw rate, each at its own time stamps) and the thrust that was on
the wire (PWM through the profile's PWM map and thruster curve, held until the next command).

* The step log (JSON lines, ``event == "step"``): the records ``seadrone manoeuvre`` writes
  (``fix_xy``, ``fix_age_s``, ``ground_enu_m_s``, ``yaw_rad``, ``r_rad_s``, ``att_age_s``,
  ``pwm_us``) and also the records of ``seadrone run`` (``fix_xy``, ``state``,
  ``current_enu_m_s``, ``pwm_us``; its ``state`` u, v are through the water, so the ground
  velocity is rebuilt with the logged current).
* A ``.tlog`` from any ArduPilot boat: GLOBAL_POSITION_INT, ATTITUDE and, as the thrust
  source, the companion's RC_CHANNELS_OVERRIDE (what ``seadrone`` sent), else the vehicle's
  SERVO_OUTPUT_RAW (what reached the ESCs), else RC_CHANNELS (a human's sticks through
  ``PILOT_STEER_TYPE=1``: channel 1 port, channel 3 starboard). The vehicle must report
  itself as a surface boat (MAV_TYPE_SURFACE_BOAT).

Every problem is a :class:`FlightLogError` whose ``str()`` is one line naming the file.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from seadrone.firmware_bridge.mavlink.codec import frame_length
from seadrone.firmware_bridge.vessel.frames import (
    GeodeticOrigin,
    geodetic_to_enu_m,
    velocity_ned_to_enu,
    yaw_ned_to_enu_rad,
    yaw_rate_enu_from_ned,
)
from seadrone.firmware_bridge.vessel.profile import VesselProfile

#: Logs with less motion than this are refused: nothing to fit.
MIN_TRAVEL_M = 2.0
MIN_SAMPLES = 20
_BOAT = mavlink2.MAV_TYPE_SURFACE_BOAT
_NOT_A_VEHICLE = {mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER}
_TLOG_STAMP = struct.Struct(">Q")  # a .tlog record: 8-byte big-endian microseconds + frame
_PORT_CH, _STARBOARD_CH = 1, 3  # PILOT_STEER_TYPE=1 / SERVO1_FUNCTION=73, SERVO3_FUNCTION=74


class FlightLogError(ValueError):
    """A log that cannot be used; ``str()`` is the one-line message."""

    def __init__(self, path: str | Path, reason: str) -> None:
        super().__init__(f"{path}: {reason}")


@dataclass
class FlightLog:
    """Measurements and thrust of one log, on one time axis (seconds from the log's start)."""

    name: str
    source: str
    kind: str  # "step-log" or "tlog"
    thrust_source: str
    t_pos_s: np.ndarray  # GNSS fix times
    xy_m: np.ndarray  # (n, 2) ENU
    t_vel_s: np.ndarray  # ground-velocity times
    ground_enu_m_s: np.ndarray  # (n, 2)
    t_att_s: np.ndarray  # compass/gyro times
    yaw_rad: np.ndarray  # unwrapped
    r_rad_s: np.ndarray
    t_cmd_s: np.ndarray  # command times (thrust held from each to the next)
    thrust_cmd_n: np.ndarray  # (m, 2) [port, starboard]

    @property
    def duration_s(self) -> float:
        return float(min(self.t_pos_s[-1], self.t_att_s[-1]))

    def window(self, t0_s: float, t1_s: float, name: str) -> FlightLog:
        """The part of the log in [t0, t1] (times kept), e.g. to hold some out."""
        p = (self.t_pos_s >= t0_s) & (self.t_pos_s <= t1_s)
        v = (self.t_vel_s >= t0_s) & (self.t_vel_s <= t1_s)
        a = (self.t_att_s >= t0_s) & (self.t_att_s <= t1_s)
        c = self.t_cmd_s <= t1_s
        return FlightLog(
            name,
            self.source,
            self.kind,
            self.thrust_source,
            self.t_pos_s[p],
            self.xy_m[p],
            self.t_vel_s[v],
            self.ground_enu_m_s[v],
            self.t_att_s[a],
            self.yaw_rad[a],
            self.r_rad_s[a],
            self.t_cmd_s[c],
            self.thrust_cmd_n[c],
        )


def _thrust(profile: VesselProfile, pwm: tuple[float, float]) -> tuple[float, float]:
    return (
        profile.curve.thrust_n(profile.pwm.command(pwm[0])),
        profile.curve.thrust_n(profile.pwm.command(pwm[1])),
    )


def _finish(
    path: str | Path,
    kind: str,
    thrust_source: str,
    pos: list[tuple[float, float, float]],
    vel: list[tuple[float, float, float]],
    att: list[tuple[float, float, float]],
    cmd: list[tuple[float, float, float]],
) -> FlightLog:
    p = Path(path)
    if len(pos) < MIN_SAMPLES or len(att) < MIN_SAMPLES:
        raise FlightLogError(
            p, f"too few position/attitude samples ({len(pos)}/{len(att)}, need {MIN_SAMPLES})"
        )
    if not cmd:
        raise FlightLogError(p, "no thrust commands in the log")
    pa = np.array(sorted({round(r[0], 2): r for r in pos}.values()))
    va = np.array(sorted({round(r[0], 2): r for r in vel}.values()))
    aa = np.array(sorted({round(r[0], 2): r for r in att}.values()))
    ca = np.array(sorted(cmd, key=lambda r: r[0]))
    t0 = min(pa[0, 0], aa[0, 0])
    travel = float(np.max(np.hypot(pa[:, 1] - pa[0, 1], pa[:, 2] - pa[0, 2])))
    turned = float(np.ptp(np.unwrap(aa[:, 1])))
    if travel < MIN_TRAVEL_M and turned < math.radians(20.0):
        raise FlightLogError(
            p,
            f"no motion in the log (moved {travel:.1f} m, turned {math.degrees(turned):.0f} deg):"
            " nothing to identify",
        )
    if not np.any(np.abs(ca[:, 1:]) > 1.0):
        raise FlightLogError(p, "no thrust in the log: the thrusters stayed at neutral")
    return FlightLog(
        p.stem,
        str(p),
        kind,
        thrust_source,
        pa[:, 0] - t0,
        pa[:, 1:3],
        va[:, 0] - t0,
        va[:, 1:3],
        aa[:, 0] - t0,
        np.unwrap(aa[:, 1]),
        aa[:, 2],
        ca[:, 0] - t0,
        ca[:, 1:3],
    )


def read_step_log(path: str | Path, profile: VesselProfile) -> FlightLog:
    """The runtime's JSON-lines log (``seadrone manoeuvre`` or ``seadrone run``)."""
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise FlightLogError(p, f"cannot read: {e}") from None
    pos: list[tuple[float, float, float]] = []
    vel: list[tuple[float, float, float]] = []
    att: list[tuple[float, float, float]] = []
    cmd: list[tuple[float, float, float]] = []
    vehicle_type: Any = None
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            if n == len(lines):
                break  # a last line cut by a power loss
            raise FlightLogError(p, f"line {n} is not JSON: not a runtime log") from None
        if not isinstance(rec, dict):
            raise FlightLogError(p, f"line {n} is not a JSON object: not a runtime log")
        if rec.get("event") == "manoeuvre_start":
            vehicle_type = rec.get("vehicle_type", vehicle_type)
        if rec.get("event") != "step" or "t_s" not in rec:
            continue
        t = float(rec["t_s"])
        if rec.get("pwm_us") is not None:
            pw = rec["pwm_us"]
            cmd.append((t, *_thrust(profile, (float(pw[0]), float(pw[1])))))
        fix = rec.get("fix_xy")
        if fix is None:
            continue
        if "ground_enu_m_s" in rec:  # a manoeuvre's record: raw measurements and their ages
            tf = t - float(rec.get("fix_age_s", 0.0))
            ta = t - float(rec.get("att_age_s", 0.0))
            tv = t - float(rec.get("vel_age_s", rec.get("fix_age_s")) or 0.0)
            ve, vn = rec["ground_enu_m_s"]
            yaw, r = float(rec["yaw_rad"]), float(rec["r_rad_s"])
        else:  # seadrone run: u, v through the water; over ground add the logged current
            x = rec["state"]
            c = rec.get("current_enu_m_s") or [0.0, 0.0]
            yaw, r = float(x[2]), float(x[5])
            ve = x[3] * math.cos(yaw) - x[4] * math.sin(yaw) + c[0]
            vn = x[3] * math.sin(yaw) + x[4] * math.cos(yaw) + c[1]
            tf = ta = tv = t
        vel.append((tv, float(ve), float(vn)))
        pos.append((tf, float(fix[0]), float(fix[1])))
        att.append((ta, yaw, r))
    if vehicle_type is not None and int(vehicle_type) != _BOAT:
        raise FlightLogError(
            p, f"the vehicle is MAV_TYPE {vehicle_type}, not a surface boat ({_BOAT})"
        )
    if not pos and not cmd:
        raise FlightLogError(p, "no step records: not a runtime step log (or logged above DEBUG)")
    return _finish(p, "step-log", "pwm_us", pos, vel, att, cmd)


def _frames(path: Path) -> list[tuple[float, Any]]:
    try:
        data = path.read_bytes()
    except OSError as e:
        raise FlightLogError(path, f"cannot read: {e}") from None
    parser = mavlink2.MAVLink(None, 0, 0)
    parser.robust_parsing = True
    out: list[tuple[float, Any]] = []
    i = 0
    while i < len(data):
        if i + _TLOG_STAMP.size + 3 > len(data):
            raise FlightLogError(path, f"truncated .tlog: {len(data) - i} stray bytes at the end")
        (stamp_us,) = _TLOG_STAMP.unpack_from(data, i)
        j = i + _TLOG_STAMP.size
        frame_len = frame_length(data, j)
        if frame_len <= 0:
            raise FlightLogError(path, f"not a .tlog: no MAVLink frame at byte {j}")
        if j + frame_len > len(data):
            raise FlightLogError(
                path,
                f"truncated .tlog: the last frame ends {j + frame_len - len(data)} bytes early",
            )
        for msg in parser.parse_buffer(data[j : j + frame_len]) or []:
            if msg.get_type() != "BAD_DATA":
                out.append((stamp_us * 1e-6, msg))
        i = j + frame_len
    if not out:
        raise FlightLogError(path, "empty .tlog: no MAVLink messages")
    return out


def read_tlog(
    path: str | Path, profile: VesselProfile, origin: GeodeticOrigin | None = None
) -> FlightLog:
    """A MAVLink ``.tlog`` (the thrust source chosen as the module docstring says)."""
    p = Path(path)
    frames = _frames(p)
    vehicle_sys: int | None = None
    for _, msg in frames:
        if msg.get_type() == "HEARTBEAT" and msg.type not in _NOT_A_VEHICLE:
            if msg.type != _BOAT:
                raise FlightLogError(
                    p,
                    f"the vehicle (system {msg.get_srcSystem()}) is MAV_TYPE {msg.type}, not a "
                    f"surface boat ({_BOAT}): not a boat's log",
                )
            vehicle_sys = msg.get_srcSystem()
            break
    if vehicle_sys is None:
        raise FlightLogError(p, "no vehicle HEARTBEAT in the .tlog")
    pos: list[tuple[float, float, float]] = []
    vel: list[tuple[float, float, float]] = []
    att: list[tuple[float, float, float]] = []
    sources: dict[str, list[tuple[float, float, float]]] = {
        "RC_CHANNELS_OVERRIDE": [],
        "SERVO_OUTPUT_RAW": [],
        "RC_CHANNELS": [],
    }
    for t, msg in frames:
        kind = msg.get_type()
        src = msg.get_srcSystem()
        if kind == "RC_CHANNELS_OVERRIDE" and msg.target_system == vehicle_sys:
            pw = (msg.chan1_raw, msg.chan3_raw)
            if all(0 < v < 65535 for v in pw):
                sources[kind].append((t, *_thrust(profile, pw)))
            continue
        if src != vehicle_sys:
            continue
        if kind == "GLOBAL_POSITION_INT":
            lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
            if lat == 0.0 and lon == 0.0:
                continue  # no fix yet
            if origin is None:
                origin = GeodeticOrigin(lat, lon, msg.alt * 1e-3)
            x, y, _ = geodetic_to_enu_m(lat, lon, msg.alt * 1e-3, origin)
            ve, vn = velocity_ned_to_enu(msg.vx * 0.01, msg.vy * 0.01)
            pos.append((t, x, y))
            vel.append((t, float(ve), float(vn)))
        elif kind == "ATTITUDE":
            att.append((t, yaw_ned_to_enu_rad(msg.yaw), yaw_rate_enu_from_ned(msg.yawspeed)))
        elif kind == "SERVO_OUTPUT_RAW":
            pw = (
                getattr(msg, f"servo{_PORT_CH}_raw"),
                getattr(msg, f"servo{_STARBOARD_CH}_raw"),
            )
            if all(v > 0 for v in pw):
                sources[kind].append((t, *_thrust(profile, pw)))
        elif kind == "RC_CHANNELS":
            pw = (getattr(msg, f"chan{_PORT_CH}_raw"), getattr(msg, f"chan{_STARBOARD_CH}_raw"))
            if all(0 < v < 65535 for v in pw):
                sources[kind].append((t, *_thrust(profile, pw)))
    for name, cmd in sources.items():
        if cmd:
            return _finish(p, "tlog", name, pos, vel, att, cmd)
    raise FlightLogError(
        p, "no thrust source: no RC_CHANNELS_OVERRIDE, SERVO_OUTPUT_RAW or RC_CHANNELS"
    )


def read_flight_log(
    path: str | Path, profile: VesselProfile, origin: GeodeticOrigin | None = None
) -> FlightLog:
    """By extension: ``.tlog`` (or ``.bin``-less MAVLink dumps) else the JSON-lines log."""
    p = Path(path)
    if not p.exists():
        raise FlightLogError(p, "no such file")
    if p.suffix.lower() == ".tlog":
        return read_tlog(p, profile, origin)
    return read_step_log(p, profile)


__all__ = [
    "FlightLog",
    "FlightLogError",
    "read_flight_log",
    "read_step_log",
    "read_tlog",
]
