"""The Monte-Carlo generator: seeded, geometry per encounter type, and a small closed-loop run."""

from __future__ import annotations

import json

import pytest

from seadrone import cli
from seadrone.runtime.control.situation import classify_encounter
from seadrone.runtime.evaluation.montecarlo import (
    ENCOUNTER_TYPES,
    MonteCarloConfig,
    draw_encounters,
    encounter_scenario,
)


def test_the_same_seed_draws_the_same_encounters():
    cfg = MonteCarloConfig()
    assert draw_encounters(20, 7, cfg) == draw_encounters(20, 7, cfg)
    assert draw_encounters(20, 7, cfg) != draw_encounters(20, 8, cfg)


def test_every_drawn_vessel_is_the_encounter_it_claims_to_be():
    cfg = MonteCarloConfig()
    encounters = draw_encounters(60, 3, cfg)
    kinds = set()
    for e in encounters:
        lo, hi = cfg.vessels_per_encounter
        assert lo <= len(e.vessels) <= hi
        assert e.own_speed_m_s in cfg.own_speeds_m_s
        sc = encounter_scenario(e, 3, cfg)
        assert sc.min_separation_m == cfg.min_separation_m
        for v, o in zip(e.vessels, sc.obstacles, strict=True):
            kinds.add(v.kind)
            got = classify_encounter(
                (0, 0), 1.5707963, e.own_speed_m_s, (o.x_m, o.y_m), o.velocity_enu_m_s
            )
            assert got == v.kind
    assert kinds == set(ENCOUNTER_TYPES)


@pytest.mark.slow
def test_a_small_seeded_sample_has_no_collision(tmp_path):
    out = tmp_path / "mc.json"
    assert cli.main(["montecarlo", "--count", "8", "--seed", "0", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    s = data["summary"]
    assert s["encounters"] == 8 and len(data["encounters"]) == 8
    assert s["collisions"] == 0
    assert s["min_separation_m"]["min"] >= MonteCarloConfig().min_separation_m
    assert s["reached"] == 8
    assert 0.0 <= s["colreg_violation_rate"] <= 1.0
    assert s["time_lost_s"]["median"] is not None
