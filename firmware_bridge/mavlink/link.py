"""The MAVLink link to the control unit: transport + codec under one adapter.

::

    Link  (this module: heartbeats, vehicle watch, acks, params, reconnects, tlog)
      └─ Codec      (codec.py: pymavlink's generated MAVLink 2 class, signing)
          └─ Transport  (transport.py: pyserial device / pty, or a UDP socket)

Typical use from the runtime::

    with Link(LinkSettings("/dev/serial0", baud=57600)) as link:
        link.wait_vehicle(timeout_s=10.0)
        link.set_message_interval(MSG_ID_ATTITUDE, rate_hz=10.0)   # waits for COMMAND_ACK
        link.add_listener(telemetry.update)                         # msg, received_s

All times are the link's clock's seconds (``clock.py``: ``time.monotonic()`` by default). One
I/O thread reads, decodes, dispatches and sends our heartbeat; any thread may send. With
``io_thread=False`` (lockstep, on a simulated clock) there is no I/O thread: whoever drives
the clock calls :meth:`Link.pump`, which does one non-blocking pass of the same work.
Only messages from the configured vehicle system *and* component reach listeners and waiters
(another system is ``foreign_frames``, the vehicle's system id with another component is
``impostor_frames`` in :class:`LinkStats`: a second component cannot feed telemetry or a
heartbeat). With ``udpin`` the transport answers only a peer that has proven itself
(:meth:`Link._proves`: a datagram holding a frame from the vehicle's system/component that
the codec accepts, i.e. validly signed when signing is on; or one of ``udpin_peers``), and
while that peer is heard from another one cannot take its place (transport.py).

System ids: ArduPilot accepts ``RC_CHANNELS_OVERRIDE`` only from ``SYSID_MYGCS`` (default
255), and its GCS failsafe counts heartbeats from that id. So the link's *source system* is
configurable and defaults to 255, while its *component* is ``MAV_COMP_ID_ONBOARD_COMPUTER``
(191) and its heartbeat says ``MAV_TYPE_ONBOARD_CONTROLLER`` / ``MAV_AUTOPILOT_INVALID``: we
are the companion computer speaking with the GCS's system id. If a real GCS also runs as 255,
give it another id (MAVProxy ``--source-system``) or set ``SYSID_MYGCS`` to ours.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

from seadrone.firmware_bridge.mavlink.clock import WALL_CLOCK, Clock
from seadrone.firmware_bridge.mavlink.codec import (
    Codec,
    Message,
    TlogWriter,
    load_signing_key,
    mavlink2,
)
from seadrone.firmware_bridge.mavlink.transport import (
    Transport,
    TransportLost,
    UdpTransport,
    make_transport,
)
from seadrone.firmware_bridge.vessel.settings import Table

log = logging.getLogger(__name__)

#: At close, how long the ``.tlog`` writer may take to write what is queued (a stalled disk
#: must not hold the shutdown past systemd's 5 s stop timeout).
_TLOG_CLOSE_S = 2.0

Listener = Callable[[Message, float], None]


class LinkError(Exception):
    """Base of the link's typed errors."""


class LinkDownError(LinkError):
    """The transport is not open (device gone, reconnecting): nothing was sent."""


class LinkTimeout(LinkError):
    """We waited and the expected message did not arrive."""


class VehicleTimeout(LinkTimeout):
    """No heartbeat from the configured vehicle system id."""


class MessageTimeout(LinkTimeout):
    """A requested message (PARAM_VALUE, AUTOPILOT_VERSION, ...) did not arrive."""


class CommandTimeout(LinkTimeout):
    """A COMMAND_LONG was sent (with retries) and no COMMAND_ACK came back. Note that a
    vehicle with signing enabled silently drops unsigned commands: that ends here too."""

    def __init__(self, command: int, attempts: int, waited_s: float) -> None:
        self.command = command
        super().__init__(
            f"command {command_name(command)} not acknowledged after {attempts} attempt(s), "
            f"{waited_s:.1f} s"
        )


class CommandRefused(LinkError):
    """The vehicle answered a command with a COMMAND_ACK whose result is not ACCEPTED."""

    def __init__(self, command: int, result: int) -> None:
        self.command = command
        self.result = result
        super().__init__(f"command {command_name(command)} refused: {result_name(result)}")


def command_name(command: int) -> str:
    entry = mavlink2.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else str(command)


def result_name(result: int) -> str:
    entry = mavlink2.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else str(result)


def companion_heartbeat() -> Message:
    """Our heartbeat: a companion computer, not an autopilot."""
    return mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
        mavlink2.MAV_AUTOPILOT_INVALID,
        0,
        0,
        mavlink2.MAV_STATE_ACTIVE,
        3,
    )


@dataclass(frozen=True)
class LinkSettings:
    """How to reach the control unit. Every field has the default a Pi on its UART needs.

    ==========================  ==================================================
    ``endpoint``                ``/dev/serial0``, ``udpin:HOST:PORT``, ``udpout:HOST:PORT``
    ``baud``                    serial speed (ignored for UDP)
    ``source_system``           our system id; must equal the vehicle's SYSID_MYGCS
    ``source_component``        our component id (191 = onboard computer)
    ``vehicle_system``          only messages from this system id are used
    ``vehicle_component``       the autopilot's component (its heartbeat is watched)
    ``heartbeat_period_s``      our heartbeat period
    ``vehicle_timeout_s``       silence after which the vehicle counts as lost
    ``reconnect_period_s``      how often a missing device/socket is retried
    ``command_timeout_s``       wait for one COMMAND_ACK / PARAM_VALUE
    ``command_retries``         resends after the first attempt
    ``signing_key_path``        raw 32-byte MAVLink 2 key; unsigned frames are refused
    ``signing_link_id``         link id written into our signatures
    ``tlog_path``               write every frame sent and received to this .tlog
    ``udpin_peers``             ``udpin`` only: the hosts (or host:port) it may answer
    ==========================  ==================================================
    """

    endpoint: str
    baud: int = 57600
    source_system: int = 255
    source_component: int = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER
    vehicle_system: int = 1
    vehicle_component: int = mavlink2.MAV_COMP_ID_AUTOPILOT1
    heartbeat_period_s: float = 1.0
    vehicle_timeout_s: float = 3.0
    reconnect_period_s: float = 0.5
    command_timeout_s: float = 1.0
    command_retries: int = 2
    signing_key_path: str | None = None
    signing_link_id: int = 0
    tlog_path: str | None = None
    udpin_peers: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("source_system", "vehicle_system"):
            if not 1 <= getattr(self, name) <= 255:
                raise ValueError(f"link.{name}: must be 1..255, got {getattr(self, name)}")
        for name in ("source_component", "vehicle_component", "signing_link_id"):
            if not 0 <= getattr(self, name) <= 255:
                raise ValueError(f"link.{name}: must be 0..255, got {getattr(self, name)}")
        for name in (
            "heartbeat_period_s",
            "vehicle_timeout_s",
            "reconnect_period_s",
            "command_timeout_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"link.{name}: must be > 0, got {value!r}")
        if self.command_retries < 0:
            raise ValueError(f"link.command_retries: must be >= 0, got {self.command_retries}")
        if self.baud <= 0:
            raise ValueError(f"link.baud: must be > 0, got {self.baud}")

    @staticmethod
    def from_table(t: Table) -> LinkSettings:
        """Read a ``[link]`` TOML table (keys as the field names); unknown keys are refused."""
        d = LinkSettings("x")
        s = LinkSettings(
            endpoint=t.string("endpoint"),
            baud=t.integer("baud", d.baud, minimum=1),
            source_system=t.integer("source_system", d.source_system, minimum=1, maximum=255),
            source_component=t.integer(
                "source_component", d.source_component, minimum=0, maximum=255
            ),
            vehicle_system=t.integer("vehicle_system", d.vehicle_system, minimum=1, maximum=255),
            vehicle_component=t.integer(
                "vehicle_component", d.vehicle_component, minimum=0, maximum=255
            ),
            heartbeat_period_s=t.number("heartbeat_period_s", d.heartbeat_period_s, positive=True),
            vehicle_timeout_s=t.number("vehicle_timeout_s", d.vehicle_timeout_s, positive=True),
            reconnect_period_s=t.number("reconnect_period_s", d.reconnect_period_s, positive=True),
            command_timeout_s=t.number("command_timeout_s", d.command_timeout_s, positive=True),
            command_retries=t.integer("command_retries", d.command_retries, minimum=0),
            signing_key_path=t.string("signing_key_path", "") or None,
            signing_link_id=t.integer("signing_link_id", 0, minimum=0, maximum=255),
            tlog_path=t.string("tlog_path", "") or None,
            udpin_peers=_udpin_peers(t),
        )
        t.finish()
        return s


def _udpin_peers(t: Table) -> tuple[str, ...]:
    raw = t.raw("udpin_peers")
    raw = [] if raw is None else raw
    if not isinstance(raw, list) or len(raw) > 16:
        raise t.error("udpin_peers", "must be a list of at most 16 host or host:port strings")
    peers = []
    for item in raw:
        if not isinstance(item, str) or not 0 < len(item) <= 255 or "\x00" in item:
            raise t.error("udpin_peers", f"not a host or host:port: {item!r}")
        peers.append(item)
    return tuple(peers)


@dataclass
class LinkStats:
    """Counters since :meth:`Link.open` (read a snapshot with :meth:`Link.stats`)."""

    frames_received: int = 0
    frames_sent: int = 0
    bytes_received: int = 0
    bytes_sent: int = 0
    bad_frames: int = 0
    unsigned_rejected: int = 0
    foreign_frames: int = 0
    impostor_frames: int = 0  # the vehicle's system id, another component: dropped
    component_frames: int = 0  # ... a component with its own listeners (perception)
    dropped_writes: int = 0
    transport_opens: int = 0
    transport_losses: int = 0
    vehicle_losses: int = 0
    last_error: str = ""


@dataclass(frozen=True)
class VehicleStatus:
    """What the vehicle's last heartbeat said, and how old it is."""

    alive: bool
    heartbeat_age_s: float
    armed: bool = False
    custom_mode: int = -1
    mav_type: int = -1
    autopilot: int = -1
    system_status: int = -1


class _Waiter:
    def __init__(self, predicate: Callable[[Message], bool]) -> None:
        self.predicate = predicate
        self.event = threading.Event()
        self.msg: Message | None = None


@dataclass
class _Watch:
    heartbeat: Message | None = None
    heartbeat_s: float = -math.inf
    alive: bool = False


class Link:
    """One MAVLink connection to the vehicle (see the module docstring).

    ``open()`` starts the I/O thread and returns at once (the device may appear later);
    ``close()`` stops it. The object is also a context manager.
    """

    def __init__(
        self,
        settings: LinkSettings,
        transport: Transport | None = None,
        clock: Clock | None = None,
        io_thread: bool = True,
    ) -> None:
        self.settings = settings
        self.clock: Clock = clock or WALL_CLOCK
        self.io_thread = io_thread
        self.transport: Transport = transport or make_transport(settings.endpoint, settings.baud)
        key = load_signing_key(settings.signing_key_path) if settings.signing_key_path else None
        self._signing_key = key
        # SiK radios inject unsigned RADIO_STATUS frames; ArduPilot accepts those too.
        self.codec = Codec(
            settings.source_system,
            settings.source_component,
            key,
            settings.signing_link_id,
            allow_unsigned=frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS}),
        )
        if isinstance(self.transport, UdpTransport) and self.transport.listen:
            self.transport.set_peer_policy(
                self._proves, settings.udpin_peers, settings.vehicle_timeout_s
            )
        self._stats = LinkStats()
        self._lock = threading.Lock()  # guards stats, watch, latest, waiters, listeners
        self._tx_lock = threading.Lock()  # one frame at a time on the wire, in seq order
        self._watch = _Watch()
        self._latest: dict[str, tuple[Message, float]] = {}
        self._waiters: list[_Waiter] = []
        self._listeners: list[Listener] = []
        self._component_listeners: dict[int, list[Listener]] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._tlog: TlogWriter | None = None
        #: Makes the ``.tlog`` writer at :meth:`open` (tests inject a slow disk here).
        self.make_tlog: Callable[[str], TlogWriter] = TlogWriter
        self._closed_tlog: TlogWriter | None = None
        self._opened = False
        self._next_open_s = 0.0
        self._next_heartbeat_s = 0.0

    # --- lifecycle -------------------------------------------------------------------

    def open(self) -> Link:
        if self._opened:
            return self
        self._opened = True
        if self.settings.tlog_path:
            # Its own writer thread: no sender of a frame (the control loop, the override
            # sender, this I/O thread) ever waits for the disk.
            self._tlog = self.make_tlog(self.settings.tlog_path)
        self._stop.clear()
        self._next_open_s = self._next_heartbeat_s = 0.0
        if self.io_thread:
            self._thread = threading.Thread(target=self._run, name="mavlink-link", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._opened = False
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        with self._tx_lock:
            self.transport.close()
            if self._tlog is not None:
                self._tlog.close(_TLOG_CLOSE_S)
                self._closed_tlog, self._tlog = self._tlog, None

    def __enter__(self) -> Link:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- state -----------------------------------------------------------------------

    def now_s(self) -> float:
        """The clock every ``received_s`` and age on this link uses."""
        return self.clock.now_s()

    @property
    def connected(self) -> bool:
        """The transport is open (says nothing about the vehicle: see :meth:`vehicle`)."""
        return self.transport.is_open

    def stats(self) -> LinkStats:
        with self._lock:
            return replace(self._stats)

    def tlog_counts(self) -> dict[str, int] | None:
        """The ``.tlog`` writer's counts (frames written, dropped, errors, rotations), or None
        without a ``.tlog``; kept after :meth:`close` for the run's summary."""
        tlog = self._tlog or self._closed_tlog
        return tlog.counts() if tlog is not None else None

    def vehicle(self, now_s: float | None = None) -> VehicleStatus:
        """The vehicle's state from its last heartbeat; ``alive`` is False after
        ``vehicle_timeout_s`` of silence."""
        now = self.now_s() if now_s is None else now_s
        with self._lock:
            hb, t = self._watch.heartbeat, self._watch.heartbeat_s
        age = now - t
        if hb is None:
            return VehicleStatus(alive=False, heartbeat_age_s=math.inf)
        return VehicleStatus(
            alive=age <= self.settings.vehicle_timeout_s,
            heartbeat_age_s=age,
            armed=bool(hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED),
            custom_mode=int(hb.custom_mode),
            mav_type=int(hb.type),
            autopilot=int(hb.autopilot),
            system_status=int(hb.system_status),
        )

    def latest(self, msg_type: str) -> tuple[Message, float] | None:
        """The newest accepted message of a type and when it arrived, or None."""
        with self._lock:
            return self._latest.get(msg_type)

    def add_component_listener(self, component: int, listener: Listener) -> Callable[[], None]:
        """Call ``listener(msg, received_s)`` for every message from ``component`` of the
        vehicle's system (the perception computer: docs/perception.md). Its frames reach only
        these listeners, never telemetry, waiters or the heartbeat watch. Returns a remover."""
        with self._lock:
            self._component_listeners.setdefault(component, []).append(listener)

        def remove() -> None:
            with self._lock:
                held = self._component_listeners.get(component, [])
                if listener in held:
                    held.remove(listener)

        return remove

    def add_listener(self, listener: Listener) -> Callable[[], None]:
        """Call ``listener(msg, received_s)`` in the I/O thread for every vehicle message.
        Returns a function that removes it. A listener that raises is logged, not fatal."""
        with self._lock:
            self._listeners.append(listener)

        def remove() -> None:
            with self._lock:
                if listener in self._listeners:
                    self._listeners.remove(listener)

        return remove

    # --- sending ---------------------------------------------------------------------

    def send(self, msg: Message) -> bool:
        """Encode and write one message. Raises :class:`LinkDownError` when the transport is
        not open; returns False when the transport dropped it (no UDP peer yet, tty full)."""
        with self._tx_lock:
            if not self.transport.is_open:
                raise LinkDownError(f"{self.transport.description}: not connected")
            frame = self.codec.encode(msg)
            try:
                sent = self.transport.write(frame)
            except TransportLost as e:
                self._note_loss(str(e))
                raise LinkDownError(str(e)) from None
            if self._tlog is not None:
                self._tlog.write(frame)
        with self._lock:
            if sent:
                self._stats.frames_sent += 1
                self._stats.bytes_sent += len(frame)
            else:
                self._stats.dropped_writes += 1
        return sent

    def wait_vehicle(self, timeout_s: float) -> VehicleStatus:
        """Block until the vehicle's heartbeat is fresh; :class:`VehicleTimeout` if not."""
        deadline = self.now_s() + timeout_s
        while True:
            status = self.vehicle()
            if status.alive:
                return status
            if self.now_s() >= deadline:
                raise VehicleTimeout(
                    f"no heartbeat from system {self.settings.vehicle_system} within "
                    f"{timeout_s:.1f} s on {self.transport.description}"
                )
            self.clock.sleep(0.02)

    def command_long(
        self,
        command: int,
        params: tuple[float, ...] = (),
        timeout_s: float | None = None,
        retries: int | None = None,
    ) -> Message:
        """Send COMMAND_LONG and wait for its COMMAND_ACK.

        Returns the ACK when the result is ACCEPTED. Raises :class:`CommandRefused` for any
        other result, :class:`CommandTimeout` when no ACK came after the retries, and
        :class:`LinkDownError` when nothing could be sent. IN_PROGRESS extends the wait.
        """
        if len(params) > 7:
            raise ValueError("COMMAND_LONG takes at most 7 parameters")
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        per_try_s = self.settings.command_timeout_s if timeout_s is None else timeout_s
        tries = 1 + (self.settings.command_retries if retries is None else retries)
        ours = self.settings.source_system

        def is_ack(m: Message) -> bool:
            # MAVLink 2 ACKs name their target; an ACK meant for another GCS is not ours.
            return (
                m.get_type() == "COMMAND_ACK"
                and m.command == command
                and m.target_system in (0, ours)
            )

        started = self.now_s()
        for attempt in range(tries):
            waiter = self._add_waiter(is_ack)
            try:
                self.send(
                    mavlink2.MAVLink_command_long_message(
                        self.settings.vehicle_system,
                        self.settings.vehicle_component,
                        command,
                        attempt,
                        *p,
                    )
                )
                deadline = self.now_s() + per_try_s
                while self.clock.wait(waiter.event, deadline - self.now_s()):
                    ack = waiter.msg
                    assert ack is not None
                    if ack.result == mavlink2.MAV_RESULT_IN_PROGRESS:
                        waiter.msg = None
                        waiter.event.clear()
                        deadline = self.now_s() + per_try_s
                        continue
                    if ack.result != mavlink2.MAV_RESULT_ACCEPTED:
                        raise CommandRefused(command, int(ack.result))
                    return ack
            finally:
                self._remove_waiter(waiter)
        raise CommandTimeout(command, tries, self.now_s() - started)

    def set_message_interval(self, message_id: int, rate_hz: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL (511); ``rate_hz <= 0`` stops the message."""
        interval_us = 1e6 / rate_hz if rate_hz > 0.0 else -1.0
        self.command_long(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, (message_id, interval_us))

    def request_rates(self, rates_hz: Mapping[int, float]) -> None:
        """Set several message rates (``telemetry.DEFAULT_MESSAGE_RATES_HZ`` is the runtime's
        choice); stops at the first refusal or timeout, which it raises."""
        for message_id, rate_hz in rates_hz.items():
            self.set_message_interval(message_id, rate_hz)

    def configure(self, params: Mapping[str, float]) -> dict[str, float]:
        """Set vehicle parameters (e.g. ``ardupilot.RECOMMENDED_ARDUPILOT_PARAMS``) and return
        what the vehicle now holds, so the caller can see a clamped or refused value."""
        return {name: self.param_set(name, value) for name, value in params.items()}

    def request_message(self, message_id: int, timeout_s: float | None = None) -> Message:
        """MAV_CMD_REQUEST_MESSAGE (512): ask for one message and return it."""
        wait_s = self.settings.command_timeout_s if timeout_s is None else timeout_s
        waiter = self._add_waiter(lambda m: m.get_msgId() == message_id)
        try:
            self.command_long(mavlink2.MAV_CMD_REQUEST_MESSAGE, (message_id,))
            if self.clock.wait(waiter.event, wait_s) and waiter.msg is not None:
                return waiter.msg
        finally:
            self._remove_waiter(waiter)
        raise MessageTimeout(f"message {message_id} acknowledged but not sent within {wait_s} s")

    def arm(self, force: bool = False) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM(1); ``force`` skips the pre-arm checks (21196)."""
        self.command_long(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, 21196.0 if force else 0.0))

    def disarm(self, force: bool = False) -> None:
        self.command_long(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, 21196.0 if force else 0.0))

    def set_mode(self, custom_mode: int) -> None:
        """MAV_CMD_DO_SET_MODE with a Rover custom mode number (see ``ardupilot.RoverMode``)."""
        self.command_long(
            mavlink2.MAV_CMD_DO_SET_MODE,
            (float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(custom_mode)),
        )

    def param_get(self, name: str, timeout_s: float | None = None) -> float:
        """PARAM_REQUEST_READ by name; the value from the PARAM_VALUE answer."""
        msg = self._param_exchange(
            name,
            mavlink2.MAVLink_param_request_read_message(
                self.settings.vehicle_system,
                self.settings.vehicle_component,
                name.encode("ascii"),
                -1,
            ),
            timeout_s,
        )
        return float(msg.param_value)

    def param_set(
        self,
        name: str,
        value: float,
        timeout_s: float | None = None,
        param_type: int = mavlink2.MAV_PARAM_TYPE_REAL32,
    ) -> float:
        """PARAM_SET and wait for the vehicle's PARAM_VALUE echo; returns the value it now
        holds (which a vehicle may have clamped). An unknown name times out, as ArduPilot
        does not answer for it."""
        msg = self._param_exchange(
            name,
            mavlink2.MAVLink_param_set_message(
                self.settings.vehicle_system,
                self.settings.vehicle_component,
                name.encode("ascii"),
                float(value),
                param_type,
            ),
            timeout_s,
        )
        return float(msg.param_value)

    def _param_exchange(self, name: str, request: Message, timeout_s: float | None) -> Message:
        per_try_s = self.settings.command_timeout_s if timeout_s is None else timeout_s
        for _ in range(1 + self.settings.command_retries):
            waiter = self._add_waiter(
                lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name
            )
            try:
                self.send(request)
                if self.clock.wait(waiter.event, per_try_s) and waiter.msg is not None:
                    return waiter.msg
            finally:
                self._remove_waiter(waiter)
        raise MessageTimeout(f"no PARAM_VALUE for {name!r}")

    # --- the I/O thread ------------------------------------------------------------

    def _add_waiter(self, predicate: Callable[[Message], bool]) -> _Waiter:
        w = _Waiter(predicate)
        with self._lock:
            self._waiters.append(w)
        return w

    def _remove_waiter(self, w: _Waiter) -> None:
        with self._lock:
            if w in self._waiters:
                self._waiters.remove(w)

    def _note_loss(self, reason: str) -> None:
        with self._lock:
            self._stats.transport_losses += 1
            self._stats.last_error = reason
            # Whatever the vehicle said before, it cannot reach us now.
            self._watch.heartbeat_s = -math.inf
        log.warning("link lost: %s (will reopen)", reason)

    def _run(self) -> None:
        while not self._stop.is_set():
            self._service(blocking=True)

    def pump(self) -> None:
        """Lockstep (``io_thread=False``): one non-blocking pass of the I/O thread's work:
        reopen a lost transport when due, send our heartbeat when due by the clock, read and
        dispatch everything that has arrived, update the vehicle watch."""
        if self._opened:
            self._service(blocking=False)

    def _service(self, blocking: bool) -> None:
        now = self.now_s()
        if not self.transport.is_open:
            if now < self._next_open_s:
                if blocking:
                    self._stop.wait(min(0.05, self._next_open_s - now))
                return
            self._next_open_s = now + self.settings.reconnect_period_s
            try:
                with self._tx_lock:
                    self.transport.open()
            except OSError as e:
                with self._lock:
                    self._stats.last_error = str(e)
                return
            with self._lock:
                self._stats.transport_opens += 1
            log.info("link open: %s", self.transport.description)
            self._next_heartbeat_s = now
        if now >= self._next_heartbeat_s:
            # Resync instead of bursting if the thread was starved.
            self._next_heartbeat_s = max(
                self._next_heartbeat_s + self.settings.heartbeat_period_s,
                now + 0.5 * self.settings.heartbeat_period_s,
            )
            try:
                self.send(companion_heartbeat())
            except LinkDownError:
                return
        timeout_s = min(0.05, max(0.0, self._next_heartbeat_s - now)) if blocking else 0.0
        while True:
            try:
                data = self.transport.read(timeout_s)
            except TransportLost as e:
                self._note_loss(str(e))
                return
            if data:
                self._handle_bytes(data)
            if blocking or not data:
                break
        self._update_watch()

    def _handle_bytes(self, data: bytes) -> None:
        received_s = self.now_s()
        with self._lock:
            self._stats.bytes_received += len(data)
        for msg in self.codec.decode(data):
            if msg.get_type() == "BAD_DATA":
                with self._lock:
                    self._stats.bad_frames += 1
                    if "signature" in str(getattr(msg, "reason", "")).lower():
                        self._stats.unsigned_rejected += 1
                continue
            if self._tlog is not None:
                with self._tx_lock:
                    if self._tlog is not None:
                        self._tlog.write(bytes(msg.get_msgbuf()))
            self._dispatch(msg, received_s)

    def _dispatch(self, msg: Message, received_s: float) -> None:
        with self._lock:
            self._stats.frames_received += 1
            if msg.get_srcSystem() != self.settings.vehicle_system:
                self._stats.foreign_frames += 1
                return
            if msg.get_srcComponent() != self.settings.vehicle_component:
                peers = list(self._component_listeners.get(msg.get_srcComponent(), ()))
                if not peers:
                    self._stats.impostor_frames += 1
                    return
                self._stats.component_frames += 1
            else:
                peers = []
        if peers:
            self._call(peers, msg, received_s)
            return
        with self._lock:
            msg_type = msg.get_type()
            if msg_type == "HEARTBEAT":
                self._watch.heartbeat = msg
                self._watch.heartbeat_s = received_s
            self._latest[msg_type] = (msg, received_s)
            for w in self._waiters:
                if w.msg is None and w.predicate(msg):
                    w.msg = msg
                    w.event.set()
            listeners = list(self._listeners)
        self._call(listeners, msg, received_s)

    @staticmethod
    def _call(listeners: list[Listener], msg: Message, received_s: float) -> None:
        for listener in listeners:
            try:
                listener(msg, received_s)
            except Exception:  # a faulty consumer must not stop the link
                log.exception("link listener %r failed on %s", listener, msg.get_type())

    def _proves(self, datagram: bytes) -> bool:
        """Whether a datagram from a new UDP address proves it is the vehicle: it holds a
        frame from the vehicle's system and component that a codec like ours accepts (so a
        valid signature when signing is on). A fresh codec: nothing of the link's moves."""
        probe = Codec(
            self.settings.source_system,
            self.settings.source_component,
            self._signing_key,
            self.settings.signing_link_id,
        )
        try:
            msgs = probe.decode(datagram)
        except Exception:
            return False
        return any(
            m.get_type() != "BAD_DATA"
            and m.get_srcSystem() == self.settings.vehicle_system
            and m.get_srcComponent() == self.settings.vehicle_component
            for m in msgs
        )

    def _update_watch(self) -> None:
        status = self.vehicle()
        with self._lock:
            was_alive = self._watch.alive
            self._watch.alive = status.alive
            if was_alive and not status.alive:
                self._stats.vehicle_losses += 1
        if was_alive != status.alive:
            if status.alive:
                log.info("vehicle %d: heartbeat", self.settings.vehicle_system)
            else:
                log.warning(
                    "vehicle %d: lost (%.1f s without heartbeat)",
                    self.settings.vehicle_system,
                    status.heartbeat_age_s,
                )


def open_link(endpoint: str, **overrides: object) -> Link:
    """Shorthand: ``open_link("udpout:127.0.0.1:14550", vehicle_timeout_s=2.0)``, opened."""
    settings = LinkSettings(endpoint, **overrides)  # type: ignore[arg-type]
    return Link(settings).open()


__all__ = [
    "CommandRefused",
    "CommandTimeout",
    "Link",
    "LinkDownError",
    "LinkError",
    "LinkSettings",
    "LinkStats",
    "LinkTimeout",
    "MessageTimeout",
    "VehicleStatus",
    "VehicleTimeout",
    "open_link",
]
