"""The independent evaluator (Woerner et al. 2019) on hand-made tracks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from seadrone.runtime.evaluation.colreg_eval import (
    CROSSING_GIVE_WAY,
    CROSSING_STAND_ON,
    HEAD_ON,
    NO_RULE,
    OVERTAKING,
    EvalConfig,
    evaluate_pair,
    safety_score,
)

DT = 0.5
T = np.arange(0.0, 200.0, DT)


def _straight(x0, y0, course_deg, speed):
    yaw = math.radians(90.0 - course_deg)
    v = speed * np.array([math.cos(yaw), math.sin(yaw)])
    xy = np.array([x0, y0]) + T[:, None] * v
    return xy, np.tile(v, (len(T), 1))


def _own_turning(turn_at_s, turn_deg, back_at_s, speed=1.5, speed_during=None):
    """Own ship north from the origin at ``speed``; alters ``turn_deg`` (+ starboard) between
    two times, at ``speed_during`` then."""
    t = T
    during = (t >= turn_at_s) & (t < back_at_s)
    course = np.where(during, turn_deg, 0.0)
    yaw = np.radians(90.0 - course)
    u = np.where(during, speed if speed_during is None else speed_during, speed)
    v = u[:, None] * np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    xy = np.concatenate([[[0.0, 0.0]], np.cumsum(v[:-1] * DT, axis=0)])
    return xy, v


def test_safety_score_breakpoints():
    cfg = EvalConfig()
    assert safety_score(cfg.r_min_m + 1.0, cfg) == 1.0
    assert safety_score(cfg.r_nm_m, cfg) == pytest.approx(1.0 - cfg.gamma_nm)
    assert safety_score(cfg.r_col_m, cfg) == pytest.approx(1.0 - cfg.gamma_nm - cfg.gamma_col)
    assert safety_score(-1.0, cfg) == 0.0


def test_head_on_with_an_early_starboard_turn_scores_well():
    own_xy, own_v = _own_turning(5.0, 40.0, 60.0)
    tgt_xy, tgt_v = _straight(0.0, 240.0, 180.0, 1.5)
    e = evaluate_pair(T, own_xy, own_v, tgt_xy, tgt_v, 4.0)
    assert e["situation"] == HEAD_ON
    assert e["penalties"]["not_starboard"] == 0.0
    assert e["score"] > 0.7 and not e["violation"], e


def test_head_on_turning_to_port_is_a_violation():
    own_xy, own_v = _own_turning(5.0, -40.0, 60.0)
    tgt_xy, tgt_v = _straight(0.0, 240.0, 180.0, 1.5)
    e = evaluate_pair(T, own_xy, own_v, tgt_xy, tgt_v, 4.0)
    assert e["situation"] == HEAD_ON
    assert e["penalties"]["not_starboard"] == 1.0
    assert e["violation"], e


def test_crossing_give_way_passing_ahead_is_penalised():
    # The other from starboard heading west, meeting at (0, 120) at t = 80 s. Own ship turns
    # a little to starboard and speeds across its bow (ahead of it) vs turns hard to starboard
    # (astern of it).
    tgt_xy, tgt_v = _straight(120.0, 120.0, 270.0, 1.5)
    ahead = evaluate_pair(T, *_own_turning(5.0, 30.0, 70.0, speed_during=3.0), tgt_xy, tgt_v, 4.0)
    astern = evaluate_pair(T, *_own_turning(5.0, 60.0, 70.0), tgt_xy, tgt_v, 4.0)
    assert ahead["situation"] == astern["situation"] == CROSSING_GIVE_WAY
    assert astern["penalties"]["passed_ahead"] == 0.0
    assert ahead["score"] < astern["score"]


def test_stand_on_vessel_that_alters_early_is_penalised():
    tgt_xy, tgt_v = _straight(-120.0, 120.0, 90.0, 1.5)  # from port, heading east
    kept = evaluate_pair(T, *_own_turning(500.0, 0.0, 600.0), tgt_xy, tgt_v, 4.0)
    altered = evaluate_pair(T, *_own_turning(5.0, 60.0, 70.0), tgt_xy, tgt_v, 4.0)
    assert kept["situation"] == altered["situation"] == CROSSING_STAND_ON
    assert kept["penalties"]["course_change"] == 0.0
    assert altered["penalties"]["course_change"] == 1.0 and altered["violation"]


def test_overtaking_and_no_rule():
    tgt_xy, tgt_v = _straight(0.0, 40.0, 0.0, 0.8)  # slower, ahead, same course
    e = evaluate_pair(T, *_own_turning(2.0, 40.0, 20.0), tgt_xy, tgt_v, 4.0)
    assert e["situation"] == OVERTAKING
    far_xy, far_v = _straight(200.0, 0.0, 0.0, 1.5)  # parallel, 200 m abeam
    assert (
        evaluate_pair(T, *_own_turning(500.0, 0.0, 600.0), far_xy, far_v, 4.0)["situation"]
        == NO_RULE
    )


def test_stand_on_course_penalties_are_left_out_while_giving_way_to_another():
    from seadrone.runtime.evaluation.colreg_eval import evaluate_run

    own_xy, own_v = _own_turning(5.0, 40.0, 60.0)
    head_on = _straight(0.0, 240.0, 180.0, 1.5)
    from_port = _straight(-120.0, 120.0, 90.0, 1.5)
    out = evaluate_run(T, own_xy, own_v, [(*head_on, 4.0), (*from_port, 4.0)])
    ho, so = out["encounters"]
    assert ho["situation"] == HEAD_ON and so["situation"] == CROSSING_STAND_ON
    assert so["conflict"] and so["penalties"]["course_change"] == 1.0
    assert not so["violation"] and out["violations"] == 0
