"""The Imazu set (runtime/evaluation/imazu.py): its geometry, and a sample closed loop.

The whole set runs with ``seadrone imazu`` (docs/results.md has the table); ``make test`` runs
the cases of ``SAMPLE`` with the ``sqp`` backend.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from seadrone.runtime.control.situation import classify_encounter, cpa
from seadrone.runtime.evaluation.imazu import (
    IMAZU_CASES,
    ImazuConfig,
    case_scenario,
    run_imazu,
)
from tests.conftest import full_selected, full_unless

#: Overtaking alone in make test; head-on with a crossing and overtaking with two crossing as
#: well in make test-full (SEADRONE_FULL=1).
SAMPLE = [3]
SAMPLE_FULL = [3, 5, 22]


def test_the_set_has_22_cases_of_one_to_three_targets():
    assert sorted(IMAZU_CASES) == list(range(1, 23))
    counts = [len(IMAZU_CASES[c]) for c in range(1, 23)]
    assert counts == [1] * 4 + [2] * 7 + [3] * 11


@pytest.mark.parametrize("case", sorted(IMAZU_CASES))
def test_every_target_meets_the_own_ship_at_the_crossing_point(case):
    cfg = ImazuConfig()
    sc = case_scenario(case, cfg)
    own_v = (0.0, cfg.own_speed_m_s)
    assert sc.waypoints[-1].y_m == pytest.approx(cfg.route_length_m)
    for o in sc.obstacles:
        cpa_m, tcpa_s = cpa((0.0, 0.0), own_v, (o.x_m, o.y_m), o.velocity_enu_m_s)
        assert cpa_m == pytest.approx(0.0, abs=1e-6)
        assert tcpa_s == pytest.approx(cfg.nominal_s / 2.0, rel=1e-6)
        assert o.radius_m == cfg.target_radius_m


def test_the_single_target_cases_are_the_four_encounter_types():
    def kind(case):
        (o,) = case_scenario(case).obstacles
        return classify_encounter((0.0, 0.0), math.pi / 2, 1.5, (o.x_m, o.y_m), o.velocity_enu_m_s)

    assert [kind(c) for c in (1, 2, 3, 4)] == [
        "head_on",
        "crossing_give_way",
        "overtaking",
        "crossing_stand_on",
    ]
    (slow,) = case_scenario(3).obstacles
    assert slow.speed_m_s == pytest.approx(0.7 * 1.5)


@pytest.fixture(scope="module")
def sample(request):
    cases = SAMPLE_FULL if full_selected(request.config) else SAMPLE
    rows, summary = run_imazu(cases, backend="sqp", jobs=1)
    return {r["case"]: r for r in rows}, summary


@pytest.mark.slow
@pytest.mark.parametrize(
    "case", [pytest.param(c, marks=full_unless(c in SAMPLE)) for c in SAMPLE_FULL]
)
def test_sampled_case_is_reached_safely_and_by_the_rules(sample, case):
    rows, _ = sample
    r = rows[case]
    cfg = ImazuConfig()
    assert r["reached"], r  # within the nominal time + 50 %
    assert r["collisions"] == 0
    assert r["min_separation_m"] >= cfg.min_separation_m
    assert r["colreg_violations"] == 0, r
    assert r["eval_violations"] == 0, r["result"]["colreg_eval"]


@pytest.mark.slow
def test_overtaking_alone_rejoins_ahead_and_costs_little(sample):
    """Case 3: before issue 14 the boat ran on 25 m beside the route to its end and waited
    beside the goal (76 s lost); now it passes 10 m clear, cuts back in ahead once that keeps
    10 m, and loses about 10 s. (Issue 14's 20 % / 10 % targets are not met by every case
    yet: docs/results.md#imazu-set.)"""
    rows, _ = sample
    r = rows[3]
    cfg = ImazuConfig()
    assert r["time_lost_s"] is not None and r["time_lost_s"] <= 0.1 * cfg.nominal_s, r
    assert r["smoothness"]["max_yaw_rate_reversals_per_manoeuvre"] <= 1, r["smoothness"]
    assert np.isfinite(r["min_separation_m"])
