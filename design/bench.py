"""``seadrone bench``: per-step solve time of the seed's approach against the generated solver.

One closed-loop run of a scenario, driven by the generated solver (warm-started, through
cffi). At every step the *same* problem (same parameters) is also solved the way the seed
did it: CasADi's Ipopt interpreted from Python, started from zeros, no warm start. Both are
timed around the whole call a controller would make. Results are a benchmark, not a test.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from typing import Any

import casadi as ca
import numpy as np

from seadrone.runtime.metrics import write_json_atomic
from seadrone.runtime.simulate import controller_config, vessels_at

from .codegen import build_solver
from .ocp import load_config


def _stats(ms: list[float], iters: list[int]) -> dict[str, float]:
    a = np.asarray(ms)
    return {
        "median_ms": round(float(np.median(a)), 3),
        "p99_ms": round(float(np.percentile(a, 99)), 3),
        "max_ms": round(float(a.max()), 3),
        "iterations_mean": round(float(np.mean(iters)), 2) if iters else None,
        "samples": int(a.size),
    }


def run_bench(args: argparse.Namespace) -> int:
    from seadrone.firmware_bridge.plant import Plant
    from seadrone.runtime.controller import Controller
    from seadrone.runtime.metrics import within_goal
    from seadrone.runtime.scenario import load_scenario, with_vessel
    from seadrone.runtime.solver import MpcSolver

    sc = load_scenario(args.scenario)
    if args.vessel:
        sc = with_vessel(sc, args.vessel)
    cfg = controller_config(sc)
    solver = MpcSolver.load(sc.profile, weights=cfg.weights or None)
    ctrl = Controller.for_scenario(sc, solver, cfg)
    ocp = load_config()
    seed_opts = {k: v for k, v in ocp.ipopt_common.items() if k != "max_cpu_time"}
    seed = build_solver(
        ocp, "seed_style", **{f"ipopt.{k}": v for k, v in seed_opts.items()}, error_on_fail=False
    )
    plant = Plant(sc.profile, np.array(sc.start_state), np.array(sc.current_enu_m_s))
    gen_ms: list[float] = []
    gen_it: list[int] = []
    problems: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    period = cfg.control_period_s
    n_w = solver.manifest.dim("n_w")
    # Pass 1: the closed loop on the generated solver, recording each step's exact problem.
    for k in range(int(round(sc.duration_s / period))):
        t = k * period
        plan = ctrl.step(plant.state, t, vessels_at(sc, t))
        gen_ms.append(plan.solve_ms)
        gen_it.append(plan.iterations)
        problems.append((solver._p.copy(), solver._ubw.copy(), solver._lbg.copy()))
        state = plant.step(plan.thrust_n, period)
        if within_goal(sc, state) and ctrl.at_rest(state):
            break
    # Pass 2: the same problems the seed's way (separately, so neither evicts the other's
    # caches between steps).
    seed_ms: list[float] = []
    seed_it: list[int] = []
    for p, ubw, lbg in problems:
        t0 = time.perf_counter()
        seed(x0=np.zeros(n_w), p=p, lbx=solver._lbw, ubx=ubw, lbg=lbg, ubg=solver._ubg)
        seed_ms.append((time.perf_counter() - t0) * 1e3)
        seed_it.append(int(seed.stats()["iter_count"]))
    stacks = {"seed_style": _stats(seed_ms, seed_it), "generated": _stats(gen_ms, gen_it)}
    out: dict[str, Any] = {
        "scenario": sc.name,
        "horizon": solver.steps,
        "step_s": solver.step_s,
        "obstacle_slots": solver.slots,
        "obstacle_slots_active": min(len(sc.obstacles), solver.slots),
        "stacks": stacks,
        "speedup_median": round(
            stacks["seed_style"]["median_ms"] / stacks["generated"]["median_ms"], 2
        ),
        "machine": {
            "cpu": platform.processor() or platform.machine(),
            "python": platform.python_version(),
            "casadi": ca.__version__,
        },
    }
    active = out["obstacle_slots_active"]
    print(f"bench: {sc.name}, N = {solver.steps}, {active} obstacle slot(s) active")
    print(f"{'stack':<12} {'median_ms':>10} {'p99_ms':>10} {'max_ms':>10} {'iters':>8}")
    for name, st in stacks.items():
        print(
            f"{name:<12} {st['median_ms']:>10.3f} {st['p99_ms']:>10.3f} {st['max_ms']:>10.3f} "
            f"{st['iterations_mean']:>8}"
        )
    print(f"speed-up (median): {out['speedup_median']}x")
    if args.json:
        write_json_atomic(args.json, out)
    else:
        print(json.dumps(out, indent=2))
    return 0
