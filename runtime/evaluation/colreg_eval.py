"""An independent COLREG evaluator: Woerner et al.'s protocol scores from recorded trajectories.

Woerner, Benjamin, Novitzky, Leonard, "Quantifying protocol evaluation for autonomous
collision avoidance: toward establishing COLREGS compliance metrics", Autonomous Robots 43
(2019) 967-992. The paper scores one own-ship/contact pair from the two tracks alone: entry
criteria at detection decide the rule (13, 14, 15 with 16 or 17), the safety of the passing
(range at the CPA) and penalties for a delayed manoeuvre, a manoeuvre that is not readily
apparent, a turn that is not to starboard (head-on), a passage that is not port to port
(head-on), passing ahead (crossing give-way, and cutting in after overtaking), course or speed
changes of a stand-on vessel and a stand-on turn to port towards a vessel on the port side.
The structure (which penalty multiplies which score) follows the paper's algorithms as
reproduced by NTNU's post-mission evaluation tool (Minne 2017; Hagen et al.); the parameters
are ours, scaled to a 5 m boat at 1.5 m/s (``EvalConfig``; docs/colreg.md gives the reasons).

Nothing here imports the planner: the evaluator sees what an observer sees (positions,
velocities over ground, radii), so it checks the planner rather than agreeing with it.

Angles: courses are nautical (0 north, clockwise) from the velocity over ground; ``beta`` is
the relative bearing of the contact from the own course, ``alpha`` that of the own ship from
the contact's course, both clockwise in [0, 360). Ranges are clearances (centre distance less
both radii), so the thresholds read as the declared separation does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

# Situations (entry criteria at detection)
OVERTAKING = "overtaking"  # own ship overtakes: gives way (Rules 13, 16)
OVERTAKEN = "overtaken"  # own ship is overtaken: stands on (Rules 13, 17)
HEAD_ON = "head_on"  # Rule 14
CROSSING_GIVE_WAY = "crossing_give_way"  # Rules 15, 16
CROSSING_STAND_ON = "crossing_stand_on"  # Rules 15, 17
NO_RULE = "none"  # no risk at detection, opening range, or never within range
GIVE_WAY = (OVERTAKING, CROSSING_GIVE_WAY, HEAD_ON)
STAND_ON = (OVERTAKEN, CROSSING_STAND_ON)


@dataclass(frozen=True)
class EvalConfig:
    """Parameters (clearances in metres, angles in degrees, speeds in m/s).

    r_detect_m: the rules start to apply (Woerner's detection range) within this clearance.
    r_stand_on_act_m: a stand-on vessel may act alone within this clearance (Rule 17(a)(ii));
        its course and speed are judged from detection to here.
    r_pref_m, r_min_m, r_nm_m, r_col_m: preferred, minimum acceptable, near-miss, collision
        clearance at the CPA (the safety score's breakpoints).
    risk_cpa_m: at detection, a predicted CPA clearance below this is a risk of collision
        (else no rule applies).
    gamma_nm, gamma_col: safety penalties at the near-miss and collision breakpoints.
    chi_md_deg, v_md_m_s: smallest detectable course and speed change (a manoeuvre starts).
    chi_app_deg, v_app_ratio: a course change of this, or a speed change of this fraction,
        is readily apparent (Rule 8(b)).
    head_on_deg: head-on when each is within this of the other's bow.
    stern_from_deg: the stern sector starts this far from the bow (Rule 13(b): 112.5).
    starboard_turn_deg: a head-on turn counts as to starboard once it reaches this.
    port_turn_deg: a stand-on turn to port beyond this is penalised (Rule 17(c)).
    ahead_13_deg: after overtaking, cutting in within this of the overtaken's bow ...
    gamma_*: penalty weights as in the paper's algorithms.
    pass_score: an encounter scoring below this counts as a violation.
    """

    r_detect_m: float = 300.0
    r_stand_on_act_m: float = 40.0
    r_pref_m: float = 20.0
    r_min_m: float = 10.0
    r_nm_m: float = 5.0
    r_col_m: float = 0.0
    risk_cpa_m: float = 20.0
    gamma_nm: float = 0.4
    gamma_col: float = 0.6
    chi_md_deg: float = 5.0
    v_md_m_s: float = 0.2
    chi_app_deg: float = 30.0
    v_app_ratio: float = 0.5
    head_on_deg: float = 13.0
    stern_from_deg: float = 112.5
    starboard_turn_deg: float = 20.0
    port_turn_deg: float = 10.0
    ahead_13_deg: float = 45.0
    gamma_ahead_13: float = 0.3
    gamma_nsb_14: float = 0.6
    gamma_delay_14: float = 0.2
    gamma_ptp_14: float = 1.0
    gamma_ahead_15: float = 0.5
    gamma_17_safety: float = 0.6
    gamma_17_port_turn: float = 0.7
    pass_score: float = 0.6


def _wrap360(a: np.ndarray | float) -> Any:
    return np.mod(a, 360.0)


def _wrap180(a: np.ndarray | float) -> Any:
    return np.mod(np.asarray(a) + 180.0, 360.0) - 180.0


def _course_deg(v_enu: np.ndarray) -> np.ndarray:
    return _wrap360(np.degrees(np.arctan2(v_enu[..., 0], v_enu[..., 1])))


def _bearing_deg(from_xy: np.ndarray, course_deg: np.ndarray, to_xy: np.ndarray) -> np.ndarray:
    d = to_xy - from_xy
    return _wrap360(np.degrees(np.arctan2(d[..., 0], d[..., 1])) - course_deg)


def safety_score(r_cpa_m: float, cfg: EvalConfig) -> float:
    """Piecewise linear in the CPA clearance: 1 at r_min and above, 0 at a collision."""
    if r_cpa_m >= cfg.r_min_m:
        return 1.0
    if r_cpa_m >= cfg.r_nm_m:
        return 1.0 - cfg.gamma_nm * (cfg.r_min_m - r_cpa_m) / (cfg.r_min_m - cfg.r_nm_m)
    if r_cpa_m >= cfg.r_col_m:
        span = max(cfg.r_nm_m - cfg.r_col_m, 1e-9)
        return 1.0 - cfg.gamma_nm - cfg.gamma_col * (cfg.r_nm_m - r_cpa_m) / span
    return 0.0


def _situation(beta: float, alpha: float, cfg: EvalConfig) -> str:
    """Woerner's entry criteria from the two relative bearings at detection."""

    def stern(b: float) -> bool:
        return cfg.stern_from_deg < b < 360.0 - cfg.stern_from_deg

    if stern(alpha):
        return OVERTAKING  # we are in its stern sector
    if stern(beta):
        return OVERTAKEN
    if abs(_wrap180(beta)) < cfg.head_on_deg and abs(_wrap180(alpha)) < cfg.head_on_deg:
        return HEAD_ON
    return CROSSING_GIVE_WAY if beta < 180.0 else CROSSING_STAND_ON


def evaluate_pair(
    t_s: np.ndarray,
    own_xy: np.ndarray,
    own_v: np.ndarray,
    tgt_xy: np.ndarray,
    tgt_v: np.ndarray,
    radii_m: float,
    cfg: EvalConfig | None = None,
) -> dict[str, Any]:
    """Score one own-ship/contact pair from their tracks (T,2 arrays each; velocities ENU)."""
    cfg = cfg or EvalConfig()
    d = tgt_xy - own_xy
    clear = np.hypot(d[:, 0], d[:, 1]) - radii_m
    inside = np.flatnonzero(clear <= cfg.r_detect_m)
    k_cpa = int(np.argmin(clear))
    r_cpa = float(clear[k_cpa])
    out: dict[str, Any] = {
        "situation": NO_RULE,
        "cpa_t_s": round(float(t_s[k_cpa]), 2),
        "cpa_clearance_m": round(r_cpa, 2),
        "safety": round(safety_score(r_cpa, cfg), 3),
    }
    if not len(inside) or inside[0] >= k_cpa:
        out["score"] = out["safety"]
        out["violation"] = out["safety"] < cfg.pass_score
        return out
    k0 = int(inside[0])
    own_course = _course_deg(own_v)
    tgt_course = _course_deg(tgt_v)
    own_speed = np.hypot(own_v[:, 0], own_v[:, 1])
    beta = _bearing_deg(own_xy, own_course, tgt_xy)
    alpha = _bearing_deg(tgt_xy, tgt_course, own_xy)
    # Risk at detection: the constant-velocity CPA from there.
    w = tgt_v[k0] - own_v[k0]
    w2 = float(w @ w)
    t_c = max(0.0, -float(d[k0] @ w) / w2) if w2 > 1e-12 else 0.0
    cpa0 = float(np.hypot(*(d[k0] + w * t_c))) - radii_m
    situation = _situation(float(beta[k0]), float(alpha[k0]), cfg)
    if cpa0 >= cfg.risk_cpa_m or t_c <= 0.0:
        situation = NO_RULE
    out["situation"] = situation
    out["detect_t_s"] = round(float(t_s[k0]), 2)
    out["detect_cpa_m"] = round(cpa0, 2)
    s_safety = safety_score(r_cpa, cfg)
    if situation == NO_RULE:
        out["score"] = round(s_safety, 3)
        out["violation"] = s_safety < cfg.pass_score
        return out

    # Course and speed changes from detection to the CPA (+ = to starboard, clockwise).
    dchi = _wrap180(own_course[k0 : k_cpa + 1] - own_course[k0])
    dv = own_speed[k0 : k_cpa + 1] - own_speed[k0]
    u0 = max(float(own_speed[k0]), 1e-6)
    # A manoeuvre begins at the first detectable change; Woerner's delay penalty compares the
    # range then with the range at detection and at the CPA. A manoeuvre begun before
    # detection (the planner acts on risk, earlier) is no delay at all.
    pre = _wrap180(own_course[: k0 + 1] - own_course[0])
    already = bool(np.any(np.abs(pre) >= cfg.chi_md_deg)) or abs(own_speed[k0] - own_speed[0]) >= (
        cfg.v_md_m_s
    )
    moved = np.flatnonzero((np.abs(dchi) >= cfg.chi_md_deg) | (np.abs(dv) >= cfg.v_md_m_s))
    if already:
        p_delay = 0.0
    elif len(moved):
        r_man = float(clear[k0 + moved[0]])
        span = max(float(clear[k0]) - r_cpa, 1e-6)
        p_delay = float(np.clip((float(clear[k0]) - r_man) / span, 0.0, 1.0))
    else:
        p_delay = 1.0
    # Readily apparent: the largest course change (from the course before any manoeuvre) or
    # speed change up to the CPA.
    chi_ref = own_course[0]
    dchi_all = _wrap180(own_course[: k_cpa + 1] - chi_ref)
    chi_max = float(np.max(np.abs(dchi_all)))
    v_max = float(np.max(np.abs(own_speed[: k_cpa + 1] - own_speed[0])))
    p_na_chi = max(0.0, 1.0 - chi_max / cfg.chi_app_deg)
    p_na_v = max(0.0, 1.0 - v_max / (cfg.v_app_ratio * max(float(own_speed[0]), 1e-6)))
    p_na = p_na_chi * p_na_v  # apparent by course or by speed
    penalties: dict[str, float] = {}
    if situation in (OVERTAKING, CROSSING_GIVE_WAY, HEAD_ON):
        s16 = s_safety * (1.0 - p_delay) * (1.0 - p_na)
        penalties.update(delay=p_delay, not_apparent=p_na)
        if situation == OVERTAKING:
            after = np.arange(k_cpa, len(t_s))
            ahead = (np.abs(_wrap180(alpha[after])) < cfg.ahead_13_deg) & (
                clear[after] < cfg.r_min_m
            )
            p_ahead = 1.0 if np.any(ahead) else 0.0
            penalties["cut_in_ahead"] = p_ahead
            score = s16 - cfg.gamma_ahead_13 * p_ahead
        elif situation == CROSSING_GIVE_WAY:
            p_ahead = 1.0 if abs(_wrap180(alpha[k_cpa])) < 90.0 else 0.0
            penalties["passed_ahead"] = p_ahead
            score = s16 - cfg.gamma_ahead_15 * p_ahead
        else:
            starboard = float(np.max(dchi_all)) >= cfg.starboard_turn_deg
            p_nsb = 0.0 if starboard else 1.0
            b, a = math.radians(beta[k_cpa]), math.radians(alpha[k_cpa])
            # 1 when each has the other on its port beam (bearing 270): port to port.
            s_ptp = ((1.0 - math.sin(b)) / 2.0) ** 2 * ((1.0 - math.sin(a)) / 2.0) ** 2
            penalties.update(not_starboard=p_nsb, not_port_to_port=1.0 - s_ptp)
            score = (
                (
                    1.0
                    - cfg.gamma_nsb_14 * p_nsb
                    - cfg.gamma_delay_14 * p_delay
                    - cfg.gamma_ptp_14 * (1.0 - s_ptp)
                )
                * (1.0 - p_na_chi)
                * s_safety
            )
    else:
        # Stand-on: course and speed kept until the contact is within the acting range.
        act = np.flatnonzero(clear[k0 : k_cpa + 1] <= cfg.r_stand_on_act_m)
        k_act = k0 + (int(act[0]) if len(act) else k_cpa - k0)
        held_chi = _wrap180(own_course[k0 : k_act + 1] - own_course[k0])
        held_v = own_speed[k0 : k_act + 1] - own_speed[k0]
        chi_held = float(np.max(np.abs(held_chi)))
        v_held = float(np.max(np.abs(held_v)))
        p_chi = min(1.0, max(0.0, chi_held - cfg.chi_md_deg) / (cfg.chi_app_deg - cfg.chi_md_deg))
        p_v = min(1.0, max(0.0, v_held - cfg.v_md_m_s) / (cfg.v_app_ratio * u0))
        port_side = beta[k0 : k_cpa + 1] > 180.0
        p_port = 1.0 if np.any(port_side & (dchi < -cfg.port_turn_deg)) else 0.0
        penalties.update(course_change=p_chi, speed_change=p_v, port_turn=p_port)
        score = (
            1.0
            - cfg.gamma_17_safety * (1.0 - s_safety)
            - min(1.0, p_chi + p_v)
            - cfg.gamma_17_port_turn * p_port
        )
    score = float(max(0.0, min(1.0, score)))
    out["penalties"] = {k: round(float(v), 3) for k, v in penalties.items()}
    out["score"] = round(score, 3)
    out["violation"] = bool(score < cfg.pass_score)
    return out


def evaluate_run(
    t_s: list[float] | np.ndarray,
    own_xy: np.ndarray,
    own_v_enu: np.ndarray,
    targets: list[tuple[np.ndarray, np.ndarray, float]],
    cfg: EvalConfig | None = None,
) -> dict[str, Any]:
    """Every contact of one run: ``targets`` = [(xy (T,2), v_enu (T,2), radii sum)]."""
    t = np.asarray(t_s, dtype=float)
    encounters = []
    for j, (xy, v, radii) in enumerate(targets):
        e = evaluate_pair(t, own_xy, own_v_enu, xy, v, radii, cfg)
        e["index"] = j
        encounters.append(e)
    # Several vessels: where the own ship gives way to one while it would stand on for another,
    # the rules ask nothing clear of the stand-on pair (Rule 2(b)); its course and speed
    # penalties are then not counted (the port-turn and safety terms still are).
    give_way = [e for e in encounters if e["situation"] in GIVE_WAY]
    for e in encounters:
        if e["situation"] in STAND_ON and give_way:
            e["conflict"] = True
            p = e["penalties"]
            cfg_ = cfg or EvalConfig()
            safety = e["safety"]
            score = (
                1.0
                - cfg_.gamma_17_safety * (1.0 - safety)
                - cfg_.gamma_17_port_turn * p["port_turn"]
            )
            e["score"] = round(max(0.0, min(1.0, score)), 3)
            e["violation"] = bool(e["score"] < cfg_.pass_score)
    rule = [e for e in encounters if e["situation"] != NO_RULE]
    return {
        "method": "woerner2019",
        "encounters": encounters,
        "rule_encounters": len(rule),
        "violations": sum(1 for e in encounters if e["violation"]),
        "min_score": min((e["score"] for e in encounters), default=None),
        "mean_score": round(float(np.mean([e["score"] for e in rule])), 3) if rule else None,
    }
