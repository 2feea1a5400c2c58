"""Closed-loop history -> the result JSON of the README (shared by ``simulate`` and ``hil``).

Separation is centre distance minus own radius minus obstacle radius; a collision is a step
where it is below zero. ``own_side`` is the side of the own ship on which the obstacle was at
its closest approach; ``encounter`` is the COLREG situation at the start of the run.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, TypedDict, cast

import numpy as np

from seadrone.firmware_bridge.vessel.frames import ground_velocity_from_body
from seadrone.firmware_bridge.vessel.settings import write_text_atomic
from seadrone.runtime.control.colreg import (
    GIVE_WAY_ROLES,
    STAND_ON_ROLES,
    ColregCheckConfig,
    ColregConfig,
)
from seadrone.runtime.control.guidance import DEFAULT_CRUISE_SPEED_M_S
from seadrone.runtime.control.route import goal_errors
from seadrone.runtime.control.situation import classify_encounter, cpa
from seadrone.runtime.control.solver_types import SolverLoadError
from seadrone.runtime.evaluation.colreg_eval import EvalConfig, evaluate_run
from seadrone.runtime.evaluation.hazard_truth import hazard_checks
from seadrone.runtime.evaluation.scenario import ObstacleSpec, Scenario
from seadrone.runtime.service.log import percentiles_ms


@dataclass
class History:
    """What the loop records, one row per control step (after the step)."""

    t_s: list[float] = field(default_factory=list)
    states: list[np.ndarray] = field(default_factory=list)
    thrusts_n: list[np.ndarray] = field(default_factory=list)
    solve_ms: list[float] = field(default_factory=list)
    statuses: list[str] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    cross_track_m: list[float] = field(default_factory=list)
    obstacles_xy: list[np.ndarray] = field(default_factory=list)  # (n_obs, 2) per row
    ipopt_fallbacks: list[bool] = field(default_factory=list)  # the fast backend failed

    def add(
        self,
        t_s: float,
        state: np.ndarray,
        thrust_n: np.ndarray,
        solve_ms: float,
        status: str,
        iterations: int,
        cross_track_m: float,
        obstacles_xy: np.ndarray,
        ipopt_fallback: bool = False,
    ) -> None:
        self.t_s.append(t_s)
        self.states.append(np.asarray(state, dtype=float).copy())
        self.thrusts_n.append(np.asarray(thrust_n, dtype=float).copy())
        self.solve_ms.append(float(solve_ms))
        self.statuses.append(status)
        self.iterations.append(int(iterations))
        self.cross_track_m.append(float(cross_track_m))
        self.obstacles_xy.append(np.asarray(obstacles_xy, dtype=float).reshape(-1, 2).copy())
        self.ipopt_fallbacks.append(bool(ipopt_fallback))


class FinalPose(TypedDict):
    x: float
    y: float
    yaw_deg: float  # ENU, [0, 360)


class SolveTimes(TypedDict):
    median: float
    p99: float
    max: float


class Smoothness(TypedDict):
    """How smoothly the boat moved (``smoothness``; docs/colreg.md "Smooth motion")."""

    thrust_total_variation_n: float  # sum over steps and both thrusters of |thrust change|
    thrust_at_limit_fraction: float  # steps with a thruster within 1 % of a limit / steps
    yaw_rate_reversals: int  # heading turning points swung >= REVERSAL_SWING_DEG, whole run
    yaw_rate_reversals_per_min: float  # ... per minute while manoeuvring (off the route)
    max_yaw_rate_reversals_per_manoeuvre: int  # most reversals in one excursion off the route
    manoeuvres: int  # excursions off the route (|cross-track| above the band)
    manoeuvring_s: float  # time spent off the route
    max_sway_m_s: float  # largest |v|


#: A yaw-rate reversal is a turning point of the heading (r changes sign) that the heading
#: swings away from by at least this on both sides: the "reversal" of ASTM E1049 (cycle
#: counting) with its range gate. 5° is the course change Woerner et al. (2019) count as no
#: change at all (``colreg_eval.EvalConfig.chi_md_deg``): a swing below it is a correction, not a
#: turn the other way. A dead band on r instead counted a 0.5° twitch at 3 °/s and missed a
#: 20° weave at 1.5 °/s.
REVERSAL_SWING_DEG = 5.0
#: Off the route (manoeuvring) while |cross-track| exceeds this.
MANOEUVRE_BAND_M = 2.0
#: A thruster is "at its limit" within this fraction of the limit.
LIMIT_FRACTION = 0.01


def smoothness(
    history: History,
    thrust_limits_n: tuple[float, float],
    swing_deg: float = REVERSAL_SWING_DEG,
    band_m: float = MANOEUVRE_BAND_M,
) -> Smoothness:
    """The smoothness figures of one run (thrust, yaw-rate reversals, sway)."""
    if not history.states:
        return Smoothness(
            thrust_total_variation_n=0.0,
            thrust_at_limit_fraction=0.0,
            yaw_rate_reversals=0,
            yaw_rate_reversals_per_min=0.0,
            max_yaw_rate_reversals_per_manoeuvre=0,
            manoeuvres=0,
            manoeuvring_s=0.0,
            max_sway_m_s=0.0,
        )
    states = np.array(history.states)
    thrust = np.array(history.thrusts_n)
    t = np.array(history.t_s)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.1
    tv = float(np.abs(np.diff(thrust, axis=0)).sum()) if len(thrust) > 1 else 0.0
    lo, hi = thrust_limits_n
    at_limit = (thrust <= lo * (1.0 - LIMIT_FRACTION)) | (thrust >= hi * (1.0 - LIMIT_FRACTION))
    limit_frac = float(np.mean(np.any(at_limit, axis=1)))
    flips = heading_reversals(np.degrees(np.unwrap(states[:, 2])), swing_deg)
    off = np.abs(np.array(history.cross_track_m)) > band_m
    # Excursions: runs of ``off``; the first and last step of each bound a manoeuvre.
    edges = np.flatnonzero(np.diff(np.concatenate([[0], off.astype(int), [0]])))
    windows = list(zip(edges[0::2], edges[1::2], strict=True))
    per = [int(flips[a:b].sum()) for a, b in windows]
    off_s = float(off.sum()) * dt
    flips_off = int(sum(per))
    return Smoothness(
        thrust_total_variation_n=round(tv, 1),
        thrust_at_limit_fraction=round(limit_frac, 4),
        yaw_rate_reversals=int(flips.sum()),
        yaw_rate_reversals_per_min=round(60.0 * flips_off / off_s, 2) if off_s > 0 else 0.0,
        max_yaw_rate_reversals_per_manoeuvre=max(per, default=0),
        manoeuvres=len(windows),
        manoeuvring_s=round(off_s, 1),
        max_sway_m_s=round(float(np.max(np.abs(states[:, 4]))), 3),
    )


def heading_reversals(heading_deg: np.ndarray, swing_deg: float) -> np.ndarray:
    """Where the heading (unwrapped, degrees) has a turning point that it swings away from by at
    least ``swing_deg`` on both sides (True at the turning point's step).

    The heading's first departure of ``swing_deg`` from its start sets the direction; from then
    on the extreme in that direction is tracked, and a retreat of ``swing_deg`` from it makes
    it a reversal and turns the direction round. A clean manoeuvre onto an offset track and
    back (turn away, straighten, turn back, straighten) has its turning points where the
    alterations end: one as it leaves the route, one as it comes back.
    """
    flips = np.zeros(len(heading_deg), dtype=bool)
    if len(heading_deg) == 0:
        return flips
    start = float(heading_deg[0])
    direction = 0  # +1 rising, -1 falling, 0 not yet moved
    ext, ext_k = start, 0
    for k, h in enumerate(heading_deg):
        h = float(h)
        if direction == 0:
            if abs(h - start) >= swing_deg:
                direction = 1 if h > start else -1
                ext, ext_k = h, k
        elif direction * (h - ext) > 0.0:
            ext, ext_k = h, k
        elif direction * (ext - h) >= swing_deg:
            flips[ext_k] = True
            direction = -direction
            ext, ext_k = h, k
    return flips


class ObstacleResult(TypedDict):
    index: int
    min_separation_m: float  # hull to hull
    cpa_time_s: float
    encounter: str  # head_on, crossing_give_way, crossing_stand_on, overtaking, overtaken, none
    own_side: str  # the own ship's side on which the obstacle passed: port or starboard
    colreg: dict[str, Any]  # the rule checks (docs/colreg.md)


class ResultJson(TypedDict, total=False):
    """The result JSON of ``simulate`` and ``hil`` (README "Result JSON"); ``total=False``
    because each mode adds its own keys (``solver``, ``baud``, ``latency_ms``, ...)."""

    scenario: str
    mode: str
    reached: bool
    time_to_goal_s: float | None
    final: FinalPose
    position_error_m: float
    heading_error_deg: float | None
    min_separation_m: float | None
    collisions: int
    obstacles: list[ObstacleResult]
    path_length_m: float
    max_cross_track_m: float
    solve_ms: SolveTimes
    solver_failures: int
    ipopt_fallbacks: int
    steps: int
    profile: str
    colreg_violations: int
    time_lost_s: float | None
    smoothness: Smoothness
    smoothness_traffic_free: Smoothness | None
    colreg_eval: dict[str, Any]
    hazards: dict[str, Any]  # evaluation/hazard_truth.py, when the scenario has a hazard map
    perception: dict[str, int]  # evaluation/perceived.py, when the scenario has a sensor
    stub_fence_breaches: int | None  # hil, lockstep: the stub's own breach count (AC_Fence)
    # simulate
    solver: str
    current_estimate_enu_m_s: list[float]
    current_estimate_error_m_s: float
    # hil (from the runtime's summary)
    baud: int
    latency_ms: SolveTimes | None
    deadline_misses: int | None
    deadline_s: float | None
    overruns: int | None
    runtime_exit_code: int | None


def result_json(
    scenario: Scenario,
    history: History,
    mode: str,
    reached: bool,
    time_to_goal_s: float | None,
    extra: dict[str, Any] | None = None,
    traffic_free: TrafficFreeTimes | None = None,
) -> ResultJson:
    """The result JSON of one run. ``traffic_free`` holds the traffic-free reference times of
    ``time_lost_s``; pass one object to every run of a batch that shares routes (without it,
    this run's traffic-free twin is simulated for this call alone)."""
    states = np.array(history.states) if history.states else np.array([scenario.start_state])
    final = states[-1]
    pos_err, head_err = goal_errors(scenario, final)
    own_r = scenario.profile.hull_radius_m
    obstacles_out: list[dict[str, Any]] = []
    collisions = 0
    overall_min: float | None = None
    colreg_eval: dict[str, Any] | None = None
    if scenario.obstacles and history.states:
        obs_xy = np.stack(history.obstacles_xy)  # (T, n_obs, 2)
        sep_all = np.zeros((len(states), len(scenario.obstacles)))
        for j, o in enumerate(scenario.obstacles):
            d = np.hypot(states[:, 0] - obs_xy[:, j, 0], states[:, 1] - obs_xy[:, j, 1])
            sep_all[:, j] = d - own_r - o.radius_m
        collisions = int(np.sum(np.any(sep_all < 0.0, axis=1)))
        start = np.array(scenario.start_state)
        # The encounter is judged with the own ship on its planned route at route speed,
        # not on its initial heading (a boat that starts at rest facing east but is about
        # to run north-east meets a vessel on that course).
        first = scenario.waypoints[0]
        route_yaw = math.atan2(first.y_m - start[1], first.x_m - start[0])
        encounters = [
            classify_encounter(
                (start[0], start[1]),
                route_yaw,
                _route_speed(scenario),
                (o.x_m, o.y_m),
                o.velocity_enu_m_s,
            )
            for o in scenario.obstacles
        ]
        # Towards which obstacles the own ship has to give way (a rule encounter at risk): a
        # stand-on obligation does not hold against one of those (the rules give no clear
        # answer when one vessel asks to keep course and another to keep out of its way).
        gives_way = [
            e in GIVE_WAY_ROLES and _route_risk(scenario, o)
            for e, o in zip(encounters, scenario.obstacles, strict=True)
        ]
        # When the own ship may first act alone for each stand-on vessel (Rule 17(a)(ii)):
        # acting for one ends the course keeping towards all (see ``colreg_checks``).
        k_cpas = [int(k) for k in np.argmin(sep_all, axis=0)]
        triggers = [
            _stand_on_trigger(scenario, history, states[: k + 1], obs_xy[: k + 1, j], o)
            if e in STAND_ON_ROLES and _route_risk(scenario, o)
            else None
            for j, (e, o, k) in enumerate(zip(encounters, scenario.obstacles, k_cpas, strict=True))
        ]
        for j, o in enumerate(scenario.obstacles):
            k = k_cpas[j]
            s = states[k]
            rel = math.atan2(obs_xy[k, j, 1] - s[1], obs_xy[k, j, 0] - s[0]) - s[2]
            side = "port" if math.remainder(rel, 2 * math.pi) > 0 else "starboard"
            encounter = encounters[j]
            obstacles_out.append(
                {
                    "index": j,
                    "min_separation_m": round(float(sep_all[k, j]), 3),
                    "cpa_time_s": round(float(history.t_s[k]), 2),
                    "encounter": encounter,
                    "own_side": side,
                    "colreg": colreg_checks(
                        scenario,
                        history,
                        states,
                        obs_xy[:, j],
                        j,
                        o,
                        encounter,
                        k,
                        side,
                        give_way_elsewhere=any(g for i, g in enumerate(gives_way) if i != j),
                        acting_from=min((t for t in triggers if t is not None), default=None),
                    ),
                }
            )
        overall_min = round(float(sep_all.min()), 3)
        colreg_eval = _independent_eval(scenario, history, states, obs_xy)
    xy = states[:, :2]
    path_len = float(
        np.sum(np.hypot(*np.diff(np.vstack([scenario.start_state[:2], xy]), axis=0).T))
    )
    failures = sum(1 for s in history.statuses if s != "solved")
    out: dict[str, Any] = {
        "scenario": scenario.name,
        "mode": mode,
        "reached": bool(reached),
        "time_to_goal_s": None if time_to_goal_s is None else round(time_to_goal_s, 2),
        "final": {
            "x": round(float(final[0]), 3),
            "y": round(float(final[1]), 3),
            "yaw_deg": round(math.degrees(final[2]) % 360.0, 2),
        },
        "position_error_m": round(pos_err, 3),
        "heading_error_deg": None if head_err is None else round(head_err, 2),
        "min_separation_m": overall_min,
        "collisions": collisions,
        "obstacles": obstacles_out,
        "path_length_m": round(path_len, 2),
        "max_cross_track_m": round(max((abs(c) for c in history.cross_track_m), default=0.0), 3),
        "solve_ms": percentiles_ms(history.solve_ms),
        "solver_failures": failures,
        "ipopt_fallbacks": int(sum(history.ipopt_fallbacks)),
        "steps": len(history.t_s),
        "profile": scenario.profile.name,
    }
    out["colreg_violations"] = sum(o["colreg"]["violations"] for o in obstacles_out)
    out["time_lost_s"] = _time_lost_s(scenario, mode, reached, time_to_goal_s, extra, traffic_free)
    out["smoothness"] = smoothness(history, scenario.profile.thrust_limits_n)
    if colreg_eval is not None:
        out["colreg_eval"] = colreg_eval
    hazards = hazard_checks(scenario, states if history.states else states[:0])
    if hazards is not None:
        out["hazards"] = hazards
    out["smoothness_traffic_free"] = _twin_smoothness(scenario, mode, extra, traffic_free)
    return cast(ResultJson, {**out, **(extra or {})})


# --- COLREG checks on a recorded run -------------------------------------------------------


def _route_frame(scenario: Scenario, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Route tangent yaw (rad) and cross-track (m, + left) at each state (nearest leg)."""
    pts = np.array(
        [scenario.start_state[:2]] + [(w.x_m, w.y_m) for w in scenario.waypoints], dtype=float
    )
    xy = states[:, :2]
    best_d = np.full(len(xy), np.inf)
    yaw = np.zeros(len(xy))
    cross = np.zeros(len(xy))
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        ab = b - a
        length = float(np.hypot(*ab))
        if length < 1e-9:
            continue
        tangent = ab / length
        t = np.clip((xy - a) @ tangent, 0.0, length)
        rel = xy - (a + t[:, None] * tangent)
        d = np.hypot(rel[:, 0], rel[:, 1])
        better = d < best_d
        best_d = np.where(better, d, best_d)
        yaw = np.where(better, math.atan2(tangent[1], tangent[0]), yaw)
        side = tangent[0] * (xy[:, 1] - a[1]) - tangent[1] * (xy[:, 0] - a[0])
        cross = np.where(better, side, cross)
    return yaw, cross


def colreg_checks(
    scenario: Scenario,
    history: History,
    states: np.ndarray,
    obs_xy: np.ndarray,
    index: int,
    obstacle: ObstacleSpec,
    encounter: str,
    k_cpa: int,
    own_side_at_cpa: str,
    config: ColregCheckConfig | None = None,
    give_way_elsewhere: bool = False,
    acting_from: int | None = None,
) -> dict[str, Any]:
    """The rule checks towards one obstacle; ``violations`` counts the failed ones.

    They apply when the encounter (judged at the start on the route) is a rule encounter and
    the route posed a risk (CPA clearance on the route below the risk safety distance):

    ==================  ==============================================================
    encounter           checks (until the CPA, the step of minimum separation)
    ==================  ==============================================================
    crossing_give_way   ``starboard_turn`` (the first apparent alteration is to
                        starboard), ``passed_astern`` (own ship abaft its beam at the CPA)
    head_on             ``starboard_turn``, ``passed_port_to_port`` (it passed down the
                        own port side)
    overtaking          ``kept_clear`` (separation never below the declared minimum)
    crossing_stand_on   ``stand_on_kept`` (course and speed kept until the action
                        trigger of ``ColregConfig``), ``no_port_turn_for_port_vessel``
                        (no alteration to port while it was on the own port side)
    overtaken           ``stand_on_kept``
    ==================  ==============================================================

    ``stand_on_kept`` is left out (``"conflict": true``) when ``give_way_elsewhere``: the own
    ship must give way to another vessel of the run at the same time. Course and speed are
    kept until the step ``acting_from`` at the latest when it is given: the first step at
    which the own ship may act alone for *any* stand-on vessel of the run (Rule 17(a)(ii),
    (b)). An action for one of several vessels changes the course towards all of them; Rule
    17 then asks nothing clear of the others (Rule 2(b)), and a course change before every
    vessel's trigger is still a failure.
    """
    cfg = config or ColregCheckConfig()
    plan_cfg = cfg.planner
    own_r = scenario.profile.hull_radius_m
    speed = _route_speed(scenario)
    risk = _route_risk(scenario, obstacle, plan_cfg)
    out: dict[str, Any] = {"applies": bool(risk and encounter != "none"), "checks": {}}
    if give_way_elsewhere:
        out["conflict"] = True
    if not out["applies"]:
        out["violations"] = 0
        return out
    route_yaw, _ = _route_frame(scenario, states[: k_cpa + 1])
    before = states[: k_cpa + 1]
    alteration_deg = np.degrees(
        np.remainder(before[:, 2] - route_yaw + math.pi, 2 * math.pi) - math.pi
    )
    checks: dict[str, bool] = {}

    def starboard_turn() -> bool:
        apparent = np.flatnonzero(np.abs(alteration_deg) >= cfg.apparent_alteration_deg)
        return bool(len(apparent) and alteration_deg[apparent[0]] < 0.0)

    # The stand-on checks end where the stand-on obligation does: at the CPA, or once the
    # vessel is past and clear (Rule 13(d)'s "finally past and clear": there is no risk of
    # collision left, hence no crossing or overtaking situation), whichever comes first.
    clear = _past_and_clear(scenario, history, before, obs_xy, obstacle, cfg)
    held = len(before) if clear is None else clear + 1

    def stand_on_kept() -> bool:
        # From the trigger on, the stand-on vessel may (must) act alone.
        own = _stand_on_trigger(scenario, history, before, obs_xy, obstacle, cfg)
        end = min(t for t in (own, acting_from, held) if t is not None)
        kept = before[:end]
        course_ok = np.all(np.abs(alteration_deg[:end]) <= cfg.course_tolerance_deg)
        speed_ok = np.all(kept[:, 3] >= cfg.speed_keep_ratio * speed)
        return bool(course_ok and speed_ok)

    def no_port_turn() -> bool:
        own, other = before[:held], obs_xy[:held]
        rel = np.arctan2(other[:, 1] - own[:, 1], other[:, 0] - own[:, 0])
        on_port = np.remainder(rel - own[:, 2], 2 * math.pi) < math.pi
        return bool(not np.any(on_port & (alteration_deg[:held] > cfg.port_turn_tolerance_deg)))

    if encounter == "crossing_give_way":
        checks["starboard_turn"] = starboard_turn()
        o_v = np.array(obstacle.velocity_at(history.t_s[k_cpa]))
        checks["passed_astern"] = bool((states[k_cpa, :2] - obs_xy[k_cpa]) @ o_v < 0.0)
    elif encounter == "head_on":
        checks["starboard_turn"] = starboard_turn()
        checks["passed_port_to_port"] = own_side_at_cpa == "port"
    elif encounter == "overtaking":
        sep = np.hypot(*(states[:, :2] - obs_xy).T) - own_r - obstacle.radius_m
        checks["kept_clear"] = bool(sep.min() >= scenario.min_separation_m)
    elif encounter == "crossing_stand_on":
        if not give_way_elsewhere:
            checks["stand_on_kept"] = stand_on_kept()
        checks["no_port_turn_for_port_vessel"] = no_port_turn()
    elif encounter == "overtaken" and not give_way_elsewhere:
        checks["stand_on_kept"] = stand_on_kept()
    out["checks"] = checks
    out["violations"] = sum(1 for ok in checks.values() if not ok)
    return out


def _independent_eval(
    scenario: Scenario, history: History, states: np.ndarray, obs_xy: np.ndarray
) -> dict[str, Any]:
    """Woerner et al.'s scores (``colreg_eval.py``) of every moving obstacle of the run."""
    t = np.array(history.t_s)
    own_v = np.array([ground_velocity_from_body(s[3], s[4], s[2]) for s in states])
    targets = []
    for j, o in enumerate(scenario.obstacles):
        v = np.array([o.velocity_at(tk) for tk in history.t_s], dtype=float)
        targets.append((obs_xy[:, j], v, scenario.profile.hull_radius_m + o.radius_m))
    moving = [j for j, o in enumerate(scenario.obstacles) if o.speed_m_s > 0.0]
    out = evaluate_run(t, states[:, :2], own_v, [targets[j] for j in moving], EvalConfig())
    for e in out["encounters"]:
        e["index"] = moving[e["index"]]
    return out


def _cpa_per_step(
    history: History, states: np.ndarray, obs_xy: np.ndarray, obstacle: ObstacleSpec
) -> Iterator[tuple[float, float]]:
    """(CPA distance, TCPA) towards ``obstacle`` at each recorded step, from the own ship's
    velocity then (body velocity turned to ENU) and the obstacle's."""
    for i, s in enumerate(states):
        v_own = ground_velocity_from_body(s[3], s[4], s[2])
        yield cpa(s[:2], v_own, obs_xy[i], obstacle.velocity_at(history.t_s[i]))


def _past_and_clear(
    scenario: Scenario,
    history: History,
    states: np.ndarray,
    obs_xy: np.ndarray,
    obstacle: ObstacleSpec,
    config: ColregCheckConfig | None = None,
) -> int | None:
    """First step at which ``obstacle`` is past and clear as the planner's assessor judges it
    (range opening, clearance above ``release_distance_m``); None if it never is."""
    release_m = (config or ColregCheckConfig()).planner.assessor.release_distance_m
    own_r = scenario.profile.hull_radius_m
    for i, (_, t_cpa) in enumerate(_cpa_per_step(history, states, obs_xy, obstacle)):
        gap = math.hypot(*(obs_xy[i] - states[i, :2])) - own_r - obstacle.radius_m
        if t_cpa <= 0.0 and gap > release_m:
            return i
    return None


def _stand_on_trigger(
    scenario: Scenario,
    history: History,
    states: np.ndarray,
    obs_xy: np.ndarray,
    obstacle: ObstacleSpec,
    config: ColregCheckConfig | None = None,
) -> int | None:
    """First step at which a stand-on own ship may act alone for ``obstacle`` (the planner's
    trigger: CPA clearance below the action clearance within the action time); None if it
    never may."""
    plan_cfg = (config or ColregCheckConfig()).planner
    own_r = scenario.profile.hull_radius_m
    action_clr = max(
        plan_cfg.stand_on_action_clearance_m,
        scenario.min_separation_m + plan_cfg.stand_on_margin_m,
    )
    for i, (d_cpa, t_cpa) in enumerate(_cpa_per_step(history, states, obs_xy, obstacle)):
        if (
            d_cpa - own_r - obstacle.radius_m < action_clr
            and t_cpa <= plan_cfg.stand_on_action_time_s
        ):
            return i
    return None


def _route_risk(
    scenario: Scenario, obstacle: ObstacleSpec, config: ColregConfig | None = None
) -> bool:
    """The route posed a risk: own ship on its first leg at route speed vs the obstacle's
    initial velocity, CPA clearance below the risk safety distance (any time)."""
    cfg = config or ColregConfig()
    start = np.array(scenario.start_state)
    first = scenario.waypoints[0]
    yaw = math.atan2(first.y_m - start[1], first.x_m - start[0])
    v_route = _route_speed(scenario) * np.array([math.cos(yaw), math.sin(yaw)])
    cpa_m, _ = cpa(start[:2], v_route, (obstacle.x_m, obstacle.y_m), obstacle.velocity_enu_m_s)
    clearance = cpa_m - scenario.profile.hull_radius_m - obstacle.radius_m
    return bool(clearance < cfg.assessor.risk.safety_distance_m)


# --- time lost against the same route without traffic -------------------------------------


#: Runs a scenario with a solver backend and returns its result JSON (``simulate``'s).
TwinRunner = Callable[[Scenario, str], ResultJson]


class TrafficFreeTimes:
    """Memo of traffic-free runs: route (everything of a scenario but its traffic) and solver
    backend -> time to goal (None: the twin missed its goal).

    A run is a pure function of those, so the memo never changes a result; it only spares
    re-running the twin of a route. The caller owns it and decides what it spans: one
    ``simulate`` call by default, a whole suite or Monte-Carlo batch when it is passed to
    every run (it is picklable: the Monte-Carlo fills one and ships it to its workers).
    """

    def __init__(self, run_twin: TwinRunner, max_entries: int = 64) -> None:
        self.run_twin = run_twin
        self.max_entries = max_entries
        self._times: dict[str, float | None] = {}
        self._smooth: dict[str, Smoothness | None] = {}

    def __len__(self) -> int:
        return len(self._times)

    def time_to_goal_s(self, scenario: Scenario, backend: str) -> float | None:
        key = _twin_key(scenario, backend)
        if key not in self._times:
            self.store(scenario, backend, self.run_twin(traffic_free_twin(scenario), backend))
        return self._times[key]

    def smoothness(self, scenario: Scenario, backend: str) -> Smoothness | None:
        """The twin's smoothness figures (run it if it has not been yet)."""
        self.time_to_goal_s(scenario, backend)
        return self._smooth.get(_twin_key(scenario, backend))

    def store(self, scenario: Scenario, backend: str, twin_result: ResultJson) -> None:
        """Record the result JSON of ``scenario``'s traffic-free twin (run by the caller)."""
        if len(self._times) >= self.max_entries:
            first = next(iter(self._times))
            self._times.pop(first)
            self._smooth.pop(first, None)
        reached = twin_result["reached"]
        key = _twin_key(scenario, backend)
        self._times[key] = twin_result["time_to_goal_s"] if reached else None
        self._smooth[key] = twin_result.get("smoothness")


def traffic_free_twin(scenario: Scenario) -> Scenario:
    """The scenario's route without its traffic (what ``time_lost_s`` is measured against)."""
    return replace(scenario, obstacles=(), name="", description="", perception=None)


def _twin_key(scenario: Scenario, backend: str) -> str:
    # The source (a file name, a Monte-Carlo index) does not change a run either: left out so
    # that runs of the same route share their twin.
    return f"{backend}|{replace(traffic_free_twin(scenario), source='')!r}"


def _time_lost_s(
    scenario: Scenario,
    mode: str,
    reached: bool,
    time_to_goal_s: float | None,
    extra: dict[str, Any] | None,
    traffic_free: TrafficFreeTimes | None,
) -> float | None:
    """Time to goal minus that of the same route without traffic (0 without traffic; None
    when either run missed the goal, for other modes than simulate/hil, or without a solver
    library)."""
    if not scenario.obstacles:
        return 0.0 if reached else None
    if mode not in ("simulate", "hil") or not reached or time_to_goal_s is None:
        return None
    if traffic_free is None:
        return None
    backend = str((extra or {}).get("solver", "ipopt"))
    try:
        free_s = traffic_free.time_to_goal_s(scenario, backend)
    except SolverLoadError:
        return None
    return None if free_s is None else round(time_to_goal_s - free_s, 2)


def _twin_smoothness(
    scenario: Scenario,
    mode: str,
    extra: dict[str, Any] | None,
    traffic_free: TrafficFreeTimes | None,
) -> Smoothness | None:
    """The traffic-free twin's smoothness (None without traffic, a memo or a solver)."""
    if not scenario.obstacles or traffic_free is None or mode not in ("simulate", "hil"):
        return None
    backend = str((extra or {}).get("solver", "ipopt"))
    try:
        return traffic_free.smoothness(scenario, backend)
    except SolverLoadError:
        return None


def _route_speed(scenario: Scenario) -> float:
    speed = scenario.waypoints[0].speed_m_s
    return speed if speed is not None else DEFAULT_CRUISE_SPEED_M_S


def write_csv_atomic(path: str | Path, history: History) -> None:
    lines = [
        "t_s,x_m,y_m,yaw_deg,u_m_s,v_m_s,r_deg_s,thrust_port_n,thrust_starboard_n,"
        "solve_ms,status,iterations,cross_track_m\n"
    ]
    for i, t in enumerate(history.t_s):
        s, u = history.states[i], history.thrusts_n[i]
        lines.append(
            f"{t:.2f},{s[0]:.4f},{s[1]:.4f},{math.degrees(s[2]):.3f},{s[3]:.4f},"
            f"{s[4]:.4f},{math.degrees(s[5]):.4f},{u[0]:.2f},{u[1]:.2f},"
            f"{history.solve_ms[i]:.3f},{history.statuses[i]},"
            f"{history.iterations[i]},{history.cross_track_m[i]:.4f}\n"
        )
    write_text_atomic(path, "".join(lines))
