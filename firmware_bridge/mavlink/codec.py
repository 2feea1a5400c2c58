"""The codec layer: pymavlink's generated MAVLink 2 class (ardupilotmega dialect), signing
keys, and the .tlog record format. No I/O here, no globals: each user owns its codec objects.

We import the generated dialect module directly instead of going through ``mavutil``,
whose dialect and protocol version are process-wide globals chosen by ``MAVLINK20`` in the
environment.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import math
import os
import queue
import struct
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, BinaryIO, TypeAlias

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

#: A decoded or to-be-encoded MAVLink message (``mavlink2.MAVLink_message``). pymavlink
#: ships no type information, so for mypy this is ``Any``.
Message: TypeAlias = Any
MAVLink = mavlink2.MAVLink

SIGNING_KEY_BYTES = 32
#: MAVLink 2 signing timestamps count 10 us ticks since 2015-01-01T00:00:00Z.
_SIGNING_EPOCH_UNIX_S = 1420070400


class SigningKeyError(ValueError):
    """A signing key file is missing or is not exactly 32 bytes."""


def load_signing_key(path: str | Path) -> bytes:
    """Read a raw 32-byte MAVLink 2 signing key (create one with
    ``head -c 32 /dev/urandom > key.bin``)."""
    p = Path(path)
    try:
        key = p.read_bytes()
    except OSError as e:
        raise SigningKeyError(f"{p}: cannot read signing key ({e.strerror})") from None
    if len(key) != SIGNING_KEY_BYTES:
        raise SigningKeyError(f"{p}: signing key must be {SIGNING_KEY_BYTES} bytes, got {len(key)}")
    return key


def signing_timestamp_now() -> int:
    return int((time.time() - _SIGNING_EPOCH_UNIX_S) * 1e5)


class _Sink:
    """pymavlink's ``MAVLink.send`` writes to a file object; we keep the bytes instead and
    hand them to the transport ourselves (and to the tlog)."""

    def __init__(self) -> None:
        self.last = b""

    def write(self, data: bytes) -> None:
        self.last = bytes(data)


class _VerifyFirstMAVLink(MAVLink):  # type: ignore[misc,valid-type]
    """pymavlink's MAVLink with the signature checked before any stream state moves.

    pymavlink's ``check_signature`` records a frame's timestamp for its stream (link id,
    system, component) before it compares the signature, so one forged frame with a
    far-future timestamp makes every later genuine frame of that stream "old": a lockout.
    ArduPilot's C library (``mavlink_signature_check`` in ``mavlink_helpers.h``) computes
    the signature first; so does this. Timestamp rules are pymavlink's (and the spec's):
    a known stream must move forward, a new one may be at most a minute behind ours.
    """

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        signing = self.signing
        assert signing.secret_key is not None
        h = hashlib.new("sha256")
        h.update(signing.secret_key)
        h.update(msgbuf[:-6])
        if h.digest()[:6] != bytes(msgbuf[-6:]):
            return False  # forged or corrupted: no state touched
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        stream_key = (msgbuf[-13], srcSystem, srcComponent)
        last = signing.stream_timestamps.get(stream_key)
        if last is not None:
            if timestamp <= last:
                return False  # a replay
        elif timestamp + 6000 * 1000 < signing.timestamp:
            return False  # a new stream from more than a minute ago
        signing.stream_timestamps[stream_key] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True


class Codec:
    """One MAVLink 2 encoder/decoder pair with optional signing.

    Two pymavlink objects are used, one per direction, because the encoder's sequence number
    and signing timestamp are touched by sending threads while the I/O thread decodes.
    ``allow_unsigned`` lists message ids accepted without a signature once a key is set.
    """

    def __init__(
        self,
        source_system: int,
        source_component: int,
        signing_key: bytes | None = None,
        link_id: int = 0,
        allow_unsigned: frozenset[int] = frozenset(),
    ) -> None:
        self._sink = _Sink()
        self.encoder = MAVLink(self._sink, source_system, source_component)
        self.decoder = _VerifyFirstMAVLink(None, 0, 0)
        # robust_parsing turns garbage into BAD_DATA messages instead of exceptions.
        self.decoder.robust_parsing = True
        self.signed = signing_key is not None
        if signing_key is not None:
            if len(signing_key) != SIGNING_KEY_BYTES:
                raise SigningKeyError(f"signing key must be {SIGNING_KEY_BYTES} bytes")
            for mav in (self.encoder, self.decoder):
                mav.signing.secret_key = signing_key
                mav.signing.link_id = link_id
                mav.signing.timestamp = signing_timestamp_now()
            self.encoder.signing.sign_outgoing = True
            allowed = frozenset(allow_unsigned)
            unsigned_ok: Callable[[Any, int], bool] = lambda _mav, msg_id: msg_id in allowed  # noqa: E731
            self.decoder.signing.allow_unsigned_callback = unsigned_ok

    def encode(self, msg: Message) -> bytes:
        """The frame for ``msg`` (advances our sequence number and signing timestamp)."""
        if self.signed:
            # Keep the timestamp at least at wall-clock time, as the signing spec asks.
            self.encoder.signing.timestamp = max(
                self.encoder.signing.timestamp, signing_timestamp_now()
            )
        self.encoder.send(msg)
        return self._sink.last

    def decode(self, data: bytes) -> list[Message]:
        """All complete frames in ``data`` (plus earlier partial bytes); garbage comes out as
        ``BAD_DATA`` messages, which the caller counts and drops."""
        return self.decoder.parse_buffer(data) or []


# --- .tlog: what MAVProxy and pymavlink write: 8-byte big-endian microseconds + frame ---

_TLOG_STAMP = struct.Struct(">Q")


#: ``.tlog`` defaults (issue 13, item 4): flushed at least once a second (SIGKILL loses at
#: most ~1 s), rotated at 64 MiB, rotated files kept up to 512 MiB in total (the oldest go
#: first). At 10 Hz telemetry a run writes ~7 MB/h, so that is ~70 h of history.
TLOG_FLUSH_PERIOD_S = 1.0
TLOG_MAX_BYTES = 64 << 20
TLOG_MAX_TOTAL_BYTES = 512 << 20
#: Frames waiting for the writer thread: ~50 frames/s pass the link, so ~3 min of a stalled
#: disk (about 1 MB held); beyond it new frames are dropped and counted.
TLOG_QUEUE_FRAMES = 10_000

#: How a ``.tlog`` file is opened (tests inject a slow or failing disk here).
TlogOpener: TypeAlias = Callable[[Path], BinaryIO]

_log = logging.getLogger(__name__)


def _open_for_writing(path: Path) -> BinaryIO:
    return path.open("wb")


class TlogWriter:
    """Writes frames to a ``.tlog`` (readable by ``mavlogdump.py`` and MAVExplorer) that
    survives: the configured path is always the current run's file, and what was there
    before (a previous run's log) is first renamed to ``<stem>-<UTC start time>.tlog``
    beside it, never erased; the file is flushed at least every ``flush_period_s``; when it
    reaches ``max_bytes`` it is rotated the same way, and rotated files beyond
    ``max_total_bytes`` are deleted oldest first.

    The caller never waits for the disk: :meth:`write` stamps the frame and puts it in a
    bounded queue (``queue_frames``); a writer thread does every write, flush, rotation and
    reopen (a write blocks when the kernel throttles dirty pages or an SD card stalls, and
    the link's senders are the control loop and the override sender). A full queue drops the
    frame (``queue_dropped``). A failing or full disk degrades logging, never the caller: the
    first error is one warning, every one is counted in ``errors`` (frames not written, for
    either reason, in ``dropped``), and the writer retries at the next flush period.
    """

    def __init__(
        self,
        path: str | Path,
        flush_period_s: float = TLOG_FLUSH_PERIOD_S,
        max_bytes: int = TLOG_MAX_BYTES,
        max_total_bytes: int = TLOG_MAX_TOTAL_BYTES,
        queue_frames: int = TLOG_QUEUE_FRAMES,
        opener: TlogOpener | None = None,
    ) -> None:
        self.path = Path(path)
        self.flush_period_s = flush_period_s
        self.max_bytes = max_bytes
        self.max_total_bytes = max_total_bytes
        self._opener = opener or _open_for_writing
        self.errors = 0
        self.written = 0  # frames handed to the file
        self.queue_dropped = 0  # frames refused by a full queue (the caller's side)
        self.write_dropped = 0  # frames the disk did not take (the writer's side)
        self.rotations = 0
        self._file: BinaryIO | None = None
        self._size = 0
        self._dirty = False
        self._flushed_s = time.monotonic()
        self._retry_s = -math.inf
        self._closed = False
        self._queue: queue.Queue[bytes | None] = queue.Queue(queue_frames)
        self._open()  # at start (the previous run's file renamed), before any frame
        self._thread = threading.Thread(target=self._run, name="tlog-writer", daemon=True)
        self._thread.start()

    @property
    def dropped(self) -> int:
        """Frames not written: refused by the full queue or lost to a failing disk."""
        return self.queue_dropped + self.write_dropped

    def counts(self) -> dict[str, int]:
        return {
            "frames_written": self.written,
            "frames_dropped": self.dropped,
            "queue_dropped": self.queue_dropped,
            "errors": self.errors,
            "rotations": self.rotations,
        }

    # --- the caller's side (any thread; never touches the file) ---------------------

    def write(self, frame: bytes, unix_time_s: float | None = None) -> None:
        if self._closed:
            return
        t = time.time() if unix_time_s is None else unix_time_s
        try:
            self._queue.put_nowait(_TLOG_STAMP.pack(int(t * 1e6)) + frame)
        except queue.Full:
            self.queue_dropped += 1

    def close(self, timeout_s: float = 5.0) -> None:
        """Write what is queued, flush, close (waits at most ``timeout_s`` for the disk)."""
        if self._closed:
            return
        self._closed = True
        # A disk still stalled: the thread is a daemon and ends with the process.
        with contextlib.suppress(queue.Full):
            self._queue.put(None, timeout=timeout_s)
        self._thread.join(timeout_s)

    # --- the writer thread ------------------------------------------------------------

    def _run(self) -> None:
        while True:
            try:
                record = self._queue.get(timeout=self.flush_period_s)
            except queue.Empty:
                record = b""  # idle: still flush what is written (SIGKILL loses ≤ 1 s)
            if record is None:
                break
            if record:
                self._write(record)
            if self._dirty and time.monotonic() - self._flushed_s >= self.flush_period_s:
                self._flush()
        f, self._file = self._file, None
        if f is not None:
            try:
                f.close()
            except OSError as e:
                self._failed(e)

    def _rotated_name(self) -> Path:
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        candidate = self.path.with_name(f"{self.path.stem}-{stamp}{self.path.suffix}")
        n = 1
        while candidate.exists():
            candidate = self.path.with_name(f"{self.path.stem}-{stamp}-{n}{self.path.suffix}")
            n += 1
        return candidate

    def _open(self) -> None:
        try:
            if self.path.exists() and self.path.stat().st_size > 0:
                os.replace(self.path, self._rotated_name())
                self._prune()
            self._file = self._opener(self.path)
            self._size = 0
        except OSError as e:
            self._failed(e)

    def _prune(self) -> None:
        rotated = sorted(
            self.path.parent.glob(f"{self.path.stem}-*{self.path.suffix}"),
            key=lambda p: p.stat().st_mtime,
        )
        total = sum(p.stat().st_size for p in rotated)
        for old in rotated:
            if total <= self.max_total_bytes:
                break
            total -= old.stat().st_size
            old.unlink(missing_ok=True)

    def _failed(self, e: OSError) -> None:
        if self.errors == 0:
            _log.warning(
                "tlog %s: %s; logging degraded, control goes on (errors are counted)",
                self.path,
                e.strerror or e,
            )
        self.errors += 1
        self._retry_s = time.monotonic() + self.flush_period_s
        f, self._file = self._file, None
        self._dirty = False
        if f is not None:
            with contextlib.suppress(OSError):
                f.close()

    def _write(self, record: bytes) -> None:
        if self._file is None and time.monotonic() >= self._retry_s:
            self._open()
        f = self._file
        if f is None:
            self.write_dropped += 1
            return
        try:
            f.write(record)
            self.written += 1
            self._size += len(record)
            self._dirty = True
            if self._size >= self.max_bytes:
                f.close()
                self._file = None
                self._dirty = False
                self._flushed_s = time.monotonic()
                self.rotations += 1
                self._open()
        except OSError as e:
            self.write_dropped += 1
            self._failed(e)

    def _flush(self) -> None:
        f = self._file
        self._flushed_s = time.monotonic()
        self._dirty = False
        if f is None:
            return
        try:
            f.flush()
        except OSError as e:
            self._failed(e)


def read_tlog(path: str | Path) -> Iterator[tuple[float, Message]]:
    """(unix time s, message) for every frame in a ``.tlog``, in order. Frames are parsed
    without checking signatures (a log reader has no reason to refuse them)."""
    data = Path(path).read_bytes()
    parser = MAVLink(None, 0, 0)
    parser.robust_parsing = True
    i = 0
    while i + _TLOG_STAMP.size < len(data):
        (stamp_us,) = _TLOG_STAMP.unpack_from(data, i)
        i += _TLOG_STAMP.size
        frame_len = frame_length(data, i)
        if frame_len <= 0 or i + frame_len > len(data):
            return
        for msg in parser.parse_buffer(data[i : i + frame_len]) or []:
            if msg.get_type() != "BAD_DATA":
                yield stamp_us * 1e-6, msg
        i += frame_len


def frame_length(data: bytes, start: int) -> int:
    """Length of the MAVLink frame starting at ``data[start]`` (0 if it is not a frame)."""
    if start + 3 > len(data):
        return 0
    magic, payload_len, incompat = data[start], data[start + 1], data[start + 2]
    if magic == mavlink2.PROTOCOL_MARKER_V2:
        signed = bool(incompat & mavlink2.MAVLINK_IFLAG_SIGNED)
        return 10 + payload_len + 2 + (mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN if signed else 0)
    if magic == mavlink2.PROTOCOL_MARKER_V1:
        return 6 + payload_len + 2
    return 0
