"""AIS as ArduPilot sends it (``libraries/AP_AIS/AP_AIS.cpp``), fed by scenario traffic that
reports at realistic AIS intervals.

Two clocks, as on a boat: each vessel's transponder reports its position at its own
interval (ITU-R M.1371 Class A: 3 min at anchor, 10 s under way up to 14 kn, 6 s to 23 kn,
2 s faster, 3.3 s while changing course); ArduPilot's AIS receiver keeps the last report of
each vessel (``last_update_ms``) and, each time AIS_VESSEL is due on a link, sends at most
one vessel: the next one in its list that has a report it has not sent yet, or whose last
send is more than 30 s old; ``tslc`` is the seconds since that vessel's last report. Vessels
not heard for AIS_TIME_OUT seconds are dropped. Nothing is sent unless AIS_TYPE is set and
the message was requested (SET_MESSAGE_INTERVAL for 301, or the ADSB stream rate).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from seadrone.firmware_bridge.mavlink.codec import Message, mavlink2
from seadrone.firmware_bridge.vessel.frames import GeodeticOrigin, enu_to_geodetic

#: AP_AIS::send: an unchanged vessel is re-sent after this long.
RESEND_S = 30.0
KNOT_M_S = 1852.0 / 3600.0
#: How long after a scripted manoeuvre a vessel counts as "changing course".
TURNING_S = 30.0


class AisVessel(Protocol):
    @property
    def x_m(self) -> float: ...

    @property
    def y_m(self) -> float: ...

    @property
    def radius_m(self) -> float: ...

    @property
    def mmsi(self) -> int: ...

    @property
    def name(self) -> str: ...

    def position_at(self, time_s: float) -> tuple[float, float]: ...

    def course_speed_at(self, time_s: float) -> tuple[float, float]: ...


def report_interval_s(speed_m_s: float, turning: bool = False) -> float:
    """ITU-R M.1371 Class A reporting interval."""
    knots = speed_m_s / KNOT_M_S
    if knots < 0.5:  # at anchor / moored (not moving faster than 3 kn: 3 min)
        return 180.0
    if knots <= 14.0:
        return 10.0 / 3.0 if turning else 10.0
    if knots <= 23.0:
        return 2.0 if turning else 6.0
    return 2.0


@dataclass
class _Item:
    """AP_AIS::ais_vehicle_t: the last report (info) and its timing."""

    info: Message | None = None
    last_update_s: float = 0.0
    last_send_s: float = -math.inf
    next_report_s: float = 0.0


class AisReceiver:
    """The vessels' transponders and ArduPilot's AIS list for one stub."""

    def __init__(
        self,
        vessels: Sequence[AisVessel],
        origin: GeodeticOrigin,
        seed: int = 0,
        fixed_interval_s: float | None = None,
    ) -> None:
        self.vessels = list(vessels)
        self.origin = origin
        self.fixed_interval_s = fixed_interval_s
        rng = np.random.default_rng(seed + 301)
        self.items = [_Item() for _ in self.vessels]
        self.reports = 0
        for i, item in enumerate(self.items):
            # A scenario's vessels were there before it starts: the receiver has heard each
            # one (its report is on the list at t = 0), and each transmits next at a seeded
            # phase within its interval, so reports do not all fall on the same instant.
            item.info = self._message(i, 0.0)
            item.next_report_s = float(rng.uniform(0.0, self._interval(i, 0.0)))
            self.reports += 1
        self._send_index = -1

    def _interval(self, index: int, world_s: float) -> float:
        if self.fixed_interval_s is not None:
            return self.fixed_interval_s
        v = self.vessels[index]
        _, speed = v.course_speed_at(world_s)
        maneuver = getattr(v, "maneuver", None)
        turning = maneuver is not None and 0.0 <= world_s - maneuver.at_s < TURNING_S
        return report_interval_s(speed, turning)

    def update(self, world_s: float, now_s: float, timeout_s: float) -> None:
        """Transponders report (at world time), the receiver stores (at stub time), and
        drops vessels silent for AIS_TIME_OUT (AP_AIS::update)."""
        for i, item in enumerate(self.items):
            if world_s + 1e-9 >= item.next_report_s:
                item.info = self._message(i, world_s)
                item.last_update_s = now_s
                item.next_report_s = world_s + self._interval(i, world_s)
                self.reports += 1
            elif item.info is not None and now_s - item.last_update_s >= max(timeout_s, 1.0):
                item.info = None

    def send(self, now_s: float) -> Message | None:
        """AP_AIS::send: at most one vessel."""
        n = len(self.items)
        for _ in range(n):
            self._send_index = (self._send_index + 1) % n
            item = self.items[self._send_index]
            if item.info is None:
                continue
            if item.last_send_s < item.last_update_s or now_s - item.last_send_s > RESEND_S:
                item.last_send_s = now_s
                item.info.tslc = min(65535, int(now_s - item.last_update_s))
                return item.info
        return None

    def sample(self, i: int, world_s: float) -> Message:
        """The report vessel ``i`` would make at ``world_s`` (for sizing frames)."""
        return self._message(i, world_s)

    def _message(self, i: int, world_s: float) -> Message:
        ob = self.vessels[i]
        x, y = ob.position_at(world_s)
        lat, lon, _ = enu_to_geodetic(x, y, 0.0, self.origin)
        course_rad, speed_m_s = ob.course_speed_at(world_s)
        cog_cdeg = int(round(math.degrees(course_rad) * 100.0)) % 36000
        size_m = max(1, int(round(ob.radius_m)))
        name = (ob.name or f"OBSTACLE {i}").upper().encode("ascii", "replace")[:20]
        flags = (
            mavlink2.AIS_FLAGS_POSITION_ACCURACY
            | mavlink2.AIS_FLAGS_VALID_COG
            | mavlink2.AIS_FLAGS_VALID_VELOCITY
            | mavlink2.AIS_FLAGS_VALID_DIMENSIONS
            | mavlink2.AIS_FLAGS_VALID_NAME
        )
        status = (
            mavlink2.AIS_NAV_STATUS_ANCHORED
            if speed_m_s < 0.5 * KNOT_M_S
            else mavlink2.AIS_NAV_STATUS_UNDER_WAY
        )
        return mavlink2.MAVLink_ais_vessel_message(
            ob.mmsi or 970_000_001 + i,
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            cog_cdeg,
            cog_cdeg,  # heading = COG: the simulated vessel has no drift or leeway
            min(65534, int(round(speed_m_s * 100.0))),
            0,
            status,
            mavlink2.AIS_TYPE_UNKNOWN,
            size_m,
            size_m,
            min(255, size_m),
            min(255, size_m),
            b"",
            name,
            0,
            flags,
        )
