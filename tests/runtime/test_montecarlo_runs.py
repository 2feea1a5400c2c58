"""Monte-Carlo runs, closed loop, on a small seeded space (a short route, one vessel):
the seeded sample of ``make test``, engine/worker independence, the store, kill -9 and resume.
The full-size run is a command (docs/montecarlo.md), not a test."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from seadrone import cli
from seadrone.runtime.evaluation import montecarlo as mc
from seadrone.runtime.evaluation.mc_report import summarise
from seadrone.runtime.evaluation.mc_space import load_space
from seadrone.runtime.evaluation.mc_store import RESULT_COLUMNS, Store, StoreMismatch

SMALL_SPACE = """\
[own]
speeds_m_s = [2.0]
route_length_m = 100.0
margin_s = 60.0
[traffic]
vessels = [1, 2]
meet_along_m = [45.0, 60.0]
berth_offset_m = [15.0, 20.0]
[current]
speeds_m_s = [0.0]  # one route: one traffic-free twin per worker
"""
SEED = 11
COUNT = 3


@pytest.fixture(scope="module")
def space_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("space") / "small.toml"
    path.write_text(SMALL_SPACE)
    return path


@pytest.fixture(scope="module")
def sample(space_file) -> list[dict]:
    """The seeded sample: COUNT encounters in this process."""
    return mc.run_to_list(COUNT, SEED, load_space(space_file))


def _results(rows: list[dict]) -> list[dict]:
    return [{k: r[k] for k in RESULT_COLUMNS} for r in sorted(rows, key=lambda r: r["index"])]


def test_the_seeded_sample_runs_clean(sample, space_file):
    s = summarise(sample, load_space(space_file))
    assert s["encounters"] == COUNT
    assert s["collision"]["encounters_with_collision"] == 0
    assert s["min_separation_m"]["min"] > 0.0
    assert s["reached"] + len(s["unreached"]) == COUNT
    for r in sample:
        assert (r["time_lost_s"] is not None) == r["reached"]
    assert all(len(r["track_x_m"]) == len(r["track_t_s"]) > 10 for r in sample)


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray not installed ([scale])")
def test_ray_with_two_workers_gives_bit_identical_results(sample, space_file):
    rows = mc.run_to_list(COUNT, SEED, load_space(space_file), engine="ray", workers=2)
    assert _results(rows) == _results(sample)


def test_the_store_keeps_one_row_per_key_and_refuses_another_run(tmp_path, sample):
    store = Store(tmp_path / "st")
    meta = {"seed": SEED, "backend": "sqp", "space": {"a": 1}}
    store.open(meta, resume=False)
    for r in sample:
        store.append(r)
    store.compact()
    store.append(sample[0])  # a crash between a chunk's write and its parts' removal
    table = store.read_table()
    assert table["index"].to_pylist() == [r["index"] for r in sample]
    assert _results(table.to_pylist()) == _results(sample)
    with pytest.raises(StoreMismatch):
        store.open(meta, resume=False)
    with pytest.raises(StoreMismatch):
        store.open(meta | {"seed": SEED + 1}, resume=True)
    store.open(meta, resume=True)


def _raw_rows(root: Path) -> list[dict]:
    rows = []
    for f in sorted(root.rglob("*.parquet")):
        rows += pq.read_table(f).to_pylist()
    return rows


def test_kill_9_midway_then_resume_on_two_workers_loses_repeats_and_changes_nothing(
    tmp_path, space_file, sample
):
    """One worker killed after its first encounter; the resume runs the other two on two
    worker processes: the rows are the unbroken one-worker run's, bit for bit."""
    store_dir = tmp_path / "run"
    count = 3
    args = [
        sys.executable, "-m", "seadrone.cli", "montecarlo", "--count", str(count),
        "--seed", str(SEED), "--jobs", "1", "--space", str(space_file),
        "--store", str(store_dir), "--no-progress",
    ]  # fmt: skip
    proc = subprocess.Popen(
        args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            if list((store_dir / "parts").glob("*.parquet")):
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    before = {r["index"]: r for r in _raw_rows(store_dir)}
    assert len(before) == 1  # killed within 50 ms of the first row; an encounter takes seconds
    # Resume: only the missing encounters run (two at once); the stored rows are kept as they
    # were.
    out = tmp_path / "resumed.json"
    argv = [*args[3:], "--resume", "--jobs", "2", "--json", str(out)]
    assert cli.main(argv) == 0
    after = _raw_rows(store_dir)
    assert sorted(r["index"] for r in after) == list(range(count))  # none lost, none twice
    for r in after:
        if r["index"] in before:
            assert r == before[r["index"]]  # not re-run: even its wall time is the same
    assert _results(after)[:COUNT] == _results(sample)  # and the same as an unbroken run
    data = json.loads(out.read_text())
    assert data["summary"]["encounters"] == count
    # The summary again from the store alone, with the HTML report.
    html = tmp_path / "report.html"
    argv = ["montecarlo", "--store", str(store_dir), "--summary-only", "--html", str(html)]
    assert cli.main(argv) == 0
    page = html.read_text()
    assert page.count("data:image/png;base64,") >= 2 and "http" not in page.split("<body>")[1]
