"""The process and its supervisor: systemd notifications (:mod:`.sdnotify`; a failure never
stops the loop) and the stop signals (SIGINT, SIGTERM, SIGHUP) that end a run."""

from __future__ import annotations

import importlib
import logging
import math
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from types import FrameType, ModuleType
from typing import Any

log = logging.getLogger(__name__)

# --- systemd ------------------------------------------------------------------------------


class ServiceNotifier:
    """The one place that talks to systemd: ``seadrone.runtime.service.sdnotify`` when it exists
    (``notify(ready=, watchdog=, status=, stopping=)``, a no-op without ``$NOTIFY_SOCKET``),
    nothing otherwise. A failure here is logged and never stops the loop. The watchdog is fed
    only from the loop, after a completed step, at most every ``watchdog_period_s``."""

    def __init__(self, watchdog_period_s: float = 0.5) -> None:
        self._module: ModuleType | None
        try:
            self._module = importlib.import_module("seadrone.runtime.service.sdnotify")
        except ImportError:
            self._module = None
        self._watchdog_period_s = watchdog_period_s
        self._last_watchdog_s = -math.inf
        self._last_status = ""

    @property
    def available(self) -> bool:
        return self._module is not None

    def _notify(self, **fields: Any) -> None:
        notify: Callable[..., Any] | None = getattr(self._module, "notify", None)
        if notify is None:
            return
        try:
            notify(**fields)
        except Exception:
            log.debug("sdnotify %s failed", fields, exc_info=True)

    def ready(self, status: str) -> None:
        self._last_status = status
        self._notify(ready=True, status=status)

    def status(self, text: str) -> None:
        if text != self._last_status:
            self._last_status = text
            self._notify(status=text)

    def watchdog(self, now_s: float) -> None:
        if now_s - self._last_watchdog_s >= self._watchdog_period_s:
            self._last_watchdog_s = now_s
            self._notify(watchdog=True)

    def stopping(self, reason: str) -> None:
        self._notify(stopping=True, status=f"stopping: {reason}")


@dataclass
class StopRequest:
    """Set by a signal handler; the loop sees ``event`` and says ``reason`` (the signal)."""

    event: threading.Event = field(default_factory=threading.Event)
    reason: str = ""

    def handler(self, signum: int, _frame: FrameType | None) -> None:
        # Runs in the main thread between bytecodes: only record and wake the loop.
        if not self.reason:
            self.reason = signal.Signals(signum).name
        self.event.set()
