"""The runtime's structured log: one JSON object per line, through :mod:`logging`.

``emit(level, event, msg, **fields)`` logs one event; :func:`structured_logging` installs
the JSON-lines handlers (stderr, and a file) for the duration of a run.
"""

from __future__ import annotations

import contextlib
import enum
import json
import logging
import logging.handlers
import math
import queue
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, TextIO, TypeAlias

import numpy as np

log = logging.getLogger("seadrone.runtime")

# --- structured log ---------------------------------------------------------------------


def jsonable(value: Any) -> Any:
    """JSON-safe copy: NaN/inf become null (a log line must stay valid JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, np.floating | np.integer):
        return jsonable(value.item())
    if isinstance(value, np.ndarray):
        return [jsonable(v) for v in value.tolist()]
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, enum.Enum):
        return value.name.lower()
    return value


class JsonLinesFormatter(logging.Formatter):
    """One JSON object per record: time, level, logger, event, msg, and the event's fields.

    Records from other modules (the bridge's plain messages) get ``"event": "log"``.
    """

    def format(self, record: logging.LogRecord) -> str:
        out: dict[str, Any] = {
            "time": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
            "level": record.levelname.lower(),
            "logger": record.name,
            "event": getattr(record, "event", "log"),
            "msg": record.getMessage(),
        }
        fields = getattr(record, "fields", None)
        if isinstance(fields, dict):
            out.update(jsonable(fields))
        if record.exc_info:
            out["exception"] = self.formatException(record.exc_info)
        return json.dumps(out, separators=(",", ":"))


#: The JSON-lines log (issue 13, item 4): appended (a restart keeps the previous run),
#: flushed per record (Python's FileHandler, in the writer thread), rotated at 64 MiB keeping
#: 8 old files (``run.jsonl.1`` .. ``.8``: at most 576 MiB, ~24 h of DEBUG step records at 10 Hz).
LOG_MAX_BYTES = 64 << 20
LOG_BACKUPS = 8


#: How the JSON-lines file is opened (path -> text stream; tests inject a slow disk here).
LogOpener: TypeAlias = Callable[[str], TextIO]


class SurvivingFileHandler(logging.handlers.RotatingFileHandler):
    """A rotating JSON-lines file whose failures (full disk, I/O error) never reach the
    control loop and never flood stderr with tracebacks: the first is one line on stderr,
    every one is counted in ``failures`` and the record is dropped."""

    def __init__(self, path: str, opener: LogOpener | None = None) -> None:
        self._opener = opener
        super().__init__(
            path, maxBytes=LOG_MAX_BYTES, backupCount=LOG_BACKUPS, encoding="utf-8", delay=True
        )
        self.failures = 0

    def _open(self) -> Any:  # logging's own is a TextIOWrapper; an injected one a TextIO
        if self._opener is not None:
            return self._opener(self.baseFilename)
        return super()._open()

    def handleError(self, record: logging.LogRecord) -> None:  # noqa: N802 (logging's name)
        self.failures += 1
        if self.failures == 1:
            err = sys.exc_info()[1]
            with contextlib.suppress(Exception):
                sys.stderr.write(
                    f"seadrone: log file {self.baseFilename}: {err}; logging to it degraded, "
                    "control goes on\n"
                )


def emit(level: int, event: str, msg: str = "", **fields: Any) -> None:
    """Log one structured event (``fields`` become top-level keys of the JSON line)."""
    if log.isEnabledFor(level):
        log.log(level, msg or event, extra={"event": event, "fields": fields})


#: Records waiting for the writer thread; beyond this (a disk stalled for minutes) new records
#: are dropped and counted rather than held in memory.
LOG_QUEUE_RECORDS = 20_000


class LineQueueHandler(logging.handlers.QueueHandler):
    """Formats a record into its JSON line in the caller's thread (the time, the fields as they
    are now) and hands the line to the writer thread: the control loop never waits for a disk
    (a write that blocks on the page cache's writeback, an SD card's stall, a slow journal).
    A full queue drops the record and counts it, one line on stderr the first time."""

    def __init__(self, q: queue.Queue[logging.LogRecord]) -> None:
        super().__init__(q)
        self.dropped = 0

    def prepare(self, record: logging.LogRecord) -> logging.LogRecord:
        return logging.makeLogRecord(
            {
                "name": record.name,
                "levelno": record.levelno,
                "levelname": record.levelname,
                "msg": self.format(record),
                "created": record.created,
            }
        )

    def enqueue(self, record: logging.LogRecord) -> None:
        try:
            self.queue.put_nowait(record)
        except queue.Full:
            self.dropped += 1
            if self.dropped == 1:
                with contextlib.suppress(Exception):
                    sys.stderr.write("seadrone: log writer behind; records dropped (counted)\n")


@dataclass
class LogWriters:
    """What :func:`structured_logging` installed: the handler the records go through (in the
    logging thread), the writing handlers (stderr, the file: in the writer thread)."""

    front: LineQueueHandler
    handlers: list[logging.Handler]
    file: SurvivingFileHandler | None

    def counts(self) -> dict[str, int]:
        """For the run's summary: records dropped by the full queue, failed file writes."""
        return {
            "records_dropped": self.front.dropped,
            "file_failures": self.file.failures if self.file is not None else 0,
        }


@contextmanager
def structured_logging(
    path: str | None,
    file_level: str,
    stderr_level: str,
    opener: LogOpener | None = None,
    queue_records: int = LOG_QUEUE_RECORDS,
) -> Iterator[LogWriters]:
    """Install JSON-lines handlers on the root logger for the duration of a run: records are
    formatted where they are logged and written by one writer thread (:class:`LineQueueHandler`,
    the thread ``log-writer``); leaving the context writes what is queued."""
    root = logging.getLogger()
    handlers: list[logging.Handler] = []
    stderr = logging.StreamHandler(sys.stderr)
    stderr.setLevel(stderr_level.upper())
    handlers.append(stderr)
    f: SurvivingFileHandler | None = None
    if path:
        f = SurvivingFileHandler(path, opener)
        f.setLevel(file_level.upper())
        handlers.append(f)
    line_only = logging.Formatter("%(message)s")
    for h in handlers:
        h.setFormatter(line_only)
    q: queue.Queue[logging.LogRecord] = queue.Queue(queue_records)
    front = LineQueueHandler(q)
    front.setFormatter(JsonLinesFormatter())
    front.setLevel(min(h.level for h in handlers))
    writer = _Writer(q, handlers)
    writer.start()
    root.addHandler(front)
    old_level = root.level
    root.setLevel(front.level)
    try:
        yield LogWriters(front, handlers, f)
    finally:
        root.removeHandler(front)
        root.setLevel(old_level)
        if writer.stop_within(LOG_CLOSE_S):  # writes what is queued, then the thread ends
            for h in handlers:
                h.close()


#: At the end of a run, how long the writer may take to write what is queued; a disk still
#: stalled after that keeps its records (the thread is a daemon: it ends with the process).
LOG_CLOSE_S = 2.0


class _Writer(logging.handlers.QueueListener):
    """The writer thread (named ``log-writer``: tests check which thread touched the disk),
    whose stop never waits for a stalled disk longer than it is given."""

    def __init__(self, q: queue.Queue[logging.LogRecord], handlers: list[logging.Handler]) -> None:
        super().__init__(q, *handlers, respect_handler_level=True)
        self._records = q

    def start(self) -> None:
        super().start()
        thread = getattr(self, "_thread", None)
        if isinstance(thread, threading.Thread):
            thread.name = "log-writer"

    def stop_within(self, timeout_s: float) -> bool:
        """True when the thread ended (everything queued written) within ``timeout_s``."""
        thread = getattr(self, "_thread", None)
        if not isinstance(thread, threading.Thread):
            return True
        try:
            self._records.put(getattr(self, "_sentinel", None), timeout=timeout_s)  # type: ignore[arg-type]
        except queue.Full:
            return False
        thread.join(timeout_s)
        if thread.is_alive():
            return False
        self._thread = None
        return True


class Samples:
    """The last ``capacity`` values of a per-step figure (ms), in memory allocated and touched
    once at the start: an hour-long run must not grow the process (issue 13's soak counts RSS
    growth), and a deque of Python floats grows 32 bytes a step until it is full."""

    def __init__(self, capacity: int) -> None:
        self._buf = np.full(capacity, np.nan)
        self._n = 0

    def append(self, value: float) -> None:
        self._buf[self._n % self._buf.size] = value
        self._n += 1

    def __len__(self) -> int:
        return min(self._n, self._buf.size)

    def values(self) -> list[float]:
        """In arrival order (oldest kept first)."""
        n, cap = self._n, self._buf.size
        if n <= cap:
            return self._buf[:n].tolist()
        i = n % cap
        return np.concatenate((self._buf[i:], self._buf[:i])).tolist()


def percentiles_ms(values: list[float]) -> dict[str, float]:
    if not values:
        return {"median": 0.0, "p99": 0.0, "max": 0.0}
    a = np.asarray(values)
    return {
        "median": round(float(np.median(a)), 3),
        "p99": round(float(np.percentile(a, 99)), 3),
        "max": round(float(a.max()), 3),
    }
