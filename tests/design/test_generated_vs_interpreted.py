"""The compiled solver (through the runtime's cffi binding) against CasADi's own interpreted
solve of the same problem, on Debian's Ipopt and on the 3.14 that the casadi wheel bundles."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from seadrone.design.codegen import build_solver
from seadrone.design.ocp import load_config
from seadrone.runtime.control.reference_problem import (
    reference_problem as shared_reference_problem,
)
from seadrone.runtime.control.solver import MpcSolver

REPO = Path(__file__).resolve().parents[2]


def reference_problem(solver: MpcSolver):
    """runtime/control/reference_problem.py, with its reference for this solver's horizon."""
    state, guidance, obstacles = shared_reference_problem()
    return state, guidance.reference(state, solver.steps, solver.step_s), obstacles


@pytest.fixture(scope="module")
def compiled(wamv):
    return MpcSolver.load(wamv)


def test_compiled_solver_matches_casadis_interpreted_solve(compiled):
    solver = compiled
    solver.reset()
    state, ref, obstacles = reference_problem(solver)
    plan = solver.solve(state, ref, obstacles, previous_thrust=(80.0, 90.0))
    assert plan.ok and plan.attempts == 1  # a cold solve
    interp = build_solver(load_config(), "interpreted")
    guess = solver._cold_guess(state)
    sol = interp(
        x0=guess.w, p=solver._p, lbx=solver._lbw, ubx=solver._ubw, lbg=solver._lbg, ubg=solver._ubg
    )
    assert interp.stats()["success"]
    w_interp = np.array(sol["x"]).ravel()
    np.testing.assert_allclose(solver._out_w, w_interp, atol=1e-5)
    assert float(sol["f"]) == pytest.approx(float(solver._out_f[0]), rel=1e-8)
    assert plan.iterations == interp.stats()["iter_count"]


def test_warm_start_converges_to_the_same_solution_in_fewer_iterations(compiled):
    solver = compiled
    solver.reset()
    state, ref, obstacles = reference_problem(solver)
    cold = solver.solve(state, ref, obstacles, previous_thrust=(80.0, 90.0))
    w_cold = solver._out_w.copy()
    warm = solver.solve(state, ref, obstacles, previous_thrust=(80.0, 90.0), elapsed_s=0.0)
    assert warm.ok and warm.attempts == 1
    assert warm.iterations < cold.iterations
    # both stop at Ipopt's tolerance (tol 1e-6, acceptable 1e-4), not at the exact optimum
    np.testing.assert_allclose(solver._out_w, w_cold, rtol=1e-3, atol=1e-3)


def _casadi_ipopt_314():
    root = Path(ca.__file__).parent
    header = root / "include" / "coin-or" / "IpStdCInterface.h"
    libs = sorted(root.glob("libipopt.so*"))
    if not header.exists() or not libs:
        pytest.skip("this casadi wheel bundles no Ipopt headers/library")
    version = "3.14"
    for line in (root / "include" / "coin-or" / "IpoptConfig.h").read_text().splitlines():
        if line.startswith("#define IPOPT_VERSION "):
            version = line.split('"')[1]
    return root, version


def test_the_314_build_path_compiles_and_gives_the_same_answer(compiled, tmp_path):
    """Build against the Ipopt 3.14 headers and library of the casadi wheel (no compatibility
    header), load it in a separate process so the two Ipopts never share one, and compare."""
    root, version = _casadi_ipopt_314()
    assert version.startswith("3.14")
    out = tmp_path / "libseadrone_mpc_314.so"
    env = dict(
        os.environ,
        IPOPT_VERSION=version,
        IPOPT_CFLAGS=f"-I{root / 'include'}",
        IPOPT_LIBS=f"-L{root} -Wl,-rpath,{root} -lipopt",
        CFLAGS_OPT="-O0",  # the answer is under test, not the speed: the cheapest compile
    )
    subprocess.run(
        [str(REPO / "scripts" / "build-solver"), str(out)],
        check=True,
        env=env,
        capture_output=True,
        text=True,
    )
    solver = compiled
    solver.reset()
    state, ref, obstacles = reference_problem(solver)
    plan = solver.solve(state, ref, obstacles, previous_thrust=(80.0, 90.0))
    code = f"""
import json, numpy as np
from seadrone.firmware_bridge.vessel.profile import load_profile
from seadrone.runtime.control.solver import MpcSolver
import tests.design.test_generated_vs_interpreted as t
s = MpcSolver.load(load_profile("wamv"), library={str(out)!r})
state, ref, obs = t.reference_problem(s)
plan = s.solve(state, ref, obs, previous_thrust=(80.0, 90.0))
w = s._out_w.tolist()
warm = [s.solve(state, ref, obs, previous_thrust=(80.0, 90.0), elapsed_s=0.1) for _ in range(2)]
print(json.dumps({{"ok": plan.ok, "w": w, "iterations": plan.iterations,
                  "warm_ok": all(p.ok and p.attempts == 1 for p in warm),
                  "w_warm": s._out_w.tolist(),
                  "kkt": [s.lib.seadrone_mpc_kkt_count(i) for i in range(6)]}}))
"""
    res = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True, cwd=REPO
    )
    other = json.loads(res.stdout.strip().splitlines()[-1])
    assert other["ok"]
    np.testing.assert_allclose(np.array(other["w"]), solver._out_w, atol=1e-5)
    assert plan.ok
    # two warm steps: the second one on the problem the first one kept (issue 18)
    for _ in range(2):
        warm = solver.solve(state, ref, obstacles, previous_thrust=(80.0, 90.0), elapsed_s=0.1)
        assert warm.ok and warm.attempts == 1
    assert other["warm_ok"]
    np.testing.assert_allclose(np.array(other["w_warm"]), solver._out_w, atol=1e-5)
    # 3.14's warm solves factorised with design/kkt_ldl.c too (SetFunctions), sparse path
    assert other["kkt"][5] == 1 and other["kkt"][0] > 0 and other["kkt"][1] == 0


BEFORE_HALFPLANES = Path(__file__).parent / "data" / "reference_before_halfplanes.json"


@pytest.mark.parametrize("backend", ["ipopt", "sqp", "rti"])
def test_inert_halfplanes_leave_the_reference_solve_as_it_was_before_them(wamv, backend):
    """The reference solve of every backend with the half-planes inert is the one the solvers
    without them gave (recorded from main before they were added): to 1e-9, and the hazard
    slacks stay at zero. Rows with n = 0 are unbounded and their slacks fixed, so Ipopt's
    iterates do not move. The sqp entry was recorded again when its Hessian changed (the
    data file's "what" says by how much it moved)."""
    from deploy.reference_solve import fast_second_step

    before = json.loads(BEFORE_HALFPLANES.read_text())[backend]
    solver = MpcSolver.load(wamv, backend=backend)
    state, ref, obstacles = reference_problem(solver)
    plan = solver.solve(state, ref, obstacles, previous_thrust=(80.0, 90.0))
    if backend == "ipopt":
        z = solver._blk["variables", "hazard_slacks"]
        w = solver._out_w[: z.start]
        assert np.all(solver._out_w[z] == 0.0)
    else:
        plan = fast_second_step(solver, plan, obstacles)
        w = np.concatenate([plan.trajectory.ravel(), plan.thrusts_n.ravel()])
    assert plan.ok and plan.iterations == before["iterations"]
    np.testing.assert_allclose(w, np.array(before["w"]), rtol=0, atol=1e-9)


def test_compiled_solver_matches_casadis_interpreted_solve_with_active_halfplanes(compiled):
    """A pier beside the reference plan (runtime/control/safe_region.py's half-planes around
    the reference): the plan moves by decimetres to keep the margin, rows are active, and
    CasADi's interpreted solve of the same problem agrees."""
    from shapely.geometry import box

    from seadrone.runtime.control.hazards import HazardMap
    from seadrone.runtime.control.safe_region import halfplanes

    solver = compiled
    solver.reset()
    state, ref, obstacles = reference_problem(solver)
    free = solver.solve(state, ref, obstacles, previous_thrust=(80.0, 90.0))
    hz = HazardMap(keep_out=(box(0.0, 9.0, 4.0, 14.0),), clearance_m=0.5)
    margin = hz.clearance_m + solver.profile.hull_radius_m + 0.5
    hp = halfplanes(hz, ref[:, :2], ref[-1, :2], solver.halfplanes, margin)
    solver.reset()
    plan = solver.solve(state, ref, obstacles, previous_thrust=(80.0, 90.0), halfplanes=hp)
    assert plan.ok and plan.attempts == 1
    assert np.abs(plan.trajectory - free.trajectory).max() > 0.3
    rows = solver._blk["constraints", "halfplanes"]
    in_use = np.isfinite(solver._lbg[rows])
    assert in_use.any() and solver._out_g[rows][in_use].min() < 1e-6  # active
    interp = build_solver(load_config(), "interpreted")
    guess = solver._cold_guess(state)
    sol = interp(
        x0=guess.w, p=solver._p, lbx=solver._lbw, ubx=solver._ubw, lbg=solver._lbg, ubg=solver._ubg
    )
    assert interp.stats()["success"]
    np.testing.assert_allclose(solver._out_w, np.array(sol["x"]).ravel(), atol=1e-5)
    assert float(sol["f"]) == pytest.approx(float(solver._out_f[0]), rel=1e-8)


def _warm_step(solver: MpcSolver):
    """The reference problem solved cold, then the warm call of the next step (0.1 s on) as
    the binding makes it: (parameters, guess) of that warm call."""
    solver.reset()
    state, ref, obstacles = reference_problem(solver)
    solver.solve(state, ref, obstacles, previous_thrust=(80.0, 90.0))
    assert solver._warm is not None
    guess = solver._shifted(solver._warm, 0.1, state)
    return solver._p.copy(), guess


def test_a_warm_solve_on_the_reduced_kept_problem_matches_casadis_interpreted_warm_solve(
    compiled,
):
    """A warm solve runs on the problem without fixed variables and unbounded rows (issue 18):
    the same optimum as CasADi's interpreted warm solve of the whole problem, within
    Ipopt's tolerance, in as many iterations."""
    solver = compiled
    p, guess = _warm_step(solver)
    sparse, dense = solver.lib.seadrone_mpc_kkt_count(0), solver.lib.seadrone_mpc_kkt_count(1)
    assert solver._call(True, p, guess) == 0
    iterations = int(solver.lib.seadrone_mpc_last_iterations())
    # its KKT systems went to design/kkt_ldl.c (the sparse path; CasADi's below: MUMPS)
    assert solver.lib.seadrone_mpc_kkt_count(5) == 1
    assert solver.lib.seadrone_mpc_kkt_count(0) >= sparse + iterations
    assert solver.lib.seadrone_mpc_kkt_count(1) == dense
    ocp = load_config()
    warm = build_solver(
        ocp, "interpreted_warm", **{f"ipopt.{k}": v for k, v in ocp.ipopt_warm.items()}
    )
    sol = warm(
        x0=guess.w,
        lam_x0=guess.lam_w,
        lam_g0=guess.lam_g,
        p=p,
        lbx=solver._lbw,
        ubx=solver._ubw,
        lbg=solver._lbg,
        ubg=solver._ubg,
    )
    assert warm.stats()["success"]
    w = np.array(sol["x"]).ravel()
    states, thrusts = solver._blk["variables", "states"], solver._blk["variables", "thrusts"]
    np.testing.assert_allclose(solver._out_w[states], w[states], atol=1e-5)
    np.testing.assert_allclose(solver._out_w[thrusts], w[thrusts], atol=1e-2)  # N
    np.testing.assert_allclose(solver._out_g, np.array(sol["g"]).ravel(), atol=1e-5)
    assert abs(iterations - warm.stats()["iter_count"]) <= 1


def test_a_kept_problem_answers_as_a_new_one(compiled):
    """The same warm call before and after solves on other bounds (another kept problem, a
    cold solve) gives the same answer to the bit: nothing of one call leaks into the next."""
    solver = compiled
    p, guess = _warm_step(solver)
    assert solver._call(True, p, guess) == 0
    first = (solver._out_w.copy(), solver._out_lam_w.copy(), solver._out_lam_g.copy())
    saved_ubw = solver._ubw.copy()
    solver._ubw[solver._blk["variables", "slacks"]] = np.inf  # every slot's slack free
    assert solver._call(True, p, guess) == 0
    assert solver._call(False, p, guess) == 0
    solver._ubw[:] = saved_ubw
    assert solver._call(True, p, guess) == 0
    for a, b in zip(first, (solver._out_w, solver._out_lam_w, solver._out_lam_g), strict=True):
        np.testing.assert_array_equal(a, b)
