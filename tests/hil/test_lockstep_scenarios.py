"""Whole scenarios flown by the real runtime against the stub in lockstep
(runtime/evaluation/lockstep.py, ``"mode": "lockstep"``): every COLREG scenario of
scenarios/colreg/ and the thesis scenarios, with issue 4's criteria, on simulated time.

Moved here from the real-time pty runs (test_hil_colreg.py ran four of the COLREG suite by
default, test_hil_scenarios.py three thesis files), which stay in ``make hil``. A lockstep
run is deterministic (same scenario and seed, same result at any machine load): a test
below proves it. Solve time costs no simulated time, so deadline figures are not measured
here (the real-time runs measure them).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from seadrone.runtime.evaluation.hil import HilOptions, HilRun
from seadrone.runtime.evaluation.lockstep import run_lockstep
from seadrone.runtime.evaluation.scenario import load_scenario, with_vessel
from tests.conftest import full_unless

pytestmark = pytest.mark.hil

ROOT = Path(__file__).resolve().parents[2] / "scenarios"
COLREG = sorted((ROOT / "colreg").glob("*.toml"))
#: In make test: three vessels at once, the overtaking rejoin, and the stand-on vessel that has
#: to act (the run that once broke a rule in HIL only). Every file runs in `simulate` in make
#: test (tests/runtime/test_colreg_scenarios.py); all eight here in make test-full.
COLREG_IN_MAKE_TEST = {"multi_three", "overtaking", "crossing_stand_on_no_give_way"}
THESIS = ["no_obstacle_1", "no_obstacle_2", "stationary_obstacle_180kg"]
#: stationary_obstacle_180kg is flown in lockstep in make test by test_lockstep_thrust_path.py
#: (the scenario's own profile, Rover's defaults); here on wamv in make test-full.
THESIS_FULL = {"stationary_obstacle_180kg"}


@pytest.mark.parametrize(
    "path",
    [pytest.param(p, id=p.stem, marks=full_unless(p.stem in COLREG_IN_MAKE_TEST)) for p in COLREG],
)
def test_colreg_scenario_in_lockstep_is_safe_reached_and_by_the_rules(path):
    sc = load_scenario(path)
    run = run_lockstep(sc, HilOptions(solver_backend="rti", seed=0))
    r = run.result
    figures = {
        k: r.get(k)
        for k in ("reached", "position_error_m", "min_separation_m", "collisions")
        + ("colreg_violations", "time_to_goal_s")
    }
    assert r["mode"] == "lockstep" and r["solver"] == "rti"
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


_THESIS_RUNS: dict[str, HilRun] = {}


def _thesis_run(stem: str) -> HilRun:
    """The thesis file on the wamv profile (as ``hil --vessel wamv``), seed 0; each run once."""
    if stem not in _THESIS_RUNS:
        sc = with_vessel(load_scenario(ROOT / "thesis" / f"{stem}.toml"), "wamv")
        _THESIS_RUNS[stem] = run_lockstep(sc, HilOptions(seed=0, vessel_spec="wamv"))
    return _THESIS_RUNS[stem]


@pytest.mark.parametrize(
    "stem", [pytest.param(s, marks=full_unless(s not in THESIS_FULL)) for s in THESIS]
)
def test_thesis_scenario_in_lockstep_reaches_goal_without_collision(stem):
    r = _thesis_run(stem).result
    assert r["mode"] == "lockstep" and r["profile"] == "wamv"
    assert r["reached"], r
    assert r["collisions"] == 0
    assert r["position_error_m"] <= 0.5
    assert r["solver_failures"] == 0
    lat = r["latency_ms"]  # simulated: the fix's arrival to the override's write
    assert 0.0 <= lat["median"] <= lat["p99"] <= lat["max"] <= 100.0


def test_lockstep_run_is_deterministic():
    """The same scenario and seed again: the same truth, step for step, whatever the load."""
    a = _thesis_run("no_obstacle_2")
    sc = with_vessel(load_scenario(ROOT / "thesis" / "no_obstacle_2.toml"), "wamv")
    b = run_lockstep(sc, HilOptions(seed=0, vessel_spec="wamv"))
    assert a.history.t_s == b.history.t_s
    assert [list(s) for s in a.history.states] == [list(s) for s in b.history.states]
    keep = ("reached", "time_to_goal_s", "final", "position_error_m", "steps", "path_length_m")
    assert {k: a.result[k] for k in keep} == {k: b.result[k] for k in keep}
