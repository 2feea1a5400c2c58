"""The bench's acados stack poses our OCP: Ipopt's solution is a fixed point of its SQP (skipped
where acados is not installed: `make acados`)."""

from __future__ import annotations

import numpy as np
import pytest

from seadrone.design.bench import THESIS
from seadrone.design.bench_acados import acados_solver_for, acados_status
from seadrone.runtime.control.controller import Controller
from seadrone.runtime.evaluation.scenario import load_scenario
from seadrone.runtime.evaluation.simulate import controller_config, vessels_at


def test_without_acados_the_stack_is_skipped_with_one_line(monkeypatch, tmp_path):
    monkeypatch.setenv("SEADRONE_ACADOS_DIR", str(tmp_path))
    why = acados_status()
    assert why is not None and "\n" not in why
    assert str(tmp_path) in why and "make acados" in why


@pytest.mark.skipif(acados_status() is not None, reason="acados not installed (make acados)")
def test_ipopts_solution_of_a_bench_problem_is_a_fixed_point_of_acados_sqp():
    sc = load_scenario(THESIS / "stationary_obstacle_180kg.toml")
    cfg = controller_config(sc)
    solver = acados_solver_for(sc.profile, cfg.weights, {})
    acados = solver.acados
    assert acados is not None
    solver.acados = None  # Ipopt drives the loop up to the obstacle
    ctrl = Controller.for_route(sc.route, sc.profile, solver, cfg)
    state = np.array(sc.start_state)
    for k in range(30):
        ctrl.step(state, 0.1 * k, vessels_at(sc, 0.1 * k))
    assert solver._warm is not None
    p, w = solver._p.copy(), solver._warm.w.copy()
    acados.set_parameters(solver, p)
    u_prev = p[solver._blk["parameters", "thrust_prev"]]
    x0 = np.concatenate([w[:6], u_prev / acados.cfg.thrust_scale_n])
    acados.solver.set(0, "lbx", x0)
    acados.solver.set(0, "ubx", x0)
    # From Ipopt's answer: a full Gauss-Newton step (exact gradients) of the same OCP stays
    # at its KKT point; a cost, weight or constraint stated otherwise moves away from it.
    acados.set_guess(solver, w, u_prev)
    for _ in range(10):
        status = acados.phase(0)
    answer = acados.answer(solver, status)
    X, U, _ = solver._split(w)
    Xa, Ua, _ = solver._split(answer.w)
    assert answer.ok
    assert np.abs(Ua - U).max() < 1e-3  # N, against Ipopt's tol 1e-6 on the scaled problem
    assert np.abs(Xa - X).max() < 1e-5
