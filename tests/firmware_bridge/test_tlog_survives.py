"""Logs that survive (issue 13, item 4, the .tlog): a restart keeps the previous run's file,
frames are flushed at least once a second, the file rotates by size with a cap on the total,
a failing disk degrades logging (one warning, counted) without raising, and a stalled disk
never holds the caller (the writer thread waits for it; the queue drops, counted)."""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

from seadrone.firmware_bridge.mavlink.codec import TlogWriter, mavlink2, read_tlog

FRAME = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mavlink2.MAVLink(None, 255, 191))


def test_a_restart_keeps_the_previous_run_and_frames_are_flushed_within_a_second(tmp_path):
    path = tmp_path / "run.tlog"
    first = TlogWriter(path, flush_period_s=0.05)
    first.write(FRAME, 1.0)
    time.sleep(0.06)
    first.write(FRAME, 2.0)
    # Not closed (as after SIGKILL): the writer thread flushes within its period, idle or not.
    deadline = time.monotonic() + 10.0  # a liveness bound on a loaded machine, not a speed
    while len(list(read_tlog(path))) < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert len(list(read_tlog(path))) == 2
    second = TlogWriter(path)
    second.write(FRAME, 3.0)
    second.close()
    first.close()
    older = [p for p in tmp_path.glob("run-*.tlog")]
    assert len(older) == 1 and [t for t, _ in read_tlog(path)] == [3.0]


def test_size_rotation_caps_the_total(tmp_path):
    path = tmp_path / "run.tlog"
    w = TlogWriter(path, max_bytes=2000, max_total_bytes=5000)
    for k in range(1000):
        w.write(FRAME, float(k))
    w.close()
    rotated = list(tmp_path.glob("run-*.tlog"))
    assert w.rotations >= 10
    assert sum(p.stat().st_size for p in rotated) <= 5000 + 2000
    assert path.stat().st_size < 2000 + len(FRAME) + 8


def test_a_failing_disk_degrades_logging_with_one_warning(tmp_path, caplog):
    path = tmp_path / "run.tlog"

    class Full:
        def write(self, _b: bytes) -> int:
            raise OSError(28, "No space left on device")

        def flush(self) -> None:
            raise OSError(28, "No space left on device")

        def close(self) -> None:
            pass

    # No reopen during the test (the writer retries a flush period after an error).
    w = TlogWriter(path, flush_period_s=10.0, opener=lambda _p: Full())  # type: ignore[arg-type,return-value]
    with caplog.at_level(logging.WARNING):
        for k in range(100):
            w.write(FRAME, float(k))  # never raises
        w.close()  # the writer has met every frame
    warnings = [r for r in caplog.records if "tlog" in r.getMessage()]
    assert len(warnings) == 1 and "No space" in warnings[0].getMessage()
    assert w.errors == 1 and w.dropped == 100 and w.written == 0
    # A directory that cannot be written: the writer exists, logs nothing, raises nothing.
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        bad = TlogWriter(Path(ro) / "run.tlog")
        bad.write(FRAME)
        assert bad.errors >= 1 or bad._file is not None  # root may write anyway
    finally:
        ro.chmod(0o700)


class StalledDisk:
    """A file whose write() blocks until released (a disk the kernel throttles, an SD card's
    stall); it notes which thread wrote."""

    def __init__(self) -> None:
        self.released = threading.Event()
        self.writers: set[str] = set()
        self.frames = 0

    def open(self, _path: Path) -> StalledDisk:
        return self

    def write(self, b: bytes) -> int:
        self.writers.add(threading.current_thread().name)
        self.released.wait(30.0)
        self.frames += 1
        return len(b)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


def test_a_stalled_disk_never_holds_the_caller_frames_beyond_the_queue_are_dropped(tmp_path):
    disk = StalledDisk()
    w = TlogWriter(tmp_path / "run.tlog", queue_frames=50, opener=disk.open)  # type: ignore[arg-type]
    for k in range(1000):
        w.write(FRAME, float(k))  # each returns at once: the disk is still stalled after all
    assert not disk.released.is_set() and disk.frames == 0
    # The writer thread holds at most one frame in its stalled write, the queue 50.
    assert 1000 - 51 <= w.queue_dropped <= 1000 - 50
    disk.released.set()
    w.close()
    assert disk.writers == {"tlog-writer"}
    assert w.written == disk.frames == 1000 - w.queue_dropped and w.dropped == w.queue_dropped
