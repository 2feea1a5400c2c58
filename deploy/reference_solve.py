#!/usr/bin/env python3
"""Solve one fixed reference problem with the compiled solver and print the answer as JSON.

    python deploy/reference_solve.py [--backend ipopt|sqp|rti] [--library LIB.so]
                                     [--fast-library LIB.so] [--profile wamv] [--repeat N]

Casadi-free (the runtime only): it is what `make pi-check` runs in the arm64 roots and what
`make deploy` runs on the Pi, so that the solution vector can be compared between machines.
The problem is the one of tests/design/test_generated_vs_interpreted.py::reference_problem:
a moving boat mid-manoeuvre, goal ahead at 45°, one stationary obstacle near the route; one
cold solve from the solver's cold guess with previous thrust (80, 90) N.

Output (one JSON object on stdout): ok, status, iterations, objective, solve_ms (median over
--repeat cold solves), machine, library, n_w and w: for ``ipopt`` the full primal solution
vector (states, thrusts, slacks), for ``sqp`` / ``rti`` (the generated fast solver, which keeps
its own variables) the plan's predicted states and thrusts; objective is Ipopt's only.
Exit code 0 when solved, 1 when the solve failed, 3 when the library cannot be loaded.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys

import numpy as np

from seadrone.firmware_bridge.vessel.profile import load_profile
from seadrone.runtime.control.reference_problem import reference_guidance
from seadrone.runtime.control.reference_problem import reference_problem as shared_reference_problem
from seadrone.runtime.control.solver import (
    FAST_LIBRARY_ENV,
    LIBRARY_ENV,
    MpcSolver,
    Obstacle,
    Plan,
    SolverLoadError,
)
from seadrone.runtime.control.solver_types import BACKENDS

FAST_STEP_PERIOD_S = 0.1  # the runtime's control period


def reference_problem(solver: MpcSolver) -> tuple[np.ndarray, np.ndarray, list[Obstacle]]:
    """runtime/control/reference_problem.py with its reference for this solver's horizon."""
    state, guidance, obstacles = shared_reference_problem()
    return state, guidance.reference(state, solver.steps, solver.step_s), obstacles


def fast_second_step(solver: MpcSolver, first: Plan, obstacles: list[Obstacle]) -> Plan:
    """A fast backend starts from a plan (its first step is Ipopt's, cold), so its reference
    answer is the next control step: the state 0.1 s along the first plan, its reference."""
    period_s = FAST_STEP_PERIOD_S
    solver.prepare_next(period_s)
    a = period_s / solver.step_s
    state = (1.0 - a) * first.trajectory[0] + a * first.trajectory[1]
    ref = reference_guidance().reference(state, solver.steps, solver.step_s)
    return solver.solve(state, ref, obstacles, first.thrust_n, elapsed_s=period_s)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--library", help=f"solver library (default ${LIBRARY_ENV} or the package's)")
    ap.add_argument(
        "--fast-library", help=f"fast solver library (default ${FAST_LIBRARY_ENV} or the package's)"
    )
    ap.add_argument("--backend", default="ipopt", choices=BACKENDS)
    ap.add_argument("--profile", default="wamv", help="vessel profile name or path")
    ap.add_argument("--repeat", type=int, default=1, help="cold solves to time (default 1)")
    args = ap.parse_args(argv)
    try:
        solver = MpcSolver.load(
            load_profile(args.profile),
            library=args.library,
            backend=args.backend,
            fast_library=args.fast_library,
        )
    except SolverLoadError as e:
        print(f"reference_solve: {e}", file=sys.stderr)
        return 3
    times = []
    plan = None
    for _ in range(max(1, args.repeat)):
        solver.reset()  # every repetition is the same cold solve
        state, ref, obstacles = reference_problem(solver)
        plan = solver.solve(state, ref, obstacles, previous_thrust=(80.0, 90.0))
        if args.backend != "ipopt":
            plan = fast_second_step(solver, plan, obstacles)
        times.append(plan.solve_ms)
    assert plan is not None
    if args.backend == "ipopt":
        w, objective = [float(v) for v in solver._out_w], float(solver._out_f[0])
    else:
        w = [float(v) for v in np.concatenate([plan.trajectory.ravel(), plan.thrusts_n.ravel()])]
        objective = None
    out = {
        "backend": plan.backend,
        "fallback_to_ipopt": plan.fallback_to_ipopt,
        "ok": plan.ok,
        "status": plan.status,
        "attempts": plan.attempts,
        "iterations": plan.iterations,
        "objective": objective,
        "thrust_n": [float(t) for t in plan.thrust_n],
        "solve_ms": statistics.median(times),
        "machine": platform.machine(),
        "library": str(args.library or os.environ.get(LIBRARY_ENV) or "(package default)"),
        "n_w": len(w),
        "w": w,
    }
    print(json.dumps(out))
    return 0 if plan.ok else 1


if __name__ == "__main__":
    sys.exit(main())
