"""The JSON-lines log survives (issue 13, item 4): appended across runs, rotated by size,
and a failing disk is one line on stderr and a count, never an exception or a flood."""

from __future__ import annotations

import logging
import threading

from seadrone.runtime.service.log import SurvivingFileHandler, emit, structured_logging


def test_a_restart_appends_and_size_rotation_keeps_the_backups(tmp_path):
    path = tmp_path / "run.jsonl"
    for run in range(2):
        with structured_logging(str(path), "debug", "error"):
            emit(logging.INFO, "start", f"run {run}")
    lines = path.read_text().splitlines()
    assert len(lines) == 2 and '"run 0"' in lines[0] and '"run 1"' in lines[1]
    h = SurvivingFileHandler(str(tmp_path / "small.jsonl"))
    h.maxBytes = 200
    log = logging.getLogger("test-rotation")
    log.addHandler(h)
    log.propagate = False
    try:
        for k in range(100):
            log.warning("record %d %s", k, "x" * 50)
    finally:
        log.removeHandler(h)
        h.close()
    backups = sorted(tmp_path.glob("small.jsonl.*"))
    assert 1 <= len(backups) <= 8


def test_a_failing_disk_is_one_line_and_counted(tmp_path, capsys):
    h = SurvivingFileHandler(str(tmp_path / "run.jsonl"))

    class Full:
        def write(self, _s: str) -> int:
            raise OSError(28, "No space left on device")

        def flush(self) -> None:
            pass

        def close(self) -> None:
            pass

    h.stream = Full()  # type: ignore[assignment]
    h.maxBytes = 0  # no rotation: write straight into the failing stream
    log = logging.getLogger("test-full-disk")
    log.addHandler(h)
    log.propagate = False
    try:
        for k in range(50):
            log.warning("step %d", k)  # never raises
    finally:
        log.removeHandler(h)
    err = capsys.readouterr().err
    assert h.failures == 50 and err.count("\n") == 1 and "No space" in err
    assert "Traceback" not in err


class _StalledText:
    """A text file whose write() blocks until released; it notes which thread wrote."""

    def __init__(self) -> None:
        self.released = threading.Event()
        self.writers: set[str] = set()
        self.lines = 0

    def open(self, _path: str) -> _StalledText:
        return self

    def write(self, s: str) -> int:
        self.writers.add(threading.current_thread().name)
        self.released.wait(30.0)
        self.lines += s.count("\n")
        return len(s)

    def seek(self, *_a: int) -> int:
        return 0

    def tell(self) -> int:
        return 0

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


def test_a_stalled_disk_never_holds_the_logging_thread_records_are_dropped_and_counted(tmp_path):
    disk = _StalledText()
    path = str(tmp_path / "run.jsonl")
    with structured_logging(path, "debug", "critical", opener=disk.open, queue_records=50) as logs:
        for k in range(1000):
            emit(logging.DEBUG, "step", step=k)  # each returns at once: the disk stays stalled
        assert not disk.released.is_set() and disk.lines == 0
        dropped = logs.counts()["records_dropped"]
        # The writer holds at most one record in its stalled write, the queue 50.
        assert 1000 - 51 <= dropped <= 1000 - 50
        disk.released.set()
    assert disk.writers == {"log-writer"} and disk.lines == 1000 - dropped
