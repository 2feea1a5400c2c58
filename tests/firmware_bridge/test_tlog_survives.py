"""Logs that survive (issue 13, item 4, the .tlog): a restart keeps the previous run's file,
frames are flushed at least once a second, the file rotates by size with a cap on the total,
and a failing disk degrades logging (one warning, counted) without raising."""

from __future__ import annotations

import logging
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
    # Not closed (as after SIGKILL): what was flushed is on disk.
    assert len(list(read_tlog(path))) >= 1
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
    w = TlogWriter(path, flush_period_s=0.0)

    class Full:
        def write(self, _b: bytes) -> int:
            raise OSError(28, "No space left on device")

        def flush(self) -> None:
            raise OSError(28, "No space left on device")

        def close(self) -> None:
            pass

    w._file = Full()  # type: ignore[assignment]
    w.flush_period_s = 10.0  # no reopen during the test
    with caplog.at_level(logging.WARNING):
        for k in range(100):
            w.write(FRAME, float(k))  # never raises
    warnings = [r for r in caplog.records if "tlog" in r.getMessage()]
    assert len(warnings) == 1 and "No space" in warnings[0].getMessage()
    assert w.errors == 1 and w.dropped == 100
    w.close()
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
