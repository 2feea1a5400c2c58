"""The COLREG suite (scenarios/colreg/) in `seadrone hil`: the runtime process against the
stub's AIS traffic, which follows each scenario's motion (scripted manoeuvres included).

Issue 4's criteria per scenario: no collision, every vessel passed at least the declared
safety distance clear, the goal reached, and no rule violation where the rules give a clear
answer (the metrics leave out a stand-on check while the own ship has to give way to another
vessel of the run, as in tests/runtime/test_colreg_scenarios.py).

Every run is real time (about 160 s of boat time plus start-up), so the runs go in parallel:
each pair (stub + runtime) needs ~10 % of a core, and both its ends are paced by the wall
clock, not by CPU. By default a representative subset runs (:data:`DEFAULT_STEMS`); the
rest are marked ``hil_full`` and run with ``SEADRONE_HIL_FULL=1`` (``make hil``) or ``-m``
naming ``hil_full``.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from seadrone.firmware_bridge.mavlink.transport import UdpTransport
from seadrone.firmware_bridge.sitl.stub import SitlStub
from seadrone.firmware_bridge.vessel.frames import yaw_rad_to_course_deg
from seadrone.runtime.evaluation.hil import world_from_scenario
from seadrone.runtime.evaluation.scenario import load_scenario

pytestmark = pytest.mark.hil

COLREG = Path(__file__).resolve().parents[2] / "scenarios" / "colreg"
FILES = sorted(COLREG.glob("*.toml"))
#: One of each kind of obligation: give way (crossing), stand on while the other vessel gives
#: way (its scripted turn reaches the runtime over AIS), stand on and then act alone, and three
#: vessels at once (overtaking, head-on and crossing).
#: Every scenario of the suite runs in lockstep in `make test` (test_lockstep_scenarios.py,
#: deterministic); the real-time runs here are all ``hil_full`` (``make hil``).
DEFAULT_STEMS: tuple[str, ...] = ()
#: The issue's setting: the real-time iteration backend keeps the 0.1 s control period.
SOLVER = "rti"
DEADLINE_S = 0.1
#: Concurrent `seadrone hil` runs (each one stub and one runtime process).
JOBS = int(os.environ.get("SEADRONE_HIL_JOBS", "4"))
# SEADRONE_HIL_OUT=DIR keeps every run's result JSON and logs under DIR/<scenario>/.
#: Beyond a scenario's duration: start-up, shutdown and the traffic-free twin run that the
#: result's ``time_lost_s`` is measured against. Bounds a stuck run, not a timing claim.
RUN_MARGIN_S = 180.0


def _params() -> list[Any]:
    return [
        pytest.param(p, id=p.stem, marks=() if p.stem in DEFAULT_STEMS else pytest.mark.hil_full)
        for p in FILES
    ]


# --- the stub's traffic is the scenario's (no processes, no wall clock) --------------------


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_stub_traffic_follows_the_scenario_motion_exactly(path):
    sc = load_scenario(path)
    world = world_from_scenario(sc, noise=False)
    stub = SitlStub(world, UdpTransport("127.0.0.1", 0, listen=True))
    assert len(world.obstacles) == len(sc.obstacles)
    times = [0.0, 0.5 * sc.duration_s, sc.duration_s] + [
        o.maneuver.at_s + dt for o in sc.obstacles if o.maneuver for dt in (-0.01, 0.0, 0.01)
    ]
    for o, ob in zip(sc.obstacles, world.obstacles, strict=True):
        assert ob.maneuver == o.maneuver and ob.radius_m == o.radius_m
        for t in times:
            assert ob.position_at(t) == pytest.approx(o.position_at(t), abs=1e-9)
            course_rad, speed = ob.course_speed_at(t)
            vx, vy = o.velocity_at(t)
            assert speed == pytest.approx(math.hypot(vx, vy), abs=1e-9)
            if speed > 0.0:
                assert math.degrees(course_rad) == pytest.approx(
                    yaw_rad_to_course_deg(math.atan2(vy, vx)), abs=1e-6
                )
    # What AIS says at the start is the initial course and speed of every vessel (the
    # report each would make; the stub sends one vessel per AIS_VESSEL, as Rover does).
    ais = [stub.ais.sample(i, 0.0) for i in range(len(world.obstacles))]
    for msg, o in zip(ais, sc.obstacles, strict=True):
        cog_cdeg = round(yaw_rad_to_course_deg(o.yaw_rad) * 100.0) % 36000
        assert (msg.COG, msg.velocity) == (cog_cdeg, round(o.speed_m_s * 100.0))


# --- the suite in hil ----------------------------------------------------------------------


@dataclass
class HilResult:
    result: dict[str, Any]
    exit_code: int
    wall_s: float
    out_dir: Path
    stderr: str


def _hil_command(path: Path, out: Path) -> list[str]:
    return [
        sys.executable,
        "-m",
        "seadrone.cli",
        "hil",
        str(path),
        "--vessel",
        "wamv",
        "--solver",
        SOLVER,
        "--deadline",
        str(DEADLINE_S),
        "--json",
        str(out / "result.json"),
        "--log-dir",
        str(out),
    ]


def run_in_parallel(paths: Iterable[Path], root: Path, jobs: int) -> dict[str, HilResult]:
    """``seadrone hil`` for every path, at most ``jobs`` at a time; each run bounded by its
    scenario's duration plus :data:`RUN_MARGIN_S`."""
    pending = list(paths)
    running: dict[str, tuple[subprocess.Popen[str], float, float, Path]] = {}
    done: dict[str, HilResult] = {}
    while pending or running:
        while pending and len(running) < max(1, jobs):
            path = pending.pop(0)
            out = root / path.stem
            out.mkdir(parents=True, exist_ok=True)
            err = (out / "hil.stderr").open("w")
            proc = subprocess.Popen(
                _hil_command(path, out),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=err,
                text=True,
            )
            err.close()  # the child has its own copy
            limit_s = load_scenario(path).duration_s + RUN_MARGIN_S
            running[path.stem] = (proc, time.monotonic(), limit_s, out)
        time.sleep(0.5)
        for stem, (proc, started, limit_s, out) in list(running.items()):
            if proc.poll() is None and time.monotonic() - started < limit_s:
                continue
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=30.0)
            del running[stem]
            result_path = out / "result.json"
            result = json.loads(result_path.read_text()) if result_path.exists() else {}
            done[stem] = HilResult(
                result,
                proc.returncode,
                time.monotonic() - started,
                out,
                (out / "hil.stderr").read_text()[-3000:],
            )
    return done


HIL_TEST = "test_colreg_scenario_in_hil_is_safe_reached_and_by_the_rules"


def _selected(session: pytest.Session) -> list[Path]:
    """The scenarios whose HIL test will run (collected, selected and not skipped)."""
    return [
        item.callspec.params["path"]
        for item in session.items
        if isinstance(item, pytest.Function)
        and item.originalname == HIL_TEST
        and item.get_closest_marker("skip") is None
    ]


@pytest.fixture(scope="module")
def colreg_hil(request, tmp_path_factory) -> Callable[[Path], HilResult]:
    """All the selected scenarios are flown at once, on the first request."""
    selected = _selected(request.session)
    runs: dict[str, HilResult] = {}

    def get(path: Path) -> HilResult:
        if not runs:
            keep = os.environ.get("SEADRONE_HIL_OUT")
            root = Path(keep) if keep else tmp_path_factory.mktemp("hil-colreg")
            runs.update(run_in_parallel(selected, root, JOBS))
        return runs[path.stem]

    return get


@pytest.mark.parametrize("path", _params())
def test_colreg_scenario_in_hil_is_safe_reached_and_by_the_rules(colreg_hil, path):
    run = colreg_hil(path)
    r = run.result
    assert r, f"no result JSON (exit {run.exit_code}):\n{run.stderr}"
    sc = load_scenario(path)
    figures = {
        k: r.get(k)
        for k in (
            "reached",
            "position_error_m",
            "min_separation_m",
            "collisions",
            "colreg_violations",
            "deadline_misses",
            "overruns",
            "runtime_exit_code",
        )
    }
    assert r["mode"] == "hil" and r["solver"] == SOLVER and r["deadline_s"] == DEADLINE_S
    assert r["reached"], figures
    assert r["position_error_m"] <= 0.5, figures
    assert r["collisions"] == 0, figures
    assert r["min_separation_m"] >= sc.min_separation_m, figures
    assert len(r["obstacles"]) == len(sc.obstacles)
    for o in r["obstacles"]:
        assert o["min_separation_m"] >= sc.min_separation_m, o
        assert o["colreg"]["applies"], o  # every vessel of the suite is a rule encounter
        assert o["colreg"]["violations"] == 0, o
    assert r["colreg_violations"] == 0, figures
    assert r["runtime_exit_code"] == 0 and run.exit_code == 0, run.stderr
