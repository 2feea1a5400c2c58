"""Every scenario of scenarios/colreg/ closed loop: safe, reached, and by the rules.

Run with the ``sqp`` backend (deterministic, ~10x faster than Ipopt here; a failed SQP step
falls back to Ipopt in the same step) to keep the suite within its time budget.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

import seadrone.runtime.evaluation.simulate as simulate_module
from seadrone.runtime.evaluation.scenario import load_scenario
from tests.conftest import full_unless

COLREG = Path(__file__).resolve().parents[2] / "scenarios" / "colreg"
FILES = sorted(COLREG.glob("*.toml"))
#: Flown in make test elsewhere (tests/hil/test_lockstep_scenarios.py: the stand-on vessel
#: that has to act) or by a larger case of the same kind (multi_three): here in make test-full.
SIMULATE_FULL = {"crossing_stand_on_no_give_way", "multi_two"}


def test_a_scripted_manoeuvre_reaches_the_controller():
    """The stand-on case needs the other vessel's new velocity after its scripted turn."""
    sc = load_scenario(COLREG / "crossing_stand_on.toml")
    (o,) = sc.obstacles
    assert o.maneuver is not None
    t = o.maneuver.at_s + 1.0
    (v,) = simulate_module.vessels_at(sc, t)
    assert math.isclose(v.vx_m_s, o.velocity_at(t)[0], abs_tol=1e-9)
    assert math.isclose(v.vy_m_s, o.velocity_at(t)[1], abs_tol=1e-9)
    assert not math.isclose(v.vx_m_s, o.velocity_enu_m_s[0], abs_tol=1e-3) or not math.isclose(
        v.vy_m_s, o.velocity_enu_m_s[1], abs_tol=1e-3
    )


@pytest.fixture
def results(closed_loop):
    return lambda path: closed_loop(path, None, "sqp")  # the twins of shared routes run once


def test_the_suite_has_every_encounter_type():
    names = {p.stem for p in FILES}
    assert {
        "head_on",
        "crossing_give_way",
        "crossing_stand_on",
        "crossing_stand_on_no_give_way",
        "overtaking",
        "overtaken",
        "multi_two",
        "multi_three",
    } <= names
    for p in FILES:
        sc = load_scenario(p)
        assert sc.obstacles and sc.min_separation_m > 0.0, p


@pytest.mark.slow
@pytest.mark.parametrize(
    "path",
    [pytest.param(p, id=p.stem, marks=full_unless(p.stem not in SIMULATE_FULL)) for p in FILES],
)
def test_colreg_scenario_is_safe_reached_and_by_the_rules(results, path):
    r = results(path)
    sc = load_scenario(path)
    assert r["reached"], r
    assert r["collisions"] == 0
    assert r["min_separation_m"] >= sc.min_separation_m
    for o in r["obstacles"]:
        assert o["min_separation_m"] >= sc.min_separation_m, o
        assert o["colreg"]["applies"], o  # every vessel of the suite is a rule encounter
        assert o["colreg"]["violations"] == 0, o
    assert r["colreg_violations"] == 0
    assert r["time_lost_s"] is not None and r["time_lost_s"] >= -1.0


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "encounters", "side"),
    [
        ("head_on", ["head_on"], "port"),
        ("crossing_give_way", ["crossing_give_way"], "port"),
        ("crossing_stand_on", ["crossing_stand_on"], "port"),
        pytest.param(
            "crossing_stand_on_no_give_way",
            ["crossing_stand_on"],
            "port",
            marks=full_unless("crossing_stand_on_no_give_way" not in SIMULATE_FULL),
        ),
        ("overtaking", ["overtaking"], "port"),
        ("overtaken", ["overtaken"], "starboard"),
    ],
)
def test_encounter_and_passing_side(results, name, encounters, side):
    r = results(COLREG / f"{name}.toml")
    assert [o["encounter"] for o in r["obstacles"]] == encounters
    assert r["obstacles"][0]["own_side"] == side


@pytest.mark.slow
def test_stand_on_with_a_give_way_vessel_loses_no_time(results):
    """The other vessel gives way, so the own ship keeps its route: nothing lost."""
    r = results(COLREG / "crossing_stand_on.toml")
    assert abs(r["time_lost_s"]) <= 1.0
    assert r["max_cross_track_m"] <= 1.0
