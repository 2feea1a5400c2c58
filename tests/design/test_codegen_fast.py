"""The fast solver's design stage: its scaled NLP is the OCP itself, its Hessian is the exact
one shifted by the configured regularisation, every RTI QP variant is the full QP with
the inert slots taken out, and the structured RTI QP solver knows where every term is."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from seadrone.design.codegen_fast import (
    build_fast_problem,
    qp_variants,
    regularised_hessian,
    variable_scale,
)
from seadrone.design.ocp import build_nlp, load_config
from seadrone.design.rti_riccati import structure


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def fast(cfg):
    return build_fast_problem(cfg)


def _point(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=n)


def test_the_scaled_problem_is_the_ocp_in_other_units(cfg, fast):
    nlp, lay = build_nlp(cfg)
    assert fast.layout == lay
    start, size = lay.variable_offsets()["thrusts"]
    assert np.all(fast.scale[start : start + size] == cfg.thrust_scale_n)
    assert np.count_nonzero(fast.scale != 1.0) == size
    fg = ca.Function("fg", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]])
    fg_fast = ca.Function("fg_fast", [fast.nlp["x"], fast.nlp["p"]], [fast.nlp["f"], fast.nlp["g"]])
    p = np.abs(_point(lay.n_p, 1)) + 0.1  # positive masses, weights, clearances
    w_fast = _point(lay.n_w, 2)
    f0, g0 = fg(w_fast * fast.scale, p)
    f1, g1 = fg_fast(w_fast, p)
    assert float(f1) == pytest.approx(float(f0), rel=1e-12)
    np.testing.assert_allclose(np.array(g1), np.array(g0), rtol=1e-12, atol=1e-12)


def test_the_thrust_scale_is_the_costs(cfg):
    assert set(variable_scale(cfg)) == {1.0, cfg.thrust_scale_n}


def test_the_sqp_hessian_is_the_costs_gauss_newton_and_the_constraints_exact_curvature(fast):
    delta = 0.25
    hess = regularised_hessian(fast, delta)
    w, p, g = fast.nlp["x"], fast.nlp["p"], fast.nlp["g"]
    lam_g = ca.SX.sym("lam_g", g.shape[0])
    jr = ca.jacobian(fast.residuals, w)
    expected = ca.Function(
        "expected",
        [w, p, lam_g],
        [2.0 * ca.mtimes(jr.T, jr) + ca.hessian(ca.dot(lam_g, g), w)[0]],
    )
    n_w, n_g, n_p = w.shape[0], g.shape[0], p.shape[0]
    args = (_point(n_w, 3), np.abs(_point(n_p, 4)) + 0.1, _point(n_g, 5))
    np.testing.assert_allclose(
        np.array(hess(args[0], args[1], 1.0, args[2])),
        np.array(expected(*args)) + delta * np.eye(n_w),
        rtol=1e-12,
        atol=1e-9,
    )


def test_the_sqp_cost_hessian_is_convex_where_the_exact_one_is_not(fast):
    """With every multiplier of the constraints zero the SQP's Hessian is the cost's alone:
    positive definite (>= delta) at any point, where the exact Hessian of the cost has
    negative curvature (the heading term beyond 90 degrees of error): the saddle the SQP had
    converged to on the thesis no_obstacle_1 with the wamv profile."""
    delta = 0.1
    hess = regularised_hessian(fast, delta)
    w, p, g = fast.nlp["x"], fast.nlp["p"], fast.nlp["g"]
    exact = ca.Function("exact", [w, p], [ca.hessian(fast.nlp["f"], w)[0]])
    n_w, n_p = w.shape[0], p.shape[0]
    x, par = 10.0 * _point(n_w, 6), np.abs(_point(n_p, 7)) + 0.1
    ours = np.linalg.eigvalsh(np.array(hess(x, par, 1.0, np.zeros(g.shape[0]))))
    theirs = np.linalg.eigvalsh(np.array(exact(x, par)))
    assert ours.min() >= delta - 1e-9
    assert theirs.min() < 0.0


def test_each_rti_qp_variant_keeps_the_first_slots_and_drops_the_rest(cfg, fast):
    """Variant a + (K + 1) h: the first a slots, and all hazard half-planes when h, nothing
    else of them."""
    w = fast.nlp["x"]
    jr = ca.jacobian(fast.residuals, w)
    h_sp = (2 * ca.mtimes(jr.T, jr)).sparsity()
    jac_sp = ca.jacobian(fast.nlp["g"], w).sparsity()
    variants = qp_variants(cfg, h_sp, jac_sp)
    k, n, hp = cfg.obstacle_slots, cfg.steps, cfg.halfplanes
    assert [(v.slots, v.halfplanes) for v in variants] == [
        (a, h) for h in (False, True) for a in range(k + 1)
    ]
    lay = fast.layout
    s0, s_size = lay.variable_offsets()["slacks"]
    z0 = lay.variable_offsets()["hazard_slacks"][0]
    r0, r_size = lay.constraint_offsets()["separation"]
    full = variants[-1]
    assert full.w_index == list(range(lay.n_w)) and full.g_index == list(range(lay.n_g))
    assert full.h_nz == list(range(h_sp.nnz())) and full.jac_nz == list(range(jac_sp.nnz()))
    h_vals = np.arange(1.0, h_sp.nnz() + 1)
    j_vals = np.arange(1.0, jac_sp.nnz() + 1)
    H = np.array(ca.DM(h_sp, h_vals))
    J = np.array(ca.DM(jac_sp, j_vals))
    for v in variants:
        extra_w, extra_g = (n, hp * n) if v.halfplanes else (0, 0)
        assert len(v.w_index) == s0 + v.slots * n + extra_w
        assert len(v.g_index) == r0 + v.slots * n + extra_g
        slots_kept = {(i - s0) % k for i in v.w_index if s0 <= i < s0 + s_size}
        assert slots_kept == set(range(v.slots))
        assert any(i >= z0 for i in v.w_index) == v.halfplanes
        assert any(i >= r0 + r_size for i in v.g_index) == v.halfplanes
        # The gathered nonzeros rebuild exactly the kept rows and columns.
        sub_h = np.array(ca.DM(v.solver.sparsity_in(0), h_vals[v.h_nz]))
        sub_j = np.array(ca.DM(v.solver.sparsity_in(2), j_vals[v.jac_nz]))
        np.testing.assert_array_equal(sub_h, H[np.ix_(v.w_index, v.w_index)])
        np.testing.assert_array_equal(sub_j, J[np.ix_(v.g_index, v.w_index)])


def _rti_qp_matrices(fast):
    w = fast.nlp["x"]
    jr = ca.jacobian(fast.residuals, w)
    return 2 * ca.mtimes(jr.T, jr), ca.jacobian(fast.nlp["g"], w)


def test_the_rti_structure_finds_every_nonzero_at_its_stage(cfg, fast):
    """The structured QP solver's tables: thrusts couple only with their neighbours, every
    node's rows act on its own position and slack, and each dynamics row block is
    x_{k+1} - A_k x_k - B_k u_k."""
    h, jac = _rti_qp_matrices(fast)
    st = structure(cfg, h, jac)
    n, k = cfg.steps, cfg.obstacle_slots
    assert st.positions == [0, 1]  # x, y of the node
    assert st.groups == k + 1 and st.rows_per_group == cfg.halfplanes
    assert all(v == -1 for row in st.h_up[0] for v in row)  # u_{-1} is a parameter
    assert all(v >= 0 for k_ in range(1, n) for v in (st.h_up[k_][0][0], st.h_up[k_][1][1]))
    assert st.g_nrows == [[1] * k + [cfg.halfplanes]] * n


def test_the_rti_structure_refuses_a_term_outside_the_stages(cfg, fast):
    """A Hessian coupling across non-neighbouring stages (here x_0 with x_N) has no place in
    the Riccati recursion: code generation fails instead of dropping it."""
    h, jac = _rti_qp_matrices(fast)
    w = fast.nlp["x"]
    n_x_all = 6 * (cfg.steps + 1)
    extra = ca.SX.zeros(h.shape)
    extra[0, n_x_all - 6] = w[0] * w[n_x_all - 6]
    extra[n_x_all - 6, 0] = w[0] * w[n_x_all - 6]
    with pytest.raises(RuntimeError, match="outside the stage structure"):
        structure(cfg, h + extra, jac)
