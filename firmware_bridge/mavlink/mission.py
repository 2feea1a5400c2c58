"""Missions: the MAVLink mission protocol over a :class:`~.link.Link`, QGroundControl ``.plan``
files, mission items -> an ENU route, and progress reports.

Download (what the runtime does with the control unit's mission)::

    us                                   vehicle
    MISSION_REQUEST_LIST  ───────────►
                          ◄───────────   MISSION_COUNT(n)
    MISSION_REQUEST_INT(0) ──────────►                   (each item: timeout, then resend,
                          ◄───────────   MISSION_ITEM_INT(0)    up to ``retries`` times)
    ...                                  ...
    MISSION_ACK(ACCEPTED) ───────────►

Upload (ground stations, tools and tests) is the mirror image: MISSION_COUNT, the vehicle asks
for each item with MISSION_REQUEST_INT (or the legacy MISSION_REQUEST), then MISSION_ACK.

Items used (:func:`mission_route`):

- ``MAV_CMD_NAV_WAYPOINT`` (16) in a global frame: lat/lon (degE7) -> ENU metres with
  :func:`~.telemetry.geodetic_to_enu_m` at the telemetry's origin; ``param2`` is the
  acceptance radius (0: the caller's default);
- ``MAV_CMD_DO_CHANGE_SPEED`` (178): ``param2`` m/s applies to the legs *after* it
  (-1: no change, -2 or 0: back to the default cruise speed);
- every other command (and a waypoint in a local frame, or at lat = lon = 0) is ignored and
  logged; its sequence number is still reported as reached, in order, so a ground station
  walks through the whole list.

ArduPilot keeps its home position as item 0 of the mission; ``skip_home=True`` (the default
for missions downloaded from the vehicle) leaves it out of the route and out of the progress
reports. A ``.plan`` file has no home item (QGroundControl adds it when uploading).

Errors: :class:`MissionTimeout` (no answer after the retries; ``.stage`` and ``.seq``),
:class:`MissionRefused` (a MISSION_ACK with an error; ``.result``),
:class:`MissionProtocolError` (an answer that breaks the protocol). All are
:class:`~.link.LinkError`. A bad ``.plan`` file is a
:class:`~.settings.SettingsError` naming file, key and reason.
"""

from __future__ import annotations

import json
import logging
import math
import threading
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from seadrone.firmware_bridge.mavlink.codec import Message, mavlink2
from seadrone.firmware_bridge.mavlink.link import Link, LinkError, LinkTimeout
from seadrone.firmware_bridge.vessel.frames import GeodeticOrigin, geodetic_to_enu_m
from seadrone.firmware_bridge.vessel.settings import SettingsError

log = logging.getLogger(__name__)

MAV_CMD_NAV_WAYPOINT = int(mavlink2.MAV_CMD_NAV_WAYPOINT)
MAV_CMD_DO_CHANGE_SPEED = int(mavlink2.MAV_CMD_DO_CHANGE_SPEED)
MISSION_TYPE_MISSION = int(mavlink2.MAV_MISSION_TYPE_MISSION)
#: Frames whose x/y are latitude/longitude (degE7 in MISSION_ITEM_INT).
GLOBAL_FRAMES = frozenset(
    int(getattr(mavlink2, name))
    for name in (
        "MAV_FRAME_GLOBAL",
        "MAV_FRAME_GLOBAL_RELATIVE_ALT",
        "MAV_FRAME_GLOBAL_INT",
        "MAV_FRAME_GLOBAL_RELATIVE_ALT_INT",
        "MAV_FRAME_GLOBAL_TERRAIN_ALT",
        "MAV_FRAME_GLOBAL_TERRAIN_ALT_INT",
    )
)
DEGE7 = 1e7

_TARGETED = frozenset(
    {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"}
)


# --- errors --------------------------------------------------------------------------------


class MissionError(LinkError):
    """A mission exchange failed."""


class MissionTimeout(MissionError, LinkTimeout):
    """No answer after the retries. ``stage`` is what we waited for, ``seq`` the item."""

    def __init__(self, stage: str, seq: int | None, attempts: int) -> None:
        self.stage = stage
        self.seq = seq
        self.attempts = attempts
        item = f" for item {seq}" if seq is not None else ""
        super().__init__(f"no {stage}{item} after {attempts} attempt(s)")


class MissionRefused(MissionError):
    """The other side ended the exchange with a MISSION_ACK that is not ACCEPTED."""

    def __init__(self, result: int) -> None:
        self.result = result
        enum = mavlink2.enums["MAV_MISSION_RESULT"]
        name = enum[result].name if result in enum else str(result)
        super().__init__(f"mission refused: {name}")


class MissionProtocolError(MissionError):
    """An answer that breaks the protocol (wrong count, item out of range)."""


# --- items ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT as on the wire (``x``/``y`` degE7 in global frames)."""

    seq: int
    command: int
    frame: int = int(mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    current: int = 0
    autocontinue: int = 1

    @staticmethod
    def waypoint(
        seq: int, latitude_deg: float, longitude_deg: float, acceptance_radius_m: float = 0.0
    ) -> MissionItem:
        return MissionItem(
            seq,
            MAV_CMD_NAV_WAYPOINT,
            param2=acceptance_radius_m,
            x=int(round(latitude_deg * DEGE7)),
            y=int(round(longitude_deg * DEGE7)),
        )

    @staticmethod
    def change_speed(seq: int, speed_m_s: float) -> MissionItem:
        # param1 1 = ground speed; param3 -1 = throttle unchanged.
        return MissionItem(
            seq,
            MAV_CMD_DO_CHANGE_SPEED,
            frame=int(mavlink2.MAV_FRAME_MISSION),
            param1=1.0,
            param2=speed_m_s,
            param3=-1.0,
        )

    @property
    def latitude_deg(self) -> float:
        return self.x / DEGE7

    @property
    def longitude_deg(self) -> float:
        return self.y / DEGE7

    @staticmethod
    def from_message(msg: Message) -> MissionItem:
        return MissionItem(
            seq=int(msg.seq),
            command=int(msg.command),
            frame=int(msg.frame),
            param1=float(msg.param1),
            param2=float(msg.param2),
            param3=float(msg.param3),
            param4=float(msg.param4),
            x=int(msg.x),
            y=int(msg.y),
            z=float(msg.z),
            current=int(msg.current),
            autocontinue=int(msg.autocontinue),
        )

    def to_message(
        self, target_system: int, target_component: int, mission_type: int = MISSION_TYPE_MISSION
    ) -> Message:
        return mavlink2.MAVLink_mission_item_int_message(
            target_system,
            target_component,
            self.seq,
            self.frame,
            self.command,
            self.current,
            self.autocontinue,
            self.param1,
            self.param2,
            self.param3,
            self.param4,
            self.x,
            self.y,
            self.z,
            mission_type,
        )

    def renumbered(self, seq: int) -> MissionItem:
        return replace(self, seq=seq)


# --- the protocol client ---------------------------------------------------------------------


@dataclass(frozen=True)
class MissionSettings:
    """Timeouts of the exchange: each answer is awaited ``item_timeout_s``, a request is sent
    at most ``1 + retries`` times."""

    item_timeout_s: float = 1.0
    retries: int = 3
    mission_type: int = MISSION_TYPE_MISSION

    def __post_init__(self) -> None:
        if not (math.isfinite(self.item_timeout_s) and self.item_timeout_s > 0.0):
            raise ValueError(f"item_timeout_s must be > 0, got {self.item_timeout_s!r}")
        if self.retries < 0:
            raise ValueError(f"retries must be >= 0, got {self.retries}")


class _Inbox:
    """Messages from the link's listener to a waiting exchange (waits on the link's clock)."""

    def __init__(self) -> None:
        self._items: deque[Message] = deque()
        self._lock = threading.Lock()
        self.arrived = threading.Event()

    def put(self, msg: Message) -> None:
        with self._lock:
            self._items.append(msg)
        self.arrived.set()

    def pop(self) -> Message | None:
        with self._lock:
            return self._items.popleft() if self._items else None


class MissionClient:
    """Download, upload and clear the vehicle's mission over an open :class:`Link`.

    One exchange at a time per client (the methods block; call them from a worker thread,
    not from a control loop). Only answers addressed to our system/component (or broadcast)
    are used, so a ground station's exchange on the same vehicle does not confuse ours.
    """

    def __init__(self, link: Link, settings: MissionSettings | None = None) -> None:
        self.link = link
        self.settings = settings or MissionSettings()

    # --- plumbing ---------------------------------------------------------------------

    def _ours(self, msg: Message) -> bool:
        if msg.get_type() not in _TARGETED:
            return False
        s = self.link.settings
        if int(getattr(msg, "mission_type", 0)) != self.settings.mission_type:
            return False
        return int(msg.target_system) in (0, s.source_system) and int(msg.target_component) in (
            0,
            s.source_component,
        )

    @contextmanager
    def _inbox(self) -> Iterator[_Inbox]:
        inbox = _Inbox()

        def listener(msg: Message, _received_s: float) -> None:
            if self._ours(msg):
                inbox.put(msg)

        remove = self.link.add_listener(listener)
        try:
            yield inbox
        finally:
            remove()

    def _await(
        self,
        inbox: _Inbox,
        accept: Callable[[Message], bool],
        deadline_s: float,
    ) -> Message | None:
        clock = self.link.clock
        while True:
            inbox.arrived.clear()  # before looking: a message put after this sets it again
            msg = inbox.pop()
            if msg is None:
                remaining = deadline_s - clock.now_s()
                if remaining <= 0.0 or not clock.wait(inbox.arrived, remaining):
                    return None
                continue
            if accept(msg):
                return msg

    def _exchange(
        self,
        inbox: _Inbox,
        request: Message,
        accept: Callable[[Message], bool],
        stage: str,
        seq: int | None,
    ) -> Message:
        tries = 1 + self.settings.retries
        for attempt in range(tries):
            if attempt:
                log.info("mission: resending for %s (item %s), attempt %d", stage, seq, attempt + 1)
            self.link.send(request)
            got = self._await(inbox, accept, self.link.clock.now_s() + self.settings.item_timeout_s)
            if got is not None:
                return got
        raise MissionTimeout(stage, seq, tries)

    def _target(self) -> tuple[int, int]:
        s = self.link.settings
        return s.vehicle_system, s.vehicle_component

    # --- download ----------------------------------------------------------------------

    def count(self) -> int:
        """MISSION_REQUEST_LIST -> the vehicle's MISSION_COUNT (no items are fetched; the
        exchange is closed with MISSION_ACK as ArduPilot expects)."""
        with self._inbox() as inbox:
            n = self._request_count(inbox)
            self._send_ack(int(mavlink2.MAV_MISSION_ACCEPTED))
        return n

    def _request_count(self, inbox: _Inbox) -> int:
        ts, tc = self._target()
        reply = self._exchange(
            inbox,
            mavlink2.MAVLink_mission_request_list_message(ts, tc, self.settings.mission_type),
            lambda m: m.get_type() == "MISSION_COUNT",
            "MISSION_COUNT",
            None,
        )
        return int(reply.count)

    def download(self) -> list[MissionItem]:
        """The whole mission, item 0 first. Raises MissionTimeout / MissionProtocolError."""
        ts, tc = self._target()
        with self._inbox() as inbox:
            n = self._request_count(inbox)
            items: list[MissionItem] = []
            for seq in range(n):

                def is_item(m: Message, seq: int = seq) -> bool:
                    if m.get_type() == "MISSION_ACK":
                        raise MissionRefused(int(m.type))
                    return m.get_type() == "MISSION_ITEM_INT" and int(m.seq) == seq

                reply = self._exchange(
                    inbox,
                    mavlink2.MAVLink_mission_request_int_message(
                        ts, tc, seq, self.settings.mission_type
                    ),
                    is_item,
                    "MISSION_ITEM_INT",
                    seq,
                )
                items.append(MissionItem.from_message(reply))
            if n:
                self._send_ack(int(mavlink2.MAV_MISSION_ACCEPTED))
        return items

    def _send_ack(self, result: int) -> None:
        ts, tc = self._target()
        self.link.send(
            mavlink2.MAVLink_mission_ack_message(ts, tc, result, self.settings.mission_type)
        )

    # --- upload / clear ------------------------------------------------------------------

    def upload(self, items: Sequence[MissionItem]) -> None:
        """Replace the vehicle's mission. Items are renumbered 0..n-1 in the given order.

        Waits for each request; on a timeout the last message is sent again (the count
        before the first request, else the last item). Raises MissionRefused on an error
        ACK, MissionTimeout when the vehicle stops asking, MissionProtocolError when it asks
        for an item that does not exist.
        """
        ts, tc = self._target()
        mt = self.settings.mission_type
        numbered = [it.renumbered(i) for i, it in enumerate(items)]
        per_try_s = self.settings.item_timeout_s
        with self._inbox() as inbox:
            last: Message = mavlink2.MAVLink_mission_count_message(ts, tc, len(numbered), mt)
            stage, seq = "MISSION_REQUEST_INT", 0 if numbered else None
            attempts = 0
            self.link.send(last)
            while True:
                got = self._await(
                    inbox,
                    lambda m: (
                        m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
                    ),
                    self.link.clock.now_s() + per_try_s,
                )
                if got is None:
                    attempts += 1
                    if attempts > self.settings.retries:
                        raise MissionTimeout(stage if numbered else "MISSION_ACK", seq, attempts)
                    self.link.send(last)
                    continue
                if got.get_type() == "MISSION_ACK":
                    if int(got.type) != int(mavlink2.MAV_MISSION_ACCEPTED):
                        raise MissionRefused(int(got.type))
                    return
                want = int(got.seq)
                if not 0 <= want < len(numbered):
                    raise MissionProtocolError(
                        f"vehicle asked for item {want} of a {len(numbered)}-item mission"
                    )
                attempts = 0
                last = numbered[want].to_message(ts, tc, mt)
                stage, seq = (
                    ("MISSION_ACK", None)
                    if want == len(numbered) - 1
                    else ("MISSION_REQUEST_INT", want + 1)
                )
                self.link.send(last)

    def clear(self) -> None:
        """MISSION_CLEAR_ALL -> MISSION_ACK (retried)."""
        ts, tc = self._target()
        with self._inbox() as inbox:
            ack = self._exchange(
                inbox,
                mavlink2.MAVLink_mission_clear_all_message(ts, tc, self.settings.mission_type),
                lambda m: m.get_type() == "MISSION_ACK",
                "MISSION_ACK",
                None,
            )
        if int(ack.type) != int(mavlink2.MAV_MISSION_ACCEPTED):
            raise MissionRefused(int(ack.type))


# --- items -> route ----------------------------------------------------------------------------


@dataclass(frozen=True)
class RouteWaypoint:
    """One waypoint of the route: ENU metres, the speed of the leg *into* it (None: cruise)."""

    seq: int
    x_m: float
    y_m: float
    speed_m_s: float | None
    acceptance_radius_m: float


@dataclass(frozen=True)
class MissionRoute:
    """The flyable part of a mission, and the sequence numbers to report as reached.

    ``reports_before[i]`` are the items reported reached when waypoint ``i`` becomes the
    target (the non-waypoint items before it); ``trailing`` are the items after the last
    waypoint (reported with it)."""

    waypoints: tuple[RouteWaypoint, ...]
    item_count: int
    reports_before: tuple[tuple[int, ...], ...]
    trailing: tuple[int, ...]
    ignored: tuple[int, ...]
    first_seq: int  # the first item reported (1 when the home item is skipped)


def mission_route(
    items: Sequence[MissionItem],
    origin: GeodeticOrigin,
    skip_home: bool,
    default_acceptance_radius_m: float = 2.0,
) -> MissionRoute:
    """Waypoints (ENU at ``origin``) and speeds from mission items; others are logged."""
    waypoints: list[RouteWaypoint] = []
    reports_before: list[tuple[int, ...]] = []
    pending: list[int] = []
    ignored: list[int] = []
    speed: float | None = None
    first = 1 if skip_home and items else 0
    for it in items[first:]:
        if it.command == MAV_CMD_NAV_WAYPOINT:
            if it.frame not in GLOBAL_FRAMES:
                log.warning("mission item %d: waypoint in frame %d ignored", it.seq, it.frame)
            elif it.x == 0 and it.y == 0:
                log.warning("mission item %d: waypoint at lat = lon = 0 ignored", it.seq)
            else:
                east_m, north_m, _ = geodetic_to_enu_m(
                    it.latitude_deg, it.longitude_deg, origin.altitude_m, origin
                )
                radius = it.param2 if it.param2 > 0.0 else default_acceptance_radius_m
                waypoints.append(RouteWaypoint(it.seq, east_m, north_m, speed, radius))
                reports_before.append(tuple(pending))
                pending = []
                continue
            ignored.append(it.seq)
        elif it.command == MAV_CMD_DO_CHANGE_SPEED:
            if it.param2 > 0.0:
                speed = float(it.param2)
            elif it.param2 == -2.0 or it.param2 == 0.0:
                speed = None
        else:
            log.info("mission item %d: command %d ignored", it.seq, it.command)
            ignored.append(it.seq)
        pending.append(it.seq)
    return MissionRoute(
        tuple(waypoints), len(items), tuple(reports_before), tuple(pending), tuple(ignored), first
    )


# --- progress reports ---------------------------------------------------------------------------


@dataclass
class MissionProgress:
    """Tells a ground station where the mission is: MISSION_CURRENT (on change and every
    ``period_s``) and MISSION_ITEM_REACHED once per item, in order.

    ArduPilot sends these itself in AUTO; with the companion steering in MANUAL it is the
    companion that knows, so the runtime sends them on its link (the autopilot routes them
    to the ground station).
    """

    link: Link
    route: MissionRoute
    period_s: float = 1.0
    reached: list[int] = field(default_factory=list)
    current_seq: int = -1
    _target: int = 0  # index of the waypoint being flown to
    _last_sent_s: float = -math.inf

    def start(self, now_s: float) -> None:
        """The route starts: report the items before the first waypoint, name the target."""
        if self.route.waypoints:
            self._report(self.route.reports_before[0])
            self._set_current(self.route.waypoints[0].seq, now_s)

    @property
    def finished(self) -> bool:
        return self._target >= len(self.route.waypoints)

    def waypoint_reached(self, index: int, now_s: float) -> None:
        """Waypoint ``index`` (and every one before it) is reached."""
        wps = self.route.waypoints
        while self._target <= index and self._target < len(wps):
            self._report((wps[self._target].seq,))
            self._target += 1
            if self._target < len(wps):
                self._report(self.route.reports_before[self._target])
                self._set_current(wps[self._target].seq, now_s)
            else:
                self._report(self.route.trailing)
                self._set_current(wps[-1].seq, now_s)

    def tick(self, now_s: float) -> None:
        if self.current_seq >= 0 and now_s - self._last_sent_s >= self.period_s:
            self._send_current(now_s)

    def _set_current(self, seq: int, now_s: float) -> None:
        if seq != self.current_seq:
            self.current_seq = seq
            self._send_current(now_s)

    def _send_current(self, now_s: float) -> None:
        self._last_sent_s = now_s
        state = (
            int(mavlink2.MISSION_STATE_COMPLETE)
            if self.finished
            else int(mavlink2.MISSION_STATE_ACTIVE)
        )
        self.link.send(
            mavlink2.MAVLink_mission_current_message(
                self.current_seq, self.route.item_count, state, 0
            )
        )

    def _report(self, seqs: Sequence[int]) -> None:
        for seq in seqs:
            if seq not in self.reached:
                self.reached.append(seq)
                self.link.send(mavlink2.MAVLink_mission_item_reached_message(seq))


# --- QGroundControl .plan files ------------------------------------------------------------------


def load_plan(path: str | Path) -> list[MissionItem]:
    """A QGroundControl ``.plan`` (JSON) -> mission items, numbered from 0 (no home item).

    Reads ``mission.items``: each a ``SimpleItem`` with ``command`` and seven ``params``
    (for waypoints latitude at ``params[4]``, longitude at ``params[5]``, degrees). Complex
    items (survey, corridor scan) are refused: QGroundControl can export them as waypoints.
    Raises SettingsError naming the file, the key and the reason.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise SettingsError(p, "", f"cannot read: {e.strerror or e}") from None
    try:
        data: Any = json.loads(text)
    except json.JSONDecodeError as e:
        raise SettingsError(p, "", f"not JSON: {e.msg} at line {e.lineno}") from None
    if not isinstance(data, dict):
        raise SettingsError(p, "", "must be a JSON object (a QGroundControl .plan)")
    if data.get("fileType", "Plan") != "Plan":
        raise SettingsError(p, "fileType", f"must be 'Plan', got {data.get('fileType')!r}")
    mission = data.get("mission")
    if not isinstance(mission, dict):
        raise SettingsError(p, "mission", "missing or not an object")
    raw_items = mission.get("items")
    if not isinstance(raw_items, list):
        raise SettingsError(p, "mission.items", "missing or not a list")
    items: list[MissionItem] = []
    for i, raw in enumerate(raw_items):
        key = f"mission.items[{i}]"
        if not isinstance(raw, dict):
            raise SettingsError(p, key, "must be an object")
        kind = raw.get("type", "SimpleItem")
        if kind != "SimpleItem":
            raise SettingsError(
                p, f"{key}.type", f"{kind!r} is not supported (export it as waypoints)"
            )
        command = raw.get("command")
        if isinstance(command, bool) or not isinstance(command, int) or command < 0:
            raise SettingsError(p, f"{key}.command", f"must be a MAV_CMD number, got {command!r}")
        frame = raw.get("frame", int(mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT))
        if isinstance(frame, bool) or not isinstance(frame, int):
            raise SettingsError(p, f"{key}.frame", f"must be a MAV_FRAME number, got {frame!r}")
        params = raw.get("params")
        if not isinstance(params, list) or len(params) != 7:
            raise SettingsError(p, f"{key}.params", "must be a list of 7 numbers")
        values: list[float] = []
        for j, v in enumerate(params):
            if v is None:  # QGC writes NaN as null for "unused"
                values.append(0.0)
                continue
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise SettingsError(p, f"{key}.params[{j}]", f"must be a number, got {v!r}")
            values.append(float(v))
        lat, lon = values[4], values[5]
        if command == MAV_CMD_NAV_WAYPOINT:
            if not -90.0 <= lat <= 90.0:
                raise SettingsError(p, f"{key}.params[4]", f"latitude out of range: {lat}")
            if not -180.0 <= lon <= 180.0:
                raise SettingsError(p, f"{key}.params[5]", f"longitude out of range: {lon}")
        speed = values[1]
        if command == MAV_CMD_DO_CHANGE_SPEED and not (speed > 0.0 or speed in (-1.0, -2.0)):
            raise SettingsError(p, f"{key}.params[1]", f"speed must be > 0 m/s, got {speed}")
        global_frame = frame in GLOBAL_FRAMES
        items.append(
            MissionItem(
                seq=len(items),
                command=command,
                frame=frame,
                param1=values[0],
                param2=values[1],
                param3=values[2],
                param4=values[3],
                x=int(round(lat * DEGE7)) if global_frame else int(round(lat)),
                y=int(round(lon * DEGE7)) if global_frame else int(round(lon)),
                z=values[6],
                autocontinue=int(bool(raw.get("autoContinue", True))),
            )
        )
    return items


__all__ = [
    "MAV_CMD_DO_CHANGE_SPEED",
    "MAV_CMD_NAV_WAYPOINT",
    "MissionClient",
    "MissionError",
    "MissionItem",
    "MissionProgress",
    "MissionProtocolError",
    "MissionRefused",
    "MissionRoute",
    "MissionSettings",
    "MissionTimeout",
    "RouteWaypoint",
    "load_plan",
    "mission_route",
]
