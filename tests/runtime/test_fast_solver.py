"""The fast solver (SQP and real-time iteration): self-contained C, same answers as Ipopt,
and the same-step fallback to Ipopt when it cannot answer."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from seadrone.runtime.control.solver import MpcSolver
from seadrone.runtime.control.solver_types import WarmStart
from tests.conftest import full_unless
from tests.design.test_generated_vs_interpreted import reference_problem

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def ipopt(wamv):
    return MpcSolver.load(wamv)


@pytest.fixture(scope="module")
def sqp(wamv):
    return MpcSolver.load(wamv, backend="sqp")


@pytest.fixture(scope="module")
def rti(wamv):
    return MpcSolver.load(wamv, backend="rti")


def test_the_fast_solver_builds_with_a_c_compiler_and_libm_alone():
    src = (REPO / "generated" / "seadrone_sqp.c").read_text()
    includes = {line.split()[1] for line in src.splitlines() if line.startswith("#include")}
    assert includes <= {"<math.h>", "<stdio.h>", "<stdarg.h>", "<string.h>", "<stdlib.h>"}
    # No -I at all: nothing of Ipopt can be found, and nothing is needed. (A full -O0
    # compile proved the same in 35 s; the library make build linked is checked below.)
    subprocess.run(
        ["gcc", "-fsyntax-only", "-w", str(REPO / "generated" / "seadrone_sqp.c")], check=True
    )
    built = REPO / "generated" / "build" / "libseadrone_sqp.so"
    deps = subprocess.run(["ldd", str(built)], capture_output=True, text=True, check=True).stdout
    assert "libm.so" in deps
    assert "ipopt" not in deps and "mumps" not in deps and "gfortran" not in deps
    assert "blas" not in deps and "lapack" not in deps


def solved_reference(ipopt):
    ipopt.reset()
    state, ref, obs = reference_problem(ipopt)
    plan = ipopt.solve(state, ref, obs, previous_thrust=(80.0, 90.0))
    assert plan.ok
    return state, ref, obs, ipopt._out_w.copy()


def test_sqp_converges_to_the_ipopt_solution_from_a_warm_start(ipopt, sqp):
    state, ref, obs, w_ipopt = solved_reference(ipopt)
    sqp.reset()
    first = sqp.solve(state, ref, obs, previous_thrust=(80.0, 90.0))
    assert first.backend == "ipopt"  # a cold start is Ipopt's job
    second = sqp.solve(state, ref, obs, previous_thrust=(80.0, 90.0))
    assert second.ok and second.backend == "sqp" and not second.fallback_to_ipopt
    np.testing.assert_allclose(sqp._warm.w, w_ipopt, rtol=1e-3, atol=1e-3)


def test_the_ipopt_solution_is_a_fixed_point_of_the_real_time_iteration(ipopt, rti):
    """Linearised at the optimum, the RTI QP's step is (nearly) zero: the Gauss-Newton QP has
    the exact gradient and constraint Jacobian, so a KKT point stays one."""
    state, ref, obs, w_ipopt = solved_reference(ipopt)
    rti.reset()
    rti.solve(state, ref, obs, previous_thrust=(80.0, 90.0))  # cold: Ipopt
    rti.prepare_next(0.0)
    plan = rti.solve(state, ref, obs, previous_thrust=(80.0, 90.0))
    assert plan.backend == "rti" and plan.ok
    X_rti, U_rti, _ = rti._split(rti._warm.w)
    X_ip, U_ip, _ = ipopt._split(w_ipopt)
    np.testing.assert_allclose(X_rti, X_ip, atol=5e-3)
    np.testing.assert_allclose(U_rti, U_ip, atol=0.5)  # newtons out of hundreds


def _qrqp_answer(rti, slots: int, halfplanes: bool):
    """qrqp on the QP the last feedback left in the buffers (scaled variables)."""
    a = rti.fast._buf.arrays
    assert rti.fast._qrqp(slots, halfplanes) == 0
    assert a["violation"][0] <= 1e-9
    return a["dw"].copy(), a["lam_x"].copy(), a["lam_a"].copy()


def _prepared_feedback(rti, state):
    rti.prepare_next(0.1)
    fb = rti.fast.feedback(state, rti._lbw, rti._ubw, rti._lbg, rti._ubg)
    assert fb.ok, fb.reason
    a = rti.fast._buf.arrays
    return a["dw"].copy(), a["lam_x"].copy(), a["lam_a"].copy()


def test_the_rti_qp_with_only_the_slots_in_use_is_the_full_qp(ipopt, rti):
    """One obstacle of five slots: qrqp on the QP without the four inert slots (the fallback
    QP) gives the full QP's answer, and multipliers that satisfy the full QP's stationarity."""
    state, ref, obs, _ = solved_reference(ipopt)
    rti.reset()
    rti.solve(state, ref, obs, previous_thrust=(80.0, 90.0))  # cold: Ipopt
    assert rti._active_slots == 1 < rti.slots
    _prepared_feedback(rti, state)
    (w1, lw1, lg1), (w5, lw5, lg5) = (_qrqp_answer(rti, s, True) for s in (1, rti.slots))
    np.testing.assert_allclose(w1, w5, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(lg1, lg5, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(lw1, lw5, rtol=1e-6, atol=1e-6)


def test_the_rti_qp_without_the_inert_halfplanes_is_the_full_qp(ipopt, rti):
    """No hazard half-plane in use: qrqp on the QP that leaves them all out gives the full
    QP's answer, with their slacks' bound multipliers filled in so the full QP's
    stationarity holds."""
    state, ref, obs, _ = solved_reference(ipopt)
    rti.reset()
    rti.solve(state, ref, obs, previous_thrust=(80.0, 90.0))  # cold: Ipopt
    assert not rti._halfplanes_in_use
    _prepared_feedback(rti, state)
    (w0, lw0, lg0), (w1, lw1, lg1) = (_qrqp_answer(rti, 1, h) for h in (False, True))
    np.testing.assert_allclose(w0, w1, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(lg0, lg1, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(lw0, lw1, rtol=1e-6, atol=1e-6)


def _wall_halfplanes(rti, w_ipopt):
    """Half-planes that bite: at nodes 10-20 the boat's centre kept 0.5 m short of where
    Ipopt's plan (without them) puts it, along its way; the other rows inert."""
    X = rti._split(w_ipopt)[0]
    hp = np.tile(np.array([0.0, 0.0, -1.0]), (rti.steps, rti.halfplanes, 1))
    for k in range(10, rti.steps + 1):
        d = X[k, :2] - X[k - 1, :2]
        n = -d / np.linalg.norm(d)  # facing back along the way
        hp[k - 1, 0] = [n[0], n[1], float(n @ X[k, :2]) + 0.5]
    return hp


@pytest.mark.parametrize("with_hazards", [False, True], ids=["slot", "slot+halfplanes"])
def test_the_structured_interior_point_gives_the_active_set_answer(ipopt, rti, with_hazards):
    """The Riccati interior point (design/rti_riccati.py; what feedback solves first with
    rti_qp = "ipm") gives qrqp's answer on the full QP, multipliers included, with an
    obstacle slot in use and with hazard half-planes active at half the nodes."""
    state, ref, obs, w_ipopt = solved_reference(ipopt)
    hp = _wall_halfplanes(rti, w_ipopt) if with_hazards else None
    rti.reset()
    rti.solve(state, ref, obs, previous_thrust=(80.0, 90.0), halfplanes=hp)  # cold: Ipopt
    assert rti._halfplanes_in_use == with_hazards
    rti.fast.rti_qp = "ipm"  # not the runtime's default (docs/solver.md)
    try:
        w, lw, lg = _prepared_feedback(rti, state)
    finally:
        rti.fast.rti_qp = "qrqp"
    assert rti.fast.last_qp_method == "ipm"
    assert 1 <= rti.fast.last_qp_iterations < 40
    a = rti.fast._buf.arrays
    if with_hazards:  # the rows bite: some are active, so this is not the free QP
        rows = rti.manifest.block("constraints", "halfplanes")
        assert np.count_nonzero(np.abs(lg[rows]) > 1e-3) >= 3
    w_ref, lw_ref, lg_ref = _qrqp_answer(rti, rti.slots, True)
    np.testing.assert_allclose(w, w_ref, rtol=0, atol=1e-6)
    np.testing.assert_allclose(lg, lg_ref, rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(lw, lw_ref, rtol=1e-4, atol=1e-3)
    assert a["violation"][0] <= 1e-8


#: make test compares one run per kind of scene and backend (an obstacle on sqp, traffic on
#: rti, the saddle turn on sqp); make test-full (and `seadrone bench` closed_loop) all ten.
FAST_COMPARED = {
    ("stationary_obstacle_180kg", "thesis", "sqp"),
    ("head_on", "thesis", "rti"),
    ("no_obstacle_1", "wamv", "sqp"),
}
FAST_SCENES = [
    ("no_obstacle_1", "thesis"),
    ("stationary_obstacle_180kg", "thesis"),
    ("moving_obstacle_crossing", "thesis"),
    ("head_on", "thesis"),
    # A turn on the spot to a heading 108 degrees behind the boat: the exact Hessian's
    # saddle (design/codegen_fast.py, regularised_hessian) stopped sqp short of it.
    ("no_obstacle_1", "wamv"),
]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "vessel", "backend"),
    [
        pytest.param(n, v, b, marks=full_unless((n, v, b) in FAST_COMPARED))
        for b in ("sqp", "rti")
        for n, v in FAST_SCENES
    ],
)
def test_fast_backends_reach_the_same_outcome_as_ipopt(closed_loop, name, vessel, backend):
    from seadrone.runtime.evaluation.scenario import load_scenario

    path = REPO / "scenarios" / "thesis" / f"{name}.toml"
    sc = load_scenario(path)
    ref = closed_loop(path, vessel, "ipopt")  # the Ipopt run test_thesis_scenarios reads
    r = closed_loop(path, vessel, backend)
    assert r["solver"] == backend
    assert r["reached"] == ref["reached"] is True
    assert r["collisions"] == ref["collisions"] == 0
    if sc.obstacles:
        assert r["min_separation_m"] >= sc.min_separation_m
    dx = np.hypot(r["final"]["x"] - ref["final"]["x"], r["final"]["y"] - ref["final"]["y"])
    if backend == "sqp":  # converged solves: the same closed loop
        assert dx <= 0.05
        if sc.obstacles:
            assert abs(r["min_separation_m"] - ref["min_separation_m"]) <= 0.2


def test_a_failing_fast_step_falls_back_to_ipopt_in_the_same_step(ipopt, sqp):
    state, ref, obs, w_ipopt = solved_reference(ipopt)
    sqp.reset()
    sqp.solve(state, ref, obs, previous_thrust=(80.0, 90.0))
    sqp._warm = WarmStart(sqp._warm.w * 0.5, sqp._warm.lam_w * 0.0, sqp._warm.lam_g * 0.0)
    sqp.fast.sqp_max_iter = 1  # cannot converge from there in one iteration
    try:
        plan = sqp.solve(state, ref, obs, previous_thrust=(80.0, 90.0))
    finally:
        sqp.fast.sqp_max_iter = int(sqp.manifest.data["fast_solver"]["options"]["max_iter"])
    assert plan.ok and plan.backend == "ipopt" and plan.fallback_to_ipopt
    assert "did not converge" in plan.reason
    np.testing.assert_allclose(sqp._warm.w, w_ipopt, rtol=1e-3, atol=1e-3)


def test_an_rti_step_without_preparation_is_answered_by_ipopt(ipopt, rti):
    state, ref, obs, _ = solved_reference(ipopt)
    rti.reset()
    rti.solve(state, ref, obs)
    plan = rti.solve(state, ref, obs)  # prepare_next was not called
    assert plan.ok and plan.backend == "ipopt" and not plan.fallback_to_ipopt


def test_every_backend_returns_finite_thrust_within_limits(wamv, ipopt, sqp, rti):
    lo, hi = wamv.thrust_limits_n
    for solver in (ipopt, sqp, rti):
        state, ref, obs, _ = solved_reference(ipopt)
        solver.reset()
        for _ in range(5):
            plan = solver.solve(state, ref, obs, elapsed_s=0.1)
            solver.prepare_next(0.1)
            assert np.all(np.isfinite(plan.thrust_n))
            assert np.all(plan.thrust_n >= lo) and np.all(plan.thrust_n <= hi)
