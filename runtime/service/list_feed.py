"""One of the vehicle's mission-protocol lists (the mission, the fence), kept by a thread.

ArduPilot tells only the uploader that a list changed: the upload ends with a MISSION_ACK
addressed to the ground station that sent it (``MissionItemProtocol::transfer_is_complete``).
So a feed reads its list again every ``poll_period_s`` and at once when it sees a MISSION_ACK
of its list's type addressed to someone else (the end of a ground station's upload, when the
telemetry link routes it to us). A download that fails keeps what was held before; a failure
is logged once per distinct reason (a vehicle that never answers would otherwise write a line
every second).
"""

from __future__ import annotations

import logging
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Generic, TypeVar

from seadrone.firmware_bridge.mavlink.codec import Message
from seadrone.firmware_bridge.mavlink.link import Link, LinkError
from seadrone.firmware_bridge.mavlink.mission import MissionItem
from seadrone.runtime.service.log import emit

#: What a list becomes once downloaded (the items themselves, or e.g. a parsed fence).
ListT = TypeVar("ListT")

#: How long a feed waits for the vehicle's heartbeat, and after a failed download, before it
#: tries again (seconds).
VEHICLE_WAIT_S = 0.2
RETRY_AFTER_FAILURE_S = 1.0


class ListFeed(ABC, Generic[ListT]):
    """Downloads a list in its own thread (never in the loop).

    ``snapshot()`` -> ``(version, value)``: version 0 and None until the first good download,
    then +1 for every download whose items differ from the previous one. ``error`` is why the
    last download failed (None after a good one). Subclasses say what the list is:
    ``event`` (the log event and thread name), ``noun``, ``mission_type`` (MAV_MISSION_TYPE),
    :meth:`_download` and :meth:`_describe`."""

    event: str
    #: What the list is called in log lines ("mission", "vehicle fence").
    noun: str
    mission_type: int
    #: Exceptions a download may raise besides the link's own (e.g. a fence that does not parse).
    parse_errors: tuple[type[Exception], ...] = ()

    def __init__(self, link: Link, poll_period_s: float) -> None:
        self.link = link
        self.poll_period_s = poll_period_s
        self._lock = threading.Lock()
        self._items: tuple[MissionItem, ...] = ()
        self._value: ListT | None = None
        self._version = 0
        self.error: str | None = None
        self._stop = threading.Event()
        self._poke = threading.Event()
        self._thread: threading.Thread | None = None
        self._remove_listener: Callable[[], None] | None = None
        self.downloads = 0
        self.failures = 0

    @abstractmethod
    def _download(self) -> tuple[tuple[MissionItem, ...], ListT]:
        """The list's items as downloaded, and what they become."""

    @abstractmethod
    def _describe(self, version: int, value: ListT) -> str:
        """The log line for a new version."""

    def _snapshot(self) -> tuple[int, ListT | None]:
        with self._lock:
            return self._version, self._value

    def start(self) -> ListFeed[ListT]:
        self._remove_listener = self.link.add_listener(self._on_message)
        self._thread = self.link.clock.start_thread(self._run, f"{self.event}-feed")
        return self

    def stop(self) -> None:
        self._stop.set()
        self._poke.set()
        if self._remove_listener is not None:
            self._remove_listener()
        if self._thread is not None:
            self.link.clock.join(self._thread, 5.0)
            self._thread = None

    def _on_message(self, msg: Message, _received_s: float) -> None:
        if (
            msg.get_type() == "MISSION_ACK"
            and int(getattr(msg, "mission_type", 0)) == self.mission_type
            and msg.target_system != self.link.settings.source_system
        ):
            self._poke.set()

    def _fail(self, why: str) -> None:
        self.failures += 1
        first = self.error != why
        self.error = why
        if first:
            emit(logging.WARNING, self.event, f"{self.noun} download failed: {why}", ok=False)

    def _run(self) -> None:
        clock = self.link.clock  # every wait on the link's clock (simulated in lockstep)
        while not self._stop.is_set():
            if not self.link.vehicle().alive:
                clock.wait(self._stop, VEHICLE_WAIT_S)
                continue
            self._poke.clear()
            errors: tuple[type[Exception], ...] = (LinkError, OSError, *self.parse_errors)
            try:
                items, value = self._download()
            except errors as e:
                self._fail(str(e))
                clock.wait(self._stop, RETRY_AFTER_FAILURE_S)
                continue
            self.downloads += 1
            self.error = None
            with self._lock:
                changed = self._version == 0 or items != self._items
                if changed:
                    self._items, self._value = items, value
                    self._version += 1
                version = self._version
            if changed:
                emit(
                    logging.INFO,
                    self.event,
                    self._describe(version, value),
                    ok=True,
                    version=version,
                    items=len(items),
                )
            clock.wait(self._poke, self.poll_period_s)


__all__ = ["ListFeed", "RETRY_AFTER_FAILURE_S", "VEHICLE_WAIT_S"]
