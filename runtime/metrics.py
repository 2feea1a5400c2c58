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

from .guidance import DEFAULT_CRUISE_SPEED_M_S
from .scenario import Scenario
from .situation import classify_encounter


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
    obstacles_out = []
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
        for j, o in enumerate(scenario.obstacles):
            k = int(np.argmin(sep_all[:, j]))
            s = states[k]
            rel = math.atan2(obs_xy[k, j, 1] - s[1], obs_xy[k, j, 0] - s[0]) - s[2]
            side = "port" if math.remainder(rel, 2 * math.pi) > 0 else "starboard"
            encounter = classify_encounter(
                (start[0], start[1]),
                route_yaw,
                _route_speed(scenario),
                (o.x_m, o.y_m),
                o.velocity_enu_m_s,
            )
            obstacles_out.append(
                {
                    "index": j,
                    "min_separation_m": round(float(sep_all[k, j]), 3),
                    "cpa_time_s": round(float(history.t_s[k]), 2),
                    "encounter": encounter,
                    "own_side": side,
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
    if extra:
        out.update(extra)
    return out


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
