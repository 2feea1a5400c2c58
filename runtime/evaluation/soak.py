"""The soak (issue 13 "Must show"): a looping survey with AIS traffic for an hour, and what it
leaves behind: deadline misses, the runtime's RSS growth, the size of its logs.

::

    python -m seadrone.runtime.evaluation.soak --duration 3600 --out out/soak        # real time
    python -m seadrone.runtime.evaluation.soak --duration 3600 --out out/soak --lockstep

Real time (the default) is ``seadrone hil``'s rig: ``seadrone run`` in a child process on a
pty against the stub here; the child's RSS is sampled from ``/proc`` every ``--sample``
seconds (and beside it, in ``context.jsonl``, its anonymous and file-backed RSS, its major
page faults, the load average and the machine's IO and CPU pressure). ``--lockstep`` runs
runtime and stub in this process on simulated time (RSS is then
the sum of both; deadline figures are simulated time and say nothing about the CPU). The
samples go to ``rss.jsonl`` as they are taken (``hil``'s result computation after the run,
a traffic-free twin simulation, takes minutes for an hour's run). The
report (``soak.json`` in ``--out``, and on stdout): misses, overruns, step times, RSS at the
first sample after the warm-up and at the end, the growth as MiB/h from a least-squares line
over the samples after the warm-up, and every log file's size (rotated ones included).

Not a test: it takes the hour it measures.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from seadrone.runtime.evaluation.hil import HilOptions, run_hil
from seadrone.runtime.evaluation.lockstep import run_lockstep
from seadrone.runtime.evaluation.scenario import load_scenario

#: Laps of this rectangle (m, ENU about the start), at the survey speed.
LAP = ((120.0, 0.0), (120.0, 60.0), (0.0, 60.0), (0.0, 0.0))
SURVEY_SPEED_M_S = 1.5
#: RSS growth is fitted after this (imports, solver warm-up, first allocations are done).
WARMUP_S = 300.0

#: AIS traffic that stays within AIS range for the hour without crossing the survey box:
#: anchored vessels and slow ones on long tracks well clear of it (x, y, radius, speed, course).
TRAFFIC = (
    (250.0, 30.0, 4.0, 0.0, 0.0),
    (-150.0, 120.0, 6.0, 0.0, 0.0),
    (60.0, -200.0, 3.0, 0.0, 0.0),
    (-400.0, -120.0, 5.0, 0.3, 90.0),
    (500.0, 250.0, 8.0, 0.2, 270.0),
    (-300.0, 300.0, 3.0, 0.25, 90.0),
)


def soak_scenario_toml(duration_s: float) -> str:
    lap_m = sum(math.dist(a, b) for a, b in zip(LAP, LAP[1:] + LAP[:1], strict=True))
    laps = int(math.ceil(duration_s * SURVEY_SPEED_M_S / lap_m)) + 2  # never finishes early
    lines = [
        'name = "soak-looping-survey"',
        'vessel = "wamv"',
        f"duration_s = {duration_s:.1f}",
        "",
        "[start]",
        "x = 0.0",
        "y = 0.0",
        "yaw_deg = 0.0",
        "",
    ]
    for _ in range(laps):
        for x, y in LAP:
            lines += ["[[waypoints]]", f"x = {x}", f"y = {y}", f"speed = {SURVEY_SPEED_M_S}", ""]
    # The goal is the last waypoint: not the start (where the boat is at rest at t = 0).
    lines += ["[[waypoints]]", "x = 60.0", "y = 30.0", f"speed = {SURVEY_SPEED_M_S}", ""]
    for x, y, r, v, course in TRAFFIC:
        lines += [
            "[[obstacles]]",
            f"x = {x}",
            f"y = {y}",
            f"radius = {r}",
            f"speed = {v}",
            f"course_deg = {course}",
            "",
        ]
    return "\n".join(lines)


def _rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _status_kib(pid: int, keys: tuple[str, ...]) -> dict[str, int]:
    out: dict[str, int] = {}
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            key, _, rest = line.partition(":")
            if key in keys:
                out[key] = int(rest.split()[0])
    except (OSError, ValueError, IndexError):
        pass
    return out


def _pressure_total_us(kind: str) -> dict[str, int]:
    """``/proc/pressure/<kind>``'s cumulative stall times (some, full), µs."""
    out: dict[str, int] = {}
    try:
        for line in Path(f"/proc/pressure/{kind}").read_text().splitlines():
            name, *fields = line.split()
            for f in fields:
                if f.startswith("total="):
                    out[name] = int(f[len("total=") :])
    except (OSError, ValueError):
        pass
    return out


def context_sample(pid: int) -> dict[str, Any]:
    """What else was going on at a sample: the runtime's anonymous vs file-backed RSS and its
    major page faults (a fault that reads the disk stalls the thread that takes it), the load
    average, the machine's IO and CPU pressure (other jobs' writing and computing) and the
    CPU time stolen from the machine by its host (``steal_ms``, cumulative)."""
    out: dict[str, Any] = {
        k.lower(): v for k, v in _status_kib(pid, ("RssAnon", "RssFile", "RssShmem")).items()
    }
    with contextlib.suppress(OSError, ValueError, IndexError):
        stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        out["majflt"] = int(stat[9])  # field 12 of stat(5), counted after the ")"
    with contextlib.suppress(OSError, ValueError, IndexError):
        out["load1"] = float(Path("/proc/loadavg").read_text().split()[0])
    out["io_us"] = _pressure_total_us("io")
    out["cpu_us"] = _pressure_total_us("cpu")
    with contextlib.suppress(OSError, ValueError, IndexError):
        # The 8th value of /proc/stat's "cpu" line: time the hypervisor ran something else
        # on our virtual CPUs (a step slowed x3-4 with nothing else on the machine's books).
        ticks = int(Path("/proc/stat").read_text().split("\n", 1)[0].split()[8])
        out["steal_ms"] = ticks * 1000 // os.sysconf("SC_CLK_TCK")
    return out


def _runtime_child() -> int | None:
    """The `seadrone run` child of this process, if there is one."""
    me = os.getpid()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == me and b"run" in (d / "cmdline").read_bytes().split(b"\0"):
                return int(d.name)
        except (OSError, ValueError, IndexError):
            continue
    return None


class RssSampler:
    """Every ``period_s``: (seconds since start, RSS KiB) of the runtime child (real time) or
    of this process (lockstep), to ``path`` as they are taken, and :func:`context_sample`
    beside it (``context.jsonl``: to explain a miss or a step in RSS afterwards)."""

    def __init__(self, period_s: float, own: bool, path: Path | None = None) -> None:
        self.period_s = period_s
        self.own = own
        self.path = path  # each sample appended as it is taken (JSON lines)
        self.samples: list[tuple[float, int]] = []
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="rss-sampler", daemon=True)

    def start(self) -> RssSampler:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            pid = os.getpid() if self.own else _runtime_child()
            rss = _rss_kib(pid) if pid is not None else None
            if rss is not None:
                sample = (time.monotonic() - self._t0, rss)
                self.samples.append(sample)
                if self.path is not None:  # on disk at once: the run's end may be long after
                    with self.path.open("a") as f:
                        f.write(json.dumps(sample) + "\n")
                    ctx = {"t_s": round(sample[0], 3), "unix_s": round(time.time(), 3)}
                    ctx.update(context_sample(pid))  # type: ignore[arg-type]
                    with self.path.with_name("context.jsonl").open("a") as f:
                        f.write(json.dumps(ctx) + "\n")


def growth_mib_per_h(samples: list[tuple[float, int]], warmup_s: float) -> float | None:
    pts = [(t, kib / 1024.0) for t, kib in samples if t >= warmup_s]
    if len(pts) < 3:
        return None
    n = len(pts)
    mt = sum(t for t, _ in pts) / n
    mm = sum(m for _, m in pts) / n
    var = sum((t - mt) ** 2 for t, _ in pts)
    if var <= 0.0:
        return None
    slope = sum((t - mt) * (m - mm) for t, m in pts) / var  # MiB/s
    return slope * 3600.0


def _log_sizes(out: Path) -> dict[str, int]:
    return {
        p.name: p.stat().st_size
        for p in sorted(out.iterdir())
        if p.is_file() and (".jsonl" in p.name or ".tlog" in p.name)
    }


def run_soak(duration_s: float, out: Path, lockstep: bool, sample_s: float) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "soak.toml"
        path.write_text(soak_scenario_toml(duration_s))
        sc = load_scenario(path)
    (out / "rss.jsonl").unlink(missing_ok=True)
    (out / "context.jsonl").unlink(missing_ok=True)
    sampler = RssSampler(sample_s, own=lockstep, path=out / "rss.jsonl").start()
    t0 = time.monotonic()
    options = HilOptions(seed=1, log_dir=str(out), startup_timeout_s=300.0)
    try:
        run = (run_lockstep if lockstep else run_hil)(sc, options)
    finally:
        sampler.stop()
    wall_s = time.monotonic() - t0
    r, s = run.result, run.summary
    samples = sampler.samples
    after = [kib for t, kib in samples if t >= WARMUP_S]
    report: dict[str, Any] = {
        "mode": "lockstep" if lockstep else "real time (seadrone run on a pty)",
        "duration_s": duration_s,
        "wall_s": round(wall_s, 1),
        "steps": s.get("steps"),
        "deadline_misses": s.get("deadline_misses"),
        "overruns": s.get("overruns"),
        "override_refreshes": s.get("override_refreshes"),
        "step_ms": s.get("step_ms"),
        "solve_ms": s.get("solve_ms"),
        "solver_failures": s.get("solver_failures"),
        "neutral_steps": s.get("neutral_steps"),
        "collisions": r.get("collisions"),
        "min_separation_m": r.get("min_separation_m"),
        "path_length_m": r.get("path_length_m"),
        "runtime_exit_code": run.runtime_exit_code,
        "rss_samples": len(samples),
        "rss_first_after_warmup_mib": round(after[0] / 1024.0, 2) if after else None,
        "rss_last_mib": round(samples[-1][1] / 1024.0, 2) if samples else None,
        "rss_growth_mib_per_h": growth_mib_per_h(samples, WARMUP_S),
        "log_bytes": _log_sizes(out),
        # What the writer threads dropped rather than make a step wait for the disk.
        "log_drops": s.get("log"),
        "tlog_drops": s.get("tlog"),
    }
    (out / "soak.json").write_text(json.dumps(report, indent=2, default=str))
    return report


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="soak", description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=3600.0, metavar="S")
    ap.add_argument("--out", default="out/soak", help="logs, rss.jsonl and soak.json go here")
    ap.add_argument("--lockstep", action="store_true", help="simulated time, in this process")
    ap.add_argument("--sample", type=float, default=30.0, metavar="S", help="RSS sample period")
    args = ap.parse_args(argv)
    report = run_soak(args.duration, Path(args.out), args.lockstep, args.sample)
    print(json.dumps(report, indent=2, default=str))
    return 0 if report["runtime_exit_code"] == 0 and not report["collisions"] else 1


if __name__ == "__main__":
    sys.exit(main())
