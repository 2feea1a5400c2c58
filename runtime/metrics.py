"""Closed-loop history -> the result JSON of the README (shared by ``simulate`` and ``hil``).

Separation is centre distance minus own radius minus obstacle radius; a collision is a step
where it is below zero. ``own_side`` is the side of the own ship on which the obstacle was at
its closest approach; ``encounter`` is the COLREG situation at the start of the run.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .colreg import GIVE_WAY_ROLES, ColregCheckConfig, ColregConfig
from .guidance import DEFAULT_CRUISE_SPEED_M_S
from .scenario import ObstacleSpec, Scenario
from .situation import classify_encounter, cpa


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


def wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def percentiles_ms(values: list[float]) -> dict[str, float]:
    if not values:
        return {"median": 0.0, "p99": 0.0, "max": 0.0}
    a = np.asarray(values)
    return {
        "median": round(float(np.median(a)), 3),
        "p99": round(float(np.percentile(a, 99)), 3),
        "max": round(float(a.max()), 3),
    }


def goal_errors(scenario: Scenario, state: np.ndarray) -> tuple[float, float | None]:
    pos = math.hypot(state[0] - scenario.goal.x_m, state[1] - scenario.goal.y_m)
    if scenario.goal.yaw_rad is None:
        return pos, None
    return pos, abs(wrap_deg(math.degrees(state[2] - scenario.goal.yaw_rad)))


def within_goal(scenario: Scenario, state: np.ndarray) -> bool:
    pos, head = goal_errors(scenario, state)
    return pos <= scenario.position_tolerance_m and (
        head is None or head <= scenario.heading_tolerance_deg
    )


def result_json(
    scenario: Scenario,
    history: History,
    mode: str,
    reached: bool,
    time_to_goal_s: float | None,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    states = np.array(history.states) if history.states else np.array([scenario.start_state])
    final = states[-1]
    pos_err, head_err = goal_errors(scenario, final)
    own_r = scenario.profile.hull_radius_m
    obstacles_out: list[dict[str, Any]] = []
    collisions = 0
    overall_min: float | None = None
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
        for j, o in enumerate(scenario.obstacles):
            k = int(np.argmin(sep_all[:, j]))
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
                    ),
                }
            )
        overall_min = round(float(sep_all.min()), 3)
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
    out["time_lost_s"] = _time_lost_s(scenario, mode, reached, time_to_goal_s, extra)
    if extra:
        out.update(extra)
    return out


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
    ship must give way to another vessel of the run at the same time.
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

    def stand_on_kept() -> bool:
        action_clr = max(
            plan_cfg.stand_on_action_clearance_m,
            scenario.min_separation_m + plan_cfg.stand_on_margin_m,
        )
        end = len(before)
        for i, s in enumerate(before):
            c, si = math.cos(s[2]), math.sin(s[2])
            v_own = (c * s[3] - si * s[4], si * s[3] + c * s[4])
            v_obs = obstacle.velocity_at(history.t_s[i])
            d_cpa, t_cpa = cpa(s[:2], v_own, obs_xy[i], v_obs)
            if (
                d_cpa - own_r - obstacle.radius_m < action_clr
                and t_cpa <= plan_cfg.stand_on_action_time_s
            ):
                end = i  # from here the stand-on vessel may (must) act alone
                break
        kept = before[:end]
        course_ok = np.all(np.abs(alteration_deg[:end]) <= cfg.course_tolerance_deg)
        speed_ok = np.all(kept[:, 3] >= cfg.speed_keep_ratio * speed)
        return bool(course_ok and speed_ok)

    def no_port_turn() -> bool:
        rel = np.arctan2(
            obs_xy[: k_cpa + 1, 1] - before[:, 1], obs_xy[: k_cpa + 1, 0] - before[:, 0]
        )
        on_port = np.remainder(rel - before[:, 2], 2 * math.pi) < math.pi
        return bool(not np.any(on_port & (alteration_deg > cfg.port_turn_tolerance_deg)))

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


class TrafficFreeTimes:
    """Memo of traffic-free runs: route (everything of a scenario but its traffic) and solver
    backend -> time to goal. A run is a pure function of those, so the memo never changes a
    result; it only spares re-running the twin of a route within one process (the
    Monte-Carlo runs many encounters on one route)."""

    def __init__(self, max_entries: int = 64) -> None:
        self.max_entries = max_entries
        self._times: dict[str, float | None] = {}

    def time_to_goal_s(self, scenario: Scenario, backend: str) -> float | None:
        from dataclasses import replace

        twin = replace(scenario, obstacles=(), name="", description="", source="")
        key = f"{backend}|{twin!r}"
        if key not in self._times:
            # Imported here: simulate imports this module.
            from .simulate import simulate

            run = simulate(replace(twin, source=scenario.source), backend=backend)
            if len(self._times) >= self.max_entries:
                self._times.pop(next(iter(self._times)))
            self._times[key] = run.result["time_to_goal_s"] if run.result["reached"] else None
        return self._times[key]


TRAFFIC_FREE_TIMES = TrafficFreeTimes()  # the one process-wide memo (see the class)


def _time_lost_s(
    scenario: Scenario,
    mode: str,
    reached: bool,
    time_to_goal_s: float | None,
    extra: dict[str, Any] | None,
) -> float | None:
    """Time to goal minus that of the same route without traffic (0 without traffic; None
    when either run missed the goal, for other modes than simulate/hil, or without a solver
    library)."""
    if not scenario.obstacles:
        return 0.0 if reached else None
    if mode not in ("simulate", "hil") or not reached or time_to_goal_s is None:
        return None
    backend = str((extra or {}).get("solver", "ipopt"))
    from .solver_types import SolverLoadError

    try:
        free_s = TRAFFIC_FREE_TIMES.time_to_goal_s(scenario, backend)
    except SolverLoadError:
        return None
    return None if free_s is None else round(time_to_goal_s - free_s, 2)


def _route_speed(scenario: Scenario) -> float:
    speed = scenario.waypoints[0].speed_m_s
    return speed if speed is not None else DEFAULT_CRUISE_SPEED_M_S


def write_json_atomic(path: str | Path, data: dict[str, Any]) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=2)
            f.write("\n")
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_csv_atomic(path: str | Path, history: History) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(
                "t_s,x_m,y_m,yaw_deg,u_m_s,v_m_s,r_deg_s,thrust_port_n,thrust_starboard_n,"
                "solve_ms,status,iterations,cross_track_m\n"
            )
            for i, t in enumerate(history.t_s):
                s, u = history.states[i], history.thrusts_n[i]
                f.write(
                    f"{t:.2f},{s[0]:.4f},{s[1]:.4f},{math.degrees(s[2]):.3f},{s[3]:.4f},"
                    f"{s[4]:.4f},{math.degrees(s[5]):.4f},{u[0]:.2f},{u[1]:.2f},"
                    f"{history.solve_ms[i]:.3f},{history.statuses[i]},"
                    f"{history.iterations[i]},{history.cross_track_m[i]:.4f}\n"
                )
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
