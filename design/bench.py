"""``seadrone bench``: per-step solve time of the seed's approach against the generated solver.

One closed-loop run of a scenario, driven by the generated solver (warm-started, through
cffi). At every step the *same* problem (same parameters) is also solved

* the way the seed did it (``seed_style``): CasADi's Ipopt interpreted from Python, started
  from zeros, no warm start;
* the way a competent CasADi user would without code generation (``interpreted_warm``):
  CasADi's Ipopt interpreted, with the same Ipopt options and the same warm start (the shifted
  primal and dual guess, cold options on a cold call) the generated solver was given, so the
  difference between it and ``generated`` is what code generation itself buys.

All are timed around the whole call a controller would make. Where acados is importable
(``acados_template``; on x86-64 the PyPI package ``comma-deps-acados``) its stack is
reported beside ours; without it the bench says so in one line and skips it. Results are a
benchmark, not a test.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from dataclasses import dataclass
from dataclasses import replace as dc_replace
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from shapely.geometry import box

from seadrone.design.bench_acados import AcadosRti, acados_solver_for, acados_status
from seadrone.design.codegen import build_solver
from seadrone.design.ocp import load_config
from seadrone.firmware_bridge.vessel.plant import Plant
from seadrone.firmware_bridge.vessel.settings import write_json_atomic
from seadrone.runtime.control.controller import Controller
from seadrone.runtime.control.detour import reroute
from seadrone.runtime.control.hazards import NO_HAZARDS, HazardMap
from seadrone.runtime.control.route import within_goal
from seadrone.runtime.control.solver import MpcSolver
from seadrone.runtime.control.solver_types import BACKENDS, WarmStart
from seadrone.runtime.evaluation.baseline import path_following_metrics, simulate_baseline
from seadrone.runtime.evaluation.results import TrafficFreeTimes
from seadrone.runtime.evaluation.scenario import ObstacleSpec, Scenario, load_scenario, with_vessel
from seadrone.runtime.evaluation.simulate import (
    controller_config,
    simulate,
    traffic_free_times,
    vessels_at,
)

REPO = Path(__file__).resolve().parent.parent
THESIS = REPO / "scenarios" / "thesis"
COLREG = REPO / "scenarios" / "colreg"
PATHS = REPO / "scenarios" / "paths"


def _stats(ms: list[float], iters: list[int]) -> dict[str, Any]:
    a = np.asarray(ms)
    return {
        "median_ms": round(float(np.median(a)), 3),
        "p99_ms": round(float(np.percentile(a, 99)), 3),
        "max_ms": round(float(a.max()), 3),
        "iterations_mean": round(float(np.mean(iters)), 2) if iters else None,
        "samples": int(a.size),
    }


@dataclass
class IpoptCall:
    """One call of the generated Ipopt solver, as it was made: cold or warm, and its guess."""

    warm: bool
    p: np.ndarray
    w0: np.ndarray
    lam_w0: np.ndarray
    lam_g0: np.ndarray
    ubw: np.ndarray
    lbg: np.ndarray


@dataclass
class LoopTimes:
    solve_ms: list[float]
    iterations: list[int]
    problems: list[tuple[np.ndarray, np.ndarray, np.ndarray]]
    ipopt_fallbacks: int
    prepare_ms: list[float]
    ipopt_calls: list[list[IpoptCall]]  # per step, every Ipopt call it made (ipopt backend)
    qrqp_fallbacks: int = 0  # rti: QPs the structured interior point handed to qrqp


def _record_ipopt_calls(solver: MpcSolver, into: list[IpoptCall]) -> None:
    """Wrap this solver instance's library call so every Ipopt call is recorded as made."""
    call = solver._call

    def recording(warm: bool, p: np.ndarray, guess: WarmStart) -> int:
        into.append(
            IpoptCall(
                warm,
                p.copy(),
                guess.w.copy(),
                guess.lam_w.copy(),
                guess.lam_g.copy(),
                solver._ubw.copy(),
                solver._lbg.copy(),
            )
        )
        return call(warm, p, guess)

    solver._call = recording  # type: ignore[method-assign]


def timed_loop(
    sc: Scenario,
    backend: str,
    hazards: HazardMap = NO_HAZARDS,
    solver: MpcSolver | None = None,
    rti_qp: str | None = None,
) -> LoopTimes:
    """One closed loop on ``backend`` (or on ``solver``, loaded for this scenario), recording
    each step's time and exact problem. ``rti_qp``: how RTI solves its QPs
    (``FastSolver.rti_qp``: "qrqp", the runtime's default, or "ipm"); None: the default."""
    cfg = controller_config(sc)
    if solver is None:
        solver = MpcSolver.load(sc.profile, weights=cfg.weights or None, backend=backend)
    fast = getattr(solver, "fast", None)
    if fast is not None and rti_qp is not None:
        fast.rti_qp = rti_qp
    ctrl = Controller.for_route(sc.route, sc.profile, solver, cfg, hazards)
    plant = Plant(sc.profile, np.array(sc.start_state), np.array(sc.current_enu_m_s))
    out = LoopTimes([], [], [], 0, [], [])
    calls: list[IpoptCall] = []
    if backend == "ipopt":
        _record_ipopt_calls(solver, calls)
    period = cfg.control_period_s
    for k in range(int(round(sc.duration_s / period))):
        t = k * period
        plan = ctrl.step(plant.state, t, vessels_at(sc, t))
        out.ipopt_calls.append(calls[:])
        calls.clear()
        ctrl.prepare()
        out.solve_ms.append(plan.solve_ms)
        out.iterations.append(plan.iterations)
        out.ipopt_fallbacks += int(plan.fallback_to_ipopt)
        out.prepare_ms.append(solver.last_prepare_ms if backend in ("rti", "acados") else 0.0)
        out.problems.append((solver._p.copy(), solver._ubw.copy(), solver._lbg.copy()))
        state = plant.step(plan.thrust_n, period)
        if within_goal(sc, state) and ctrl.at_rest(state):
            break
    if fast is not None:
        out.qrqp_fallbacks = fast.qrqp_fallbacks
    return out


def seed_style_times(
    problems: list[tuple[np.ndarray, np.ndarray, np.ndarray]], solver: MpcSolver
) -> tuple[list[float], list[int]]:
    """The same problems the seed's way: CasADi's Ipopt interpreted, from zeros."""
    ocp = load_config()
    seed_opts = {k: v for k, v in ocp.ipopt_common.items() if k != "max_cpu_time"}
    seed = build_solver(
        ocp, "seed_style", **{f"ipopt.{k}": v for k, v in seed_opts.items()}, error_on_fail=False
    )
    n_w = solver.manifest.dim("n_w")
    ms: list[float] = []
    its: list[int] = []
    for p, ubw, lbg in problems:
        t0 = time.perf_counter()
        seed(x0=np.zeros(n_w), p=p, lbx=solver._lbw, ubx=ubw, lbg=lbg, ubg=solver._ubg)
        ms.append((time.perf_counter() - t0) * 1e3)
        its.append(int(seed.stats()["iter_count"]))
    return ms, its


def interpreted_warm_times(
    steps: list[list[IpoptCall]], solver: MpcSolver
) -> tuple[list[float], list[int]]:
    """The generated solver's own calls, made to CasADi's interpreted Ipopt: same options
    (the cold set, and on a warm call the warm set after it, as the generated code adds
    them), same guess and multipliers. A step's time is the sum of its calls."""
    ocp = load_config()
    cold = build_solver(ocp, "interpreted_cold", error_on_fail=False)
    warm = build_solver(
        ocp,
        "interpreted_warm",
        **{f"ipopt.{k}": v for k, v in ocp.ipopt_warm.items()},
        error_on_fail=False,
    )
    ms: list[float] = []
    its: list[int] = []
    for calls in steps:
        total, n_it = 0.0, 0
        for c in calls:
            fn = warm if c.warm else cold
            t0 = time.perf_counter()
            fn(
                x0=c.w0,
                lam_x0=c.lam_w0,
                lam_g0=c.lam_g0,
                p=c.p,
                lbx=solver._lbw,
                ubx=c.ubw,
                lbg=c.lbg,
                ubg=solver._ubg,
            )
            total += (time.perf_counter() - t0) * 1e3
            n_it += int(fn.stats()["iter_count"])
        if calls:
            ms.append(total)
            its.append(n_it)
    return ms, its


def closed_loop_comparison(files: list[Path], with_acados: bool = False) -> list[dict[str, Any]]:
    """Every scenario on every backend (and acados' RTI when ``with_acados``): final-state
    difference to Ipopt and outcomes."""
    rows = []
    traffic_free = traffic_free_times()  # the suite's scenarios share routes: one twin each
    built: dict[str, AcadosRti] = {}

    def acados_run(sc: Scenario, twins: TrafficFreeTimes | None) -> Any:
        solver = acados_solver_for(sc.profile, controller_config(sc).weights, built)
        return simulate(sc, solver=solver, traffic_free=twins).result

    # time_lost_s of the acados runs against acados' own traffic-free twins (a twin is run
    # by backend name, and acados is no backend of the runtime)
    acados_twins = TrafficFreeTimes(lambda twin, _backend: acados_run(twin, None))
    for f in files:
        sc = load_scenario(f)
        results = {b: simulate(sc, backend=b, traffic_free=traffic_free).result for b in BACKENDS}
        if with_acados:
            results["acados"] = acados_run(sc, acados_twins)
        ref = results["ipopt"]
        row: dict[str, Any] = {"scenario": sc.name, "file": str(f)}
        for b, r in results.items():
            dx = math.hypot(
                r["final"]["x"] - ref["final"]["x"], r["final"]["y"] - ref["final"]["y"]
            )
            row[b] = {
                "reached": r["reached"],
                "collisions": r["collisions"],
                "min_separation_m": r["min_separation_m"],
                "final_position_diff_to_ipopt_m": round(dx, 4),
                "same_outcome_as_ipopt": (
                    r["reached"] == ref["reached"] and r["collisions"] == ref["collisions"]
                ),
                "min_separation_diff_to_ipopt_m": (
                    None
                    if r["min_separation_m"] is None or ref["min_separation_m"] is None
                    else round(abs(r["min_separation_m"] - ref["min_separation_m"]), 3)
                ),
                "ipopt_fallbacks": r["ipopt_fallbacks"],
                "solve_ms": r["solve_ms"],
            }
        rows.append(row)
    return rows


def path_following_comparison(files: list[Path]) -> dict[str, Any]:
    """The MPC against the line-of-sight baseline on every path scenario, scored by the same
    code (``runtime.baseline.path_following_metrics``)."""

    out: dict[str, Any] = {}
    for f in files:
        sc = load_scenario(f)
        run = simulate(sc)
        mpc = path_following_metrics(sc, run.history)
        base = simulate_baseline(sc)
        keys = (
            "mean_cross_track_m",
            "max_cross_track_m",
            "mean_cross_track_straight_m",
            "max_cross_track_straight_m",
            "mean_speed_over_ground_straight_m_s",
        )
        row: dict[str, Any] = {
            "mpc": {k: round(float(mpc[k]), 3) for k in keys},
            "baseline": {k: round(float(base[k]), 3) for k in keys},
        }
        row["mpc"]["time_s"] = run.result["time_to_goal_s"] or sc.duration_s
        row["mpc"]["reached"] = run.result["reached"]
        row["mpc"]["current_estimate_error_m_s"] = run.result.get("current_estimate_error_m_s")
        row["baseline"]["time_s"] = round(float(base["time_s"]), 2)
        row["baseline"]["reached"] = base["reached"]
        row["mean_cross_track_ratio"] = round(
            base["mean_cross_track_m"] / max(mpc["mean_cross_track_m"], 1e-9), 2
        )
        out[sc.name] = row
    return out


def slot_scaling(sc: Scenario) -> dict[str, Any]:
    """Median solve time with five obstacle slots in use against one: the scenario's own
    obstacle plus four stationary ones placed 20-30 m beside the route (in the slots, so
    in the problem, but never in the way)."""

    extra = tuple(
        ObstacleSpec(x_m=x, y_m=y, radius_m=1.5, speed_m_s=0.0, yaw_rad=0.0, name=f"extra{i}")
        for i, (x, y) in enumerate([(5.0, 30.0), (30.0, 5.0), (25.0, 45.0), (50.0, 20.0)])
    )
    five = dc_replace(sc, obstacles=sc.obstacles + extra)
    out: dict[str, Any] = {"scenario": sc.name, "active_slots": [len(sc.obstacles), 5]}
    for b in BACKENDS:
        one_ms = float(np.median(timed_loop(sc, b).solve_ms))
        five_ms = float(np.median(timed_loop(five, b).solve_ms))
        out[b] = {
            "median_ms_1_slot": round(one_ms, 3),
            "median_ms_5_slots": round(five_ms, 3),
            "ratio": round(five_ms / one_ms, 2),
        }
    return out


#: The hazard case (issue 15): a pier across the bench scenario's way, 30 m along it, and a
#: fence 5-10 m round the start and the goal, 1 m clearance: the fence's half-planes are in
#: use at the start and the goal, the pier's on the way round it.
BENCH_HAZARDS = HazardMap(
    keep_out=(box(20.0, 15.0, 26.0, 22.0),),
    keep_in=box(-10.0, -10.0, 55.0, 50.0),
    clearance_m=1.0,
    names=("pier",),
)


#: The RTI stack with the structured interior point of design/rti_riccati.py as its QP
#: solver (``FastSolver.rti_qp = "ipm"``), run beside the default (qrqp) for the comparison.
RTI_IPM = "rti_ipm"


def hazard_case(sc: Scenario) -> dict[str, Any]:
    """Median and p99 solve time of each backend with the hazard half-planes in use
    (:data:`BENCH_HAZARDS`) beside the same route without them (all rows inert): the route
    rerouted round the pier as a scenario file's would be (``detour.reroute``), so ``with`` /
    ``without`` is the rows' own cost. ``through``: the original route straight through the
    pier with the rows (the MPC alone takes the boat round; what a reference pushed into a
    hazard costs). The first step (a cold Ipopt solve on every backend) is left out."""
    rerouted = reroute(sc.route, BENCH_HAZARDS, sc.profile.hull_radius_m).route
    around = dc_replace(sc, waypoints=rerouted.waypoints)
    cases = (
        ("without", around, NO_HAZARDS),
        ("with", around, BENCH_HAZARDS),
        ("through", sc, BENCH_HAZARDS),
    )
    out: dict[str, Any] = {
        "scenario": sc.name,
        "hazards": "pier across the way + fence",
        "detour": [[w.x_m, w.y_m] for w in rerouted.waypoints],
    }
    for b in (*BACKENDS, RTI_IPM):
        row: dict[str, Any] = {}
        for key, case, hz in cases:
            if b == RTI_IPM:
                lt = timed_loop(case, "rti", hz, rti_qp="ipm")
            else:
                lt = timed_loop(case, b, hz)
            st = _stats(lt.solve_ms[1:], lt.iterations[1:])
            st["ipopt_fallbacks"] = lt.ipopt_fallbacks
            if b == RTI_IPM:
                st["qrqp_fallbacks"] = lt.qrqp_fallbacks
            row[key] = st
        row["median_ratio"] = round(row["with"]["median_ms"] / row["without"]["median_ms"], 2)
        row["median_ratio_through"] = round(
            row["through"]["median_ms"] / row["without"]["median_ms"], 2
        )
        out[b] = row
    return out


def run_bench(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    if args.vessel:
        sc = with_vessel(sc, args.vessel)
    loops = {b: timed_loop(sc, b) for b in BACKENDS}
    # acados right after our rti, in the same process and run (the same load).
    why_not = acados_status()
    acados_stack: dict[str, Any] = {}
    if why_not is None:
        acados = acados_solver_for(sc.profile, controller_config(sc).weights, {})
        lt = timed_loop(sc, "acados", solver=acados)
        acados_stack = _stats(lt.solve_ms, lt.iterations)
        acados_stack["ipopt_fallbacks"] = lt.ipopt_fallbacks
        acados_stack["prepare_ms"] = _stats(lt.prepare_ms, [])
        acados_stack["feedback_c_ms"] = _stats(acados.feedback_c_ms, [])
        acados_stack["prepare_c_ms"] = _stats(acados.prepare_c_ms, [])
    loops[RTI_IPM] = timed_loop(sc, "rti", rti_qp="ipm")
    ipopt_solver = MpcSolver.load(sc.profile)
    seed_ms, seed_it = seed_style_times(loops["ipopt"].problems, ipopt_solver)
    stacks = {"seed_style": _stats(seed_ms, seed_it)}
    warm_ms, warm_it = interpreted_warm_times(loops["ipopt"].ipopt_calls, ipopt_solver)
    stacks["interpreted_warm"] = _stats(warm_ms, warm_it)
    names = {"ipopt": "generated", "sqp": "sqp", "rti": "rti", RTI_IPM: RTI_IPM}
    for b, lt in loops.items():
        st = _stats(lt.solve_ms, lt.iterations)
        st["first_step_ms"] = round(lt.solve_ms[0], 3)  # always a cold Ipopt start
        st["ipopt_fallbacks"] = lt.ipopt_fallbacks
        if b in ("rti", RTI_IPM):
            st["prepare_ms"] = _stats(lt.prepare_ms, [])
        if b == RTI_IPM:
            st["qrqp_fallbacks"] = lt.qrqp_fallbacks
        stacks[names[b]] = st
    if acados_stack:
        stacks["acados_rti"] = acados_stack
    out: dict[str, Any] = {
        "scenario": sc.name,
        "horizon": ipopt_solver.steps,
        "step_s": ipopt_solver.step_s,
        "obstacle_slots": ipopt_solver.slots,
        "obstacle_slots_active": min(len(sc.obstacles), ipopt_solver.slots),
        "stacks": stacks,
        "speedup_median": round(
            stacks["seed_style"]["median_ms"] / stacks["generated"]["median_ms"], 2
        ),
        "speedup_median_sqp": round(
            stacks["seed_style"]["median_ms"] / stacks["sqp"]["median_ms"], 2
        ),
        "codegen_speedup_median": round(
            stacks["interpreted_warm"]["median_ms"] / stacks["generated"]["median_ms"], 2
        ),
        "machine": {
            "cpu": platform.processor() or platform.machine(),
            "python": platform.python_version(),
            "casadi": ca.CasadiMeta.version(),
            "load_average_1min": round(os.getloadavg()[0], 2),
        },
    }
    active = out["obstacle_slots_active"]
    print(f"bench: {sc.name}, N = {ipopt_solver.steps}, {active} obstacle slot(s) active")
    cols = ("median_ms", "p99_ms", "max_ms")
    print(
        f"{'stack':<12} " + " ".join(f"{c:>10}" for c in cols) + f" {'iters':>8} {'fallbacks':>9}"
    )
    for name, st in stacks.items():
        print(
            f"{name:<12} {st['median_ms']:>10.3f} {st['p99_ms']:>10.3f} {st['max_ms']:>10.3f} "
            f"{st['iterations_mean']!s:>8} {st.get('ipopt_fallbacks', '-')!s:>9}"
        )
    print(
        f"speed-up (median): generated {out['speedup_median']}x, sqp {out['speedup_median_sqp']}x"
        f" over seed_style; code generation itself (generated over interpreted_warm): "
        f"{out['codegen_speedup_median']}x"
    )
    if why_not is not None:
        print(why_not)
        out["acados"] = {"skipped": why_not}
    else:
        out["acados"] = acados_stack
        print(
            f"acados SQP-RTI (HPIPM) feedback median {acados_stack['median_ms']:.3f} ms "
            f"(its C solver alone {acados_stack['feedback_c_ms']['median_ms']:.3f} ms), "
            f"rti {stacks['rti']['median_ms']:.3f} ms; preparation median "
            f"{acados_stack['prepare_ms']['median_ms']:.3f} ms "
            f"(C {acados_stack['prepare_c_ms']['median_ms']:.3f}), rti "
            f"{stacks['rti']['prepare_ms']['median_ms']:.3f} ms"
        )
    out["slot_scaling"] = slot_scaling(sc)
    print("median solve ms with 1 and 5 obstacle slots in use:")
    for b in BACKENDS:
        r = out["slot_scaling"][b]
        print(
            f"  {b:<6} {r['median_ms_1_slot']:>8.3f} {r['median_ms_5_slots']:>8.3f}  x{r['ratio']}"
        )
    out["hazard_case"] = hazard_case(sc)
    print("solve ms without / with the hazard half-planes in use (median, p99; rerouted")
    print("route), and with them on the route straight through the pier:")
    for b in (*BACKENDS, RTI_IPM):
        r = out["hazard_case"][b]
        wo, wi, th = r["without"], r["with"], r["through"]
        print(
            f"  {b:<6} {wo['median_ms']:>8.3f} {wo['p99_ms']:>8.3f} | {wi['median_ms']:>8.3f} "
            f"{wi['p99_ms']:>8.3f}  x{r['median_ratio']} (fallbacks {wi['ipopt_fallbacks']}) | "
            f"through {th['median_ms']:>8.3f} {th['p99_ms']:>8.3f}  x{r['median_ratio_through']}"
            f" (fallbacks {th['ipopt_fallbacks']})"
        )
    if not args.no_closed_loop:
        files = sorted(THESIS.glob("*.toml")) + sorted(COLREG.glob("*.toml"))
        out["closed_loop"] = closed_loop_comparison(files, with_acados=why_not is None)
        head = f"{'closed loop':<38} {'backend':<6} {'reached':<7} {'coll':>4}"
        print(f"{head} {'sep_m':>7} {'dpos_m':>8}")
        for row in out["closed_loop"]:
            for b in (*BACKENDS, "acados"):
                if b not in row:
                    continue
                r = row[b]
                sep = "-" if r["min_separation_m"] is None else f"{r['min_separation_m']:.2f}"
                print(
                    f"{row['scenario']:<38} {b:<6} {str(r['reached']):<7} {r['collisions']:>4} "
                    f"{sep:>7} {r['final_position_diff_to_ipopt_m']:>8.4f}"
                )
    if not args.no_path_following:
        out["path_following"] = path_following_comparison(sorted(PATHS.glob("*.toml")))
        print(f"{'path following':<28} {'mpc mean/max':>14} {'los mean/max':>14} {'ratio':>6}")
        for name, row in out["path_following"].items():
            m, b = row["mpc"], row["baseline"]
            print(
                f"{name:<28} {m['mean_cross_track_m']:>6.3f}/{m['max_cross_track_m']:<7.3f}"
                f" {b['mean_cross_track_m']:>6.3f}/{b['max_cross_track_m']:<7.3f}"
                f" {row['mean_cross_track_ratio']:>6.1f}"
            )
    if args.json:
        write_json_atomic(args.json, out)
    else:
        print(json.dumps(out, indent=2))
    return 0
