"""Monte-Carlo of random COLREG encounters: ``seadrone montecarlo --count N --seed S --json OUT``.

Each encounter is one to three vessels on collision (or near-collision) courses with the own
ship's route, drawn with ``numpy.random.default_rng(seed)``; every one is run closed loop with
``simulate`` and scored with the result JSON's metrics (separation, collisions, the ``colreg``
checks, ``time_lost_s``). The same seed gives the same encounters and, with the deterministic
``sqp`` backend, the same results, whatever the number of worker processes.

Geometry (own ship: start (0, 0), route due north to (0, ``route_length_m``) at a speed drawn
from ``own_speeds_m_s``; ENU angles, "relative yaw" = vessel's direction of motion minus own)::

    type                 speed (m/s)           relative yaw (deg)    placed so that
    -------------------  --------------------  --------------------  ------------------------------
    head_on              other_speed_m_s       180 ± 8               it meets the own ship at a
    crossing_give_way    other_speed_m_s       +100 ... +170         point of the route at
                                               (from starboard)      ``meet_along_m``, missing by
    crossing_stand_on    other_speed_m_s       -170 ... -100         up to ``miss_m`` sideways
                                               (from port)
    overtaking           own x overtaking_     ± 10                  (a slower vessel ahead, met
                         speed_ratio                                 the same way)
    overtaken            own + overtaken_      ± 5                   (a faster vessel from astern)
                         extra_speed_m_s

A drawn vessel is kept only if ``situation.classify_encounter`` (own ship on its route at route
speed) agrees with its type, it starts at least ``min_start_range_m`` away, and its CPA with
the route is a risk; otherwise it is drawn again. Vessels move at constant velocity: the
stand-on cases are the ones where the other vessel does *not* give way.
"""

from __future__ import annotations

import math
import multiprocessing
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from seadrone.firmware_bridge.vessel.profile import load_profile
from seadrone.runtime.control.route import Pose, Waypoint
from seadrone.runtime.control.situation import classify_encounter, cpa
from seadrone.runtime.evaluation.scenario import ObstacleSpec, Scenario
from seadrone.runtime.evaluation.simulate import (
    simulate,  # the solver library is opened in the worker
)

ENCOUNTER_TYPES = ("head_on", "crossing_give_way", "crossing_stand_on", "overtaking", "overtaken")
_REDRAWS = 200  # a vessel that does not fit after this many tries is a bug in the ranges


@dataclass(frozen=True)
class MonteCarloConfig:
    """Ranges of the random encounters (see the module docstring's table).

    own_speeds_m_s: own route speeds drawn from (a few values, so that the traffic-free twin
        of each route is run once per process and cached).
    route_length_m: length of the own route (due north).
    vessels_per_encounter: (min, max) number of vessels.
    meet_along_m: (min, max) distance along the route of the meeting point.
    miss_m: largest sideways miss at the meeting point (0 = dead on).
    other_speed_m_s: (min, max) speed of head-on and crossing vessels.
    overtaking_speed_ratio: (min, max) speed of a vessel we overtake, as a fraction of ours.
    overtaken_extra_speed_m_s: (min, max) by how much an overtaking vessel is faster.
    radius_m: (min, max) vessel radius.
    min_start_range_m: no vessel starts nearer than this (centre to centre).
    min_separation_m: the declared safety distance of every encounter.
    margin_s: simulated time after the route's nominal duration.
    vessel: own profile.
    """

    own_speeds_m_s: tuple[float, ...] = (1.5, 1.8, 2.0)
    route_length_m: float = 200.0
    vessels_per_encounter: tuple[int, int] = (1, 3)
    meet_along_m: tuple[float, float] = (70.0, 130.0)
    miss_m: float = 10.0
    other_speed_m_s: tuple[float, float] = (0.5, 3.0)
    overtaking_speed_ratio: tuple[float, float] = (0.2, 0.5)
    overtaken_extra_speed_m_s: tuple[float, float] = (0.8, 1.5)
    radius_m: tuple[float, float] = (1.5, 4.0)
    min_start_range_m: float = 40.0
    min_separation_m: float = 5.0
    margin_s: float = 110.0
    vessel: str = "wamv"


@dataclass(frozen=True)
class VesselDraw:
    """One drawn vessel (ENU, at t = 0)."""

    kind: str
    x_m: float
    y_m: float
    speed_m_s: float
    yaw_deg: float
    radius_m: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "type": self.kind,
            "x": round(self.x_m, 3),
            "y": round(self.y_m, 3),
            "speed": round(self.speed_m_s, 3),
            "course_deg": round((90.0 - self.yaw_deg) % 360.0, 2),
            "radius": round(self.radius_m, 3),
        }


@dataclass(frozen=True)
class Encounter:
    index: int
    own_speed_m_s: float
    vessels: tuple[VesselDraw, ...]


@dataclass
class MonteCarloRun:
    encounters: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(rng.uniform(bounds[0], bounds[1]))


def draw_vessel(
    rng: np.random.Generator, kind: str, own_speed_m_s: float, cfg: MonteCarloConfig
) -> VesselDraw:
    """One vessel of ``kind`` that meets the own route (see the module docstring)."""
    own_yaw = math.pi / 2
    for _ in range(_REDRAWS):
        if kind == "head_on":
            rel_deg, speed = 180.0 + rng.uniform(-8.0, 8.0), _uniform(rng, cfg.other_speed_m_s)
        elif kind == "crossing_give_way":
            rel_deg, speed = rng.uniform(100.0, 170.0), _uniform(rng, cfg.other_speed_m_s)
        elif kind == "crossing_stand_on":
            rel_deg, speed = -rng.uniform(100.0, 170.0), _uniform(rng, cfg.other_speed_m_s)
        elif kind == "overtaking":
            rel_deg = rng.uniform(-10.0, 10.0)
            speed = own_speed_m_s * _uniform(rng, cfg.overtaking_speed_ratio)
        elif kind == "overtaken":
            rel_deg = rng.uniform(-5.0, 5.0)
            speed = own_speed_m_s + _uniform(rng, cfg.overtaken_extra_speed_m_s)
        else:
            raise ValueError(f"kind: unknown encounter type {kind!r}")
        yaw = own_yaw + math.radians(float(rel_deg))
        along = _uniform(rng, cfg.meet_along_m)
        t_meet = along / own_speed_m_s
        miss = float(rng.uniform(-cfg.miss_m, cfg.miss_m))
        meet = np.array([miss, along])
        v = speed * np.array([math.cos(yaw), math.sin(yaw)])
        p0 = meet - v * t_meet
        radius = _uniform(rng, cfg.radius_m)
        if float(np.hypot(*p0)) < cfg.min_start_range_m:
            continue
        if classify_encounter((0.0, 0.0), own_yaw, own_speed_m_s, p0, v) != kind:
            continue
        own_v = (0.0, own_speed_m_s)
        cpa_m, _ = cpa((0.0, 0.0), own_v, p0, v)
        if cpa_m - radius - 2.5 >= 20.0:
            continue  # no risk of collision: not an encounter worth the run
        return VesselDraw(kind, float(p0[0]), float(p0[1]), speed, math.degrees(yaw), radius)
    raise RuntimeError(f"could not draw a {kind} vessel in {_REDRAWS} tries")


def draw_encounters(count: int, seed: int, cfg: MonteCarloConfig) -> list[Encounter]:
    """``count`` encounters from ``default_rng(seed)``: the same seed, the same encounters."""
    rng = np.random.default_rng(seed)
    out = []
    lo, hi = cfg.vessels_per_encounter
    for i in range(count):
        own = float(cfg.own_speeds_m_s[int(rng.integers(len(cfg.own_speeds_m_s)))])
        n = int(rng.integers(lo, hi + 1))
        kinds = [ENCOUNTER_TYPES[int(k)] for k in rng.integers(len(ENCOUNTER_TYPES), size=n)]
        out.append(Encounter(i, own, tuple(draw_vessel(rng, k, own, cfg) for k in kinds)))
    return out


def encounter_scenario(enc: Encounter, seed: int, cfg: MonteCarloConfig) -> Scenario:
    profile = load_profile(cfg.vessel)
    length = cfg.route_length_m
    return Scenario(
        name=f"montecarlo-{seed}-{enc.index}",
        source=f"montecarlo(seed={seed}, index={enc.index})",
        profile=profile,
        duration_s=length / enc.own_speed_m_s + cfg.margin_s,
        start_state=(0.0, 0.0, math.pi / 2, enc.own_speed_m_s, 0.0, 0.0),
        goal=Pose(0.0, length, None),
        waypoints=(Waypoint(0.0, length, enc.own_speed_m_s),),
        obstacles=tuple(
            ObstacleSpec(v.x_m, v.y_m, v.radius_m, v.speed_m_s, math.radians(v.yaw_deg), v.kind)
            for v in enc.vessels
        ),
        current_enu_m_s=(0.0, 0.0),
        min_separation_m=cfg.min_separation_m,
        position_tolerance_m=0.5,
        heading_tolerance_deg=5.0,
    )


def run_encounter(job: tuple[Encounter, int, MonteCarloConfig, str]) -> dict[str, Any]:
    """Simulate one encounter and keep what the summary needs (a worker's task)."""

    enc, seed, cfg, backend = job
    t0 = time.perf_counter()
    r = simulate(encounter_scenario(enc, seed, cfg), backend=backend).result
    checks = [o["colreg"] for o in r["obstacles"]]
    return {
        "index": enc.index,
        "own_speed_m_s": enc.own_speed_m_s,
        "vessels": [v.as_dict() for v in enc.vessels],
        "reached": r["reached"],
        "time_to_goal_s": r["time_to_goal_s"],
        "min_separation_m": r["min_separation_m"],
        "collisions": r["collisions"],
        "colreg_checks": sum(len(c["checks"]) for c in checks),
        "colreg_violations": sum(c["violations"] for c in checks),
        "failed_checks": sorted(
            f"{o['encounter']}:{name}"
            for o in r["obstacles"]
            for name, ok in o["colreg"]["checks"].items()
            if not ok
        ),
        "time_lost_s": r["time_lost_s"],
        "solver_failures": r["solver_failures"],
        "wall_s": round(time.perf_counter() - t0, 3),
    }


def summarise(rows: list[dict[str, Any]], wall_s: float, jobs: int) -> dict[str, Any]:
    seps = np.array([r["min_separation_m"] for r in rows if r["min_separation_m"] is not None])
    lost = np.array([r["time_lost_s"] for r in rows if r["time_lost_s"] is not None])
    checks = sum(r["colreg_checks"] for r in rows)
    violations = sum(r["colreg_violations"] for r in rows)

    def stats(a: np.ndarray, keys: tuple[str, ...]) -> dict[str, float | None]:
        if not len(a):
            return {k: None for k in keys}
        pick = {"min": 0.0, "p5": 5.0, "median": 50.0, "p95": 95.0, "max": 100.0}
        return {k: round(float(np.percentile(a, pick[k])), 3) for k in keys}

    failed: dict[str, int] = {}
    for r in rows:
        for name in r["failed_checks"]:
            failed[name] = failed.get(name, 0) + 1
    n = len(rows)
    return {
        "encounters": n,
        "vessels": sum(len(r["vessels"]) for r in rows),
        "min_separation_m": stats(seps, ("min", "p5", "median")),
        "collisions": sum(r["collisions"] for r in rows),
        "encounters_with_collision": sum(1 for r in rows if r["collisions"]),
        "reached": sum(1 for r in rows if r["reached"]),
        "colreg_checks": checks,
        "colreg_violations": violations,
        "colreg_violation_rate": round(violations / checks, 4) if checks else 0.0,
        "encounters_with_violation": sum(1 for r in rows if r["colreg_violations"]),
        "failed_checks": dict(sorted(failed.items())),
        "time_lost_s": stats(lost, ("min", "median", "p95", "max")),
        "solver_failures": sum(r["solver_failures"] for r in rows),
        "wall_s": round(wall_s, 2),
        "jobs": jobs,
        # Wall time of one encounter in its worker (twins of the route included, once per
        # route and process), and the throughput of the whole run.
        "encounter_wall_s": stats(np.array([r["wall_s"] for r in rows]), ("median", "max")),
        "seconds_per_encounter": round(wall_s / n, 3) if n else None,
    }


def run_montecarlo(
    count: int,
    seed: int,
    config: MonteCarloConfig | None = None,
    jobs: int = 1,
    backend: str = "sqp",
) -> MonteCarloRun:
    """Draw and run ``count`` encounters on ``jobs`` worker processes (1 = in this process)."""
    cfg = config or MonteCarloConfig()
    tasks = [(e, seed, cfg, backend) for e in draw_encounters(count, seed, cfg)]
    t0 = time.perf_counter()
    if jobs <= 1 or len(tasks) <= 1:
        rows = [run_encounter(t) for t in tasks]
    else:
        # fork keeps the parent's imports; each worker opens its own solver library.
        with multiprocessing.get_context("fork").Pool(jobs) as pool:
            rows = pool.map(run_encounter, tasks, chunksize=1)
    rows.sort(key=lambda r: r["index"])
    return MonteCarloRun(rows, summarise(rows, time.perf_counter() - t0, max(1, jobs)))


# --- command line (wired into ``seadrone`` by seadrone/cli.py) ------------------------------
