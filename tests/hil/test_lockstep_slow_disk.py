"""A slow disk never delays a control step (issue 13, the soak's misses): every write, flush
and rotation of the step log and of the ``.tlog`` happens in a writer thread, whose bounded
queue drops records (counted in the run's summary) rather than make the loop, the override
sender or the link wait.

The disk here takes 0.5 s of wall time per write. In lockstep a step's computing costs no
simulated time, so the timing counts alone could not see a write on the loop's thread; the
disk therefore also notes which thread wrote, and only the writer threads may.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import threading

from seadrone.firmware_bridge.mavlink.codec import TlogWriter
from seadrone.runtime.evaluation.lockstep import rig_for_scenario
from seadrone.runtime.evaluation.scenario import load_scenario
from seadrone.runtime.service.log import structured_logging

from .conftest import LONG_RUN_SCENARIO

WRITE_S = 0.5
QUEUE = 32


class SlowDisk:
    """Files (binary for the ``.tlog``, text for the step log) whose every write takes
    ``WRITE_S`` of wall time until :meth:`heal`; the writing threads' names are kept."""

    def __init__(self) -> None:
        self.healed = threading.Event()
        self.writers: set[str] = set()
        self.writes = 0

    def heal(self) -> None:
        self.healed.set()

    def open(self, _path: object) -> SlowDisk:
        return self

    def write(self, data: str | bytes) -> int:
        self.writers.add(threading.current_thread().name)
        self.healed.wait(WRITE_S)
        self.writes += 1
        return len(data)

    def seek(self, *_a: int) -> int:
        return 0

    def tell(self) -> int:
        return 0

    def flush(self) -> None:
        self.healed.wait(WRITE_S)

    def close(self) -> None:
        pass


def test_a_disk_taking_half_a_second_per_write_delays_no_step_and_the_drops_are_counted(
    tmp_path,
):
    path = tmp_path / "long_run.toml"
    path.write_text(LONG_RUN_SCENARIO)
    rig = rig_for_scenario(load_scenario(path), seed=7, log_level=logging.DEBUG)
    disk = SlowDisk()
    rig.link.settings = dataclasses.replace(
        rig.link.settings, tlog_path=str(tmp_path / "runtime.tlog")
    )
    rig.link.make_tlog = functools.partial(TlogWriter, queue_frames=QUEUE, opener=disk.open)
    with structured_logging(
        str(tmp_path / "runtime.jsonl"), "debug", "critical", opener=disk.open, queue_records=QUEUE
    ) as logs:
        events = logging.getLogger("seadrone.runtime")  # the rig keeps its records from root
        events.addHandler(logs.front)
        try:
            rig.start()
            assert rig.run_until(rig.driving, 30.0), "the runtime never drove the boat"
            before = rig.loop.stats.steps
            rig.run_for(5.0)
            steps = rig.loop.stats.steps - before
            stalled_writes = disk.writes
            rig.stop()
        finally:
            events.removeHandler(logs.front)
            disk.heal()
        counts = logs.counts()
    summary = rig.loop.summary("stop requested", counts)
    # 5 s at 10 Hz (±1 for where the window falls on the grid): every step at its release,
    # none late, none missed.
    assert 49 <= steps <= 51
    assert summary["deadline_misses"] == 0 and summary["overruns"] == 0
    # Late only by the lockstep clock's quantum (releases fall on its 20 ms physics steps).
    assert summary["release_late_ms"]["max"] < rig.clock.step_s * 1e3
    assert summary["override_refreshes"] == 0  # the loop itself wrote every override
    # The disk was slow the whole time (a few writes done in the wall time the run took) and
    # only the writer threads waited for it; what did not fit their queues was counted.
    assert disk.writers == {"tlog-writer", "log-writer"}
    assert stalled_writes < 5 * steps
    assert summary["log"]["records_dropped"] > 0
    assert summary["tlog"]["frames_dropped"] > 0 and summary["tlog"]["queue_dropped"] > 0
