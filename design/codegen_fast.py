"""Code generation of the fast solver: the same OCP as ``codegen.py``, as plain C + libm.

``generated/seadrone_sqp.c`` holds these CasADi functions and a small ``seadrone_sqp_*`` /
``seadrone_rti_*`` API (declared in ``generated/seadrone_sqp.h``):

* ``mpc_sqp``   CasADi's ``sqpmethod`` (the cost's Gauss-Newton Hessian, the constraints'
  exact curvature, plus a small multiple of the identity; L1-merit line search) with the
  ``qrqp`` active-set QP solver: the full-convergence mode. Two splices make its iteration
  cap a run-time argument and report whether it stopped on its tolerances (CasADi's
  generated sqpmethod returns 0 either way).
* ``rti_data``  at a linearisation point: the Gauss-Newton Hessian 2 J_r' J_r of the cost's
  residuals (convex by construction; the exact one is not, through the heading term and the
  constraints' curvature), the cost gradient, the constraint Jacobian and values.
* ``rti_qp0`` .. ``rti_qpK``  ``qrqp`` on that QP with 0 .. K obstacle slots in it and no
  hazard half-planes, ``rti_qp0h`` .. ``rti_qpKh`` the same with all of them: the
  real-time-iteration feedback step. An inert slot's slacks are fixed at zero and its rows
  are unbounded, so it only makes qrqp's KKT system larger (with one slot of five in use,
  266 + 226 rows instead of 186 + 146); the runtime puts the slots in use first, and the C
  API gathers that many slots' part of the full QP data into the matching solver and
  scatters the answer back. The half-planes are left out as a whole when none is in use
  (one variant per count would double the code again for little). All the variants share
  one linearisation (``rti_data``).

Both work in scaled variables: a thrust enters as ``thrust / thrust_scale_n`` (the scale the
cost already uses), so a thrust's curvature is of the order of a position's instead of 1e-5
of it. That is the same NLP (the runtime scales in and out, see ``variable_scale`` in the
manifest); it only makes qrqp's KKT matrices well conditioned.

qrqp was chosen over the other QP methods CasADi can generate (``osqp`` needs its own
library; ``qpoases`` is not code-generated; CasADi's interior-point ``ipqp`` generates plain
C too, but its LDL factorisation breaks down on the fixed slacks and it cannot use the
previous active set): it emits self-contained C, handles the sparse KKT system directly and
warm-starts from the previous active set.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from seadrone.design import rti_riccati as rr
from seadrone.design.c_source import fill, splice
from seadrone.design.ocp import OcpConfig, ParameterLayout, build_gauss_newton, load_config
from seadrone.firmware_bridge.vessel.settings import write_text_atomic
from seadrone.generated import GENERATED_DIR

NAME = "seadrone_sqp"


def qrqp_options(cfg: OcpConfig) -> dict[str, Any]:
    return {
        "print_iter": False,
        "print_header": False,
        "print_info": False,
        "error_on_fail": False,
        # An active-set QP that needs more changes than this was warm-started from far
        # away; Ipopt is the better tool then, and a bounded QP keeps the step bounded.
        "max_iter": int(cfg.sqp["qp_max_iter"]),
        # Ipopt's answer (the first step, and every fallback) has a small positive multiplier
        # on every bound; qrqp would start with all of them active and drop them one per
        # iteration (60 iterations instead of 2 on the step after a fallback).
        "min_lam": float(cfg.sqp["qp_min_lam"]),
    }


def variable_scale(cfg: OcpConfig) -> np.ndarray:
    """``w = scale * w_fast``: thrusts enter the fast solver divided by the cost's thrust scale."""
    lay = ParameterLayout.of(cfg)
    scale = np.ones(lay.n_w)
    start, size = lay.variable_offsets()["thrusts"]
    scale[start : start + size] = cfg.thrust_scale_n
    return scale


@dataclass(frozen=True)
class FastProblem:
    """The OCP in the fast solver's scaled variables."""

    nlp: dict[str, ca.SX]
    residuals: ca.SX
    layout: ParameterLayout
    scale: np.ndarray


def build_fast_problem(cfg: OcpConfig) -> FastProblem:
    nlp, r, lay = build_gauss_newton(cfg)
    scale = variable_scale(cfg)
    w_fast = ca.SX.sym("w", lay.n_w)
    f, g, r_fast = ca.substitute([nlp["f"], nlp["g"], r], [nlp["x"]], [ca.DM(scale) * w_fast])
    return FastProblem({"x": w_fast, "p": nlp["p"], "f": f, "g": g}, r_fast, lay, scale)


def regularised_hessian(fp: FastProblem, delta: float) -> ca.Function:
    """sqpmethod's ``hess_lag``: the cost's Gauss-Newton Hessian, the constraints' exact
    curvature, plus ``delta`` I (a generalised Gauss-Newton Hessian).

    The cost is ``|r|^2`` plus a linear slack penalty, so ``2 J_r' J_r`` is its Hessian less
    the residuals' own curvature. That curvature is what made the exact Hessian useless
    where it mattered: the heading residual ``2 sin(e/2)`` gives ``2 (1 - cos e)``, concave
    beyond 90 degrees of heading error, and the SQP converged there to a saddle (a plan that
    puts the turn off to the end of the horizon, first thrust zero, every step: the wamv
    stopped 108 degrees off the goal heading on the thesis no_obstacle_1). With the
    Gauss-Newton cost Hessian the heading term is ``1 + cos e >= 0``; for small errors it
    is the exact one to second order (the steps near a solution are the same). The
    position, velocity and thrust residuals are linear, where the two agree exactly.

    The constraints' curvature (dynamics, separation) stays exact: it can make the reduced
    Hessian indefinite by a little while the boat swings round an obstacle, and qrqp then
    cycles between adding and dropping one thrust bound until its iteration cap. A small
    shift keeps every QP strictly convex on its null space.
    """
    w, p, g = fp.nlp["x"], fp.nlp["p"], fp.nlp["g"]
    lam_f = ca.SX.sym("lam_f")
    lam_g = ca.SX.sym("lam_g", g.shape[0])
    jr = ca.jacobian(fp.residuals, w)
    cost = 2.0 * lam_f * ca.mtimes(jr.T, jr)
    hess = cost + ca.hessian(ca.dot(lam_g, g), w)[0] + delta * ca.SX.eye(w.shape[0])
    return ca.Function(
        "mpc_sqp_hess", [w, p, lam_f, lam_g], [hess], ["x", "p", "lam_f", "lam_g"], ["hess"]
    )


def sqp_options(cfg: OcpConfig, fp: FastProblem) -> dict[str, Any]:
    opts: dict[str, Any] = {
        "qpsol": "qrqp",
        "qpsol_options": qrqp_options(cfg),
        "hessian_approximation": "exact",
        "max_iter": int(cfg.sqp["max_iter"]),
        "tol_pr": float(cfg.sqp["tol_pr"]),
        "tol_du": float(cfg.sqp["tol_du"]),
        "print_header": False,
        "print_iteration": False,
        "print_status": False,
        "print_time": False,
        "error_on_fail": False,
        # The parameters' multipliers are an extra gradient evaluation per solve (a fifth
        # of a warm solve's time) and nothing uses them.
        "calc_lam_p": False,
    }
    opts["hess_lag"] = regularised_hessian(fp, float(cfg.sqp["hessian_regularization"]))
    return opts


@dataclass(frozen=True)
class QpVariant:
    """The RTI QP with the first ``slots`` obstacle slots and the hazard half-planes or none
    of them: which entries of the full QP's variables, rows and nonzeros it keeps, and its
    ``qrqp`` solver."""

    slots: int
    halfplanes: bool
    w_index: list[int]
    g_index: list[int]
    h_nz: list[int]
    jac_nz: list[int]
    solver: ca.Function


def _kept(sp: ca.Sparsity, rows: list[int], cols: list[int]) -> tuple[ca.Sparsity, list[int]]:
    """Sparsity of ``M[rows, cols]`` and the positions of its nonzeros among ``M``'s."""
    marks = ca.DM(sp, np.arange(1, sp.nnz() + 1, dtype=float))  # 1-based: no zero to drop
    sub = marks[rows, cols]
    return sub.sparsity(), [int(v) - 1 for v in np.array(sub.nonzeros())]


def qp_variants(cfg: OcpConfig, h_sp: ca.Sparsity, jac_sp: ca.Sparsity) -> list[QpVariant]:
    """Variant ``a + (K + 1) h``: the first ``a`` slots, the half-planes if ``h``."""
    lay = ParameterLayout.of(cfg)
    k_slots = cfg.obstacle_slots
    s0 = lay.variable_offsets()["slacks"][0]
    r0 = lay.constraint_offsets()["separation"][0]
    z = range(*_span(lay.variable_offsets()["hazard_slacks"]))
    rows = range(*_span(lay.constraint_offsets()["halfplanes"]))
    out = []
    for with_hp in (False, True):
        for a in range(k_slots + 1):
            # Slack S[j, k] is at s0 + j + K k and row (k, j) at r0 + j + K k: slot j fastest.
            w_idx = list(range(s0))
            w_idx += [s0 + j + k_slots * k for k in range(cfg.steps) for j in range(a)]
            g_idx = list(range(r0))
            g_idx += [r0 + j + k_slots * k for k in range(cfg.steps) for j in range(a)]
            if with_hp:
                w_idx += list(z)
                g_idx += list(rows)
            h_sub, h_nz = _kept(h_sp, w_idx, w_idx)
            j_sub, j_nz = _kept(jac_sp, g_idx, w_idx)
            name = f"rti_qp{a}{'h' if with_hp else ''}"
            qp = ca.conic(name, "qrqp", {"h": h_sub, "a": j_sub}, qrqp_options(cfg))
            out.append(QpVariant(a, with_hp, w_idx, g_idx, h_nz, j_nz, qp))
    return out


def _span(block: tuple[int, int]) -> tuple[int, int]:
    return block[0], block[0] + block[1]


def build_functions(
    cfg: OcpConfig,
) -> tuple[FastProblem, ca.Function, ca.Function, list[QpVariant], rr.Structure]:
    fp = build_fast_problem(cfg)
    nlp = fp.nlp
    sqp = ca.nlpsol("mpc_sqp", "sqpmethod", nlp, sqp_options(cfg, fp))
    w, p = nlp["x"], nlp["p"]
    Jr = ca.jacobian(fp.residuals, w)
    H = 2 * ca.mtimes(Jr.T, Jr)
    grad = ca.gradient(nlp["f"], w)
    Jg = ca.jacobian(nlp["g"], w)
    data = ca.Function(
        "rti_data", [w, p], [H, grad, Jg, nlp["g"]], ["w", "p"], ["h", "grad", "jac_g", "g"]
    )
    variants = qp_variants(cfg, H.sparsity(), Jg.sparsity())
    return fp, sqp, data, variants, rr.structure(cfg, H, Jg)


HOOKS = """
/* ---- seadrone: hooks spliced into CasADi's sqpmethod (see design/codegen_fast.py) ---- */
static int seadrone_sqp_max_iter = @MAXITER@;
static int seadrone_sqp_iterations = 0;
static int seadrone_sqp_converged = 0;
"""

API = """
/* ---- seadrone: the C API (declared in seadrone_sqp.h) ---- */
#define SEADRONE_SQP_MANIFEST_ID "@ID@"
#define SEADRONE_N_W @N_W@
#define SEADRONE_N_G @N_G@
#define SEADRONE_NNZ_H @NNZ_H@
#define SEADRONE_NNZ_J @NNZ_J@
static const casadi_real* seadrone_arg[@SZ_ARG@];
static casadi_real* seadrone_res[@SZ_RES@];
static casadi_int seadrone_iw[@SZ_IW@];
static casadi_real seadrone_w[@SZ_W@];

int seadrone_sqp_solve(int max_iter, const double* p, const double* w0, const double* lam_w0,
                       const double* lam_g0, const double* lbw, const double* ubw,
                       const double* lbg, const double* ubg, double* w, double* objective,
                       double* g, double* lam_w, double* lam_g) {
  seadrone_sqp_max_iter = max_iter;
  seadrone_sqp_iterations = 0;
  seadrone_sqp_converged = 0;
  seadrone_arg[0] = w0; seadrone_arg[1] = p; seadrone_arg[2] = lbw; seadrone_arg[3] = ubw;
  seadrone_arg[4] = lbg; seadrone_arg[5] = ubg; seadrone_arg[6] = lam_w0; seadrone_arg[7] = lam_g0;
  seadrone_res[0] = w; seadrone_res[1] = objective; seadrone_res[2] = g; seadrone_res[3] = lam_w;
  seadrone_res[4] = lam_g; seadrone_res[5] = 0;
  return mpc_sqp(seadrone_arg, seadrone_res, seadrone_iw, seadrone_w, 0);
}
int seadrone_sqp_last_iterations(void) { return seadrone_sqp_iterations; }
int seadrone_sqp_last_converged(void) { return seadrone_sqp_converged; }

int seadrone_rti_prepare(const double* p, const double* w, double* h, double* grad,
                         double* jac_g, double* g) {
  seadrone_arg[0] = w; seadrone_arg[1] = p;
  seadrone_res[0] = h; seadrone_res[1] = grad; seadrone_res[2] = jac_g; seadrone_res[3] = g;
  return rti_data(seadrone_arg, seadrone_res, seadrone_iw, seadrone_w, 0);
}

/* One QP variant per number of obstacle slots in use (design/codegen_fast.py): the
 * positions of its variables, rows and nonzeros in the full QP. */
typedef int (*seadrone_qp_fn)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);
struct seadrone_qp_variant {
  int n_w, n_g, nnz_h, nnz_j;
  const int *w, *g, *h, *j;
  seadrone_qp_fn solve;
};
@VARIANT_TABLES@
static const struct seadrone_qp_variant seadrone_qp_variants[@N_VARIANTS@] = {
@VARIANT_ROWS@
};
static casadi_real seadrone_qp_in[6 * SEADRONE_N_W + 4 * SEADRONE_N_G + SEADRONE_NNZ_H
                                  + SEADRONE_NNZ_J];
static casadi_real seadrone_qp_out[2 * SEADRONE_N_W + SEADRONE_N_G];

static void seadrone_gather(const double* from, const int* at, int n, casadi_real* to) {
  int i;
  for (i = 0; i < n; ++i) to[i] = from[at[i]];
}

/* The largest violation of lba <= J dw <= uba and lbx <= dw <= ubx by the answer, measured
 * on the full QP; NaN when the answer is not finite. */
static double seadrone_qp_violation(const double* jac_g, const double* lba, const double* uba,
                                    const double* lbx, const double* ubx, const double* dw) {
  const casadi_int* sp = rti_data_sparsity_out(2);
  const casadi_int *colind = sp + 2, *row = sp + 3 + SEADRONE_N_W;
  static casadi_real jdw[SEADRONE_N_G];
  double viol = 0.0, v;
  int i, c, k;
  for (i = 0; i < SEADRONE_N_G; ++i) jdw[i] = 0.0;
  for (c = 0; c < SEADRONE_N_W; ++c) {
    if (!isfinite(dw[c])) return NAN;
    for (k = (int) colind[c]; k < (int) colind[c + 1]; ++k) jdw[row[k]] += jac_g[k] * dw[c];
    v = fmax(lbx[c] - dw[c], dw[c] - ubx[c]);
    if (v > viol) viol = v;
  }
  for (i = 0; i < SEADRONE_N_G; ++i) {
    v = fmax(lba[i] - jdw[i], jdw[i] - uba[i]);
    if (v > viol) viol = v;
  }
  return viol;
}

@RICCATI@
int seadrone_rti_ipm(const double* h, const double* grad, const double* jac_g, const double* lba,
                     const double* uba, const double* lbx, const double* ubx, double* dw,
                     double* cost, double* lam_a, double* lam_x, double* violation) {
  int rc = ric_ipm(h, grad, jac_g, lba, uba, lbx, ubx, dw, cost, lam_a, lam_x);
  *violation = seadrone_qp_violation(jac_g, lba, uba, lbx, ubx, dw);
  return rc;
}
int seadrone_rti_ipm_iterations(void) { return ric_iterations; }

int seadrone_rti_qp(int slots, int halfplanes, const double* h, const double* grad,
                    const double* jac_g, const double* lba, const double* uba, const double* lbx,
                    const double* ubx, const double* dw0, const double* lam_x0,
                    const double* lam_a0, double* dw, double* cost, double* lam_a, double* lam_x,
                    double* violation) {
  const struct seadrone_qp_variant* v;
  casadi_real *in = seadrone_qp_in, *out = seadrone_qp_out;
  casadi_real *qh, *qg, *qj, *qlba, *quba, *qlbx, *qubx, *qx0, *qlx0, *qla0, *qx, *qla, *qlx;
  int i, rc;
  if (slots < 0 || slots > @MAX_SLOTS@) return -2;
  v = &seadrone_qp_variants[slots + (halfplanes ? @MAX_SLOTS@ + 1 : 0)];
  qh = in; qj = qh + v->nnz_h; qg = qj + v->nnz_j; qlbx = qg + v->n_w; qubx = qlbx + v->n_w;
  qx0 = qubx + v->n_w; qlx0 = qx0 + v->n_w; qlba = qlx0 + v->n_w; quba = qlba + v->n_g;
  qla0 = quba + v->n_g;
  qx = out; qlx = qx + v->n_w; qla = qlx + v->n_w;
  seadrone_gather(h, v->h, v->nnz_h, qh);
  seadrone_gather(jac_g, v->j, v->nnz_j, qj);
  seadrone_gather(grad, v->w, v->n_w, qg);
  seadrone_gather(lbx, v->w, v->n_w, qlbx);
  seadrone_gather(ubx, v->w, v->n_w, qubx);
  seadrone_gather(dw0, v->w, v->n_w, qx0);
  seadrone_gather(lam_x0, v->w, v->n_w, qlx0);
  seadrone_gather(lba, v->g, v->n_g, qlba);
  seadrone_gather(uba, v->g, v->n_g, quba);
  seadrone_gather(lam_a0, v->g, v->n_g, qla0);
  seadrone_arg[0] = qh; seadrone_arg[1] = qg; seadrone_arg[2] = qj; seadrone_arg[3] = qlba;
  seadrone_arg[4] = quba; seadrone_arg[5] = qlbx; seadrone_arg[6] = qubx; seadrone_arg[7] = qx0;
  seadrone_arg[8] = qlx0; seadrone_arg[9] = qla0; seadrone_arg[10] = 0; seadrone_arg[11] = 0;
  seadrone_res[0] = qx; seadrone_res[1] = cost; seadrone_res[2] = qla; seadrone_res[3] = qlx;
  rc = v->solve(seadrone_arg, seadrone_res, seadrone_iw, seadrone_w, 0);
  /* Slots and half-planes left out: no step, no row multiplier, and the bound multiplier
   * that makes the full QP's stationarity hold (their slack is fixed at zero and only the
   * cost sees it). */
  for (i = 0; i < SEADRONE_N_W; ++i) { dw[i] = 0.0; lam_x[i] = -grad[i]; }
  for (i = 0; i < SEADRONE_N_G; ++i) lam_a[i] = 0.0;
  for (i = 0; i < v->n_w; ++i) { dw[v->w[i]] = qx[i]; lam_x[v->w[i]] = qlx[i]; }
  for (i = 0; i < v->n_g; ++i) lam_a[v->g[i]] = qla[i];
  *violation = seadrone_qp_violation(jac_g, lba, uba, lbx, ubx, dw);
  return rc;
}
int seadrone_rti_nnz_h(void) { return SEADRONE_NNZ_H; }
int seadrone_rti_nnz_jac_g(void) { return SEADRONE_NNZ_J; }
int seadrone_rti_max_slots(void) { return @MAX_SLOTS@; }
const char* seadrone_sqp_manifest_id(void) { return SEADRONE_SQP_MANIFEST_ID; }
"""

HEADER = """/* SeaDrone MPC fast solver API (SQP and real-time iteration), from `make codegen`.
 * Plain C and libm only. One instance per process (static work memory).
 * Variables are the fast solver's scaled ones (manifest: fast_solver.variable_scale).
 * seadrone_sqp_solve: arrays as seadrone_mpc_solve; returns 0 unless a function evaluation
 * failed; seadrone_sqp_last_converged() says whether it met its tolerances.
 * seadrone_rti_prepare: QP data at w (h[NNZ_H], grad[N_W], jac_g[NNZ_J], g[N_G]).
 * seadrone_rti_qp: solves min 1/2 dw'H dw + grad'dw s.t. lba <= J dw <= uba, lbx <= dw <= ubx
 * with the first `slots` obstacle slots in the QP, and the hazard half-planes if `halfplanes`
 * (what is left out must be inert: slack fixed at zero, row unbounded); returns qrqp's
 * code (0 solved) and, in *violation, the answer's largest violation of the full QP's
 * constraints (NaN if it is not finite).
 * seadrone_rti_ipm: the same QP by the structured interior-point method
 * (design/rti_riccati.py); inert slots and half-planes are found from the bounds. Returns
 * 0 converged, 1 not within its iteration cap, -3 a bound structure it does not take,
 * -4 numerical failure; then use seadrone_rti_qp.
 */
#define SEADRONE_SQP_NNZ_H @NNZ_H@
#define SEADRONE_SQP_NNZ_J @NNZ_J@

int seadrone_sqp_solve(int max_iter, const double* p, const double* w0, const double* lam_w0,
                       const double* lam_g0, const double* lbw, const double* ubw,
                       const double* lbg, const double* ubg, double* w, double* objective,
                       double* g, double* lam_w, double* lam_g);
int seadrone_sqp_last_iterations(void);
int seadrone_sqp_last_converged(void);
int seadrone_rti_prepare(const double* p, const double* w, double* h, double* grad,
                         double* jac_g, double* g);
int seadrone_rti_qp(int slots, int halfplanes, const double* h, const double* grad,
                    const double* jac_g, const double* lba, const double* uba, const double* lbx,
                    const double* ubx, const double* dw0, const double* lam_x0,
                    const double* lam_a0, double* dw, double* cost, double* lam_a, double* lam_x,
                    double* violation);
int seadrone_rti_ipm(const double* h, const double* grad, const double* jac_g, const double* lba,
                     const double* uba, const double* lbx, const double* ubx, double* dw,
                     double* cost, double* lam_a, double* lam_x, double* violation);
int seadrone_rti_ipm_iterations(void);
int seadrone_rti_nnz_h(void);
int seadrone_rti_nnz_jac_g(void);
int seadrone_rti_max_slots(void);
const char* seadrone_sqp_manifest_id(void);
/* CasADi's compressed-column sparsity of rti_data's outputs (0 h, 1 grad, 2 jac_g, 3 g):
 * [nrow, ncol, colind[ncol+1], row[nnz]]. */
const long long* rti_data_sparsity_out(long long i);
"""


def _c_array(name: str, values: list[int]) -> str:
    items = [str(v) for v in values] or ["0"]
    lines = [",".join(items[i : i + 20]) for i in range(0, len(items), 20)]
    return f"static const int {name}[{len(items)}] = {{\n" + ",\n".join(lines) + "};\n"


def _variant_c(variants: list[QpVariant]) -> tuple[str, str]:
    tables, rows = [], []
    for v in variants:
        a = f"{v.slots}{'h' if v.halfplanes else ''}"
        for tag, vals in (("w", v.w_index), ("g", v.g_index), ("h", v.h_nz), ("j", v.jac_nz)):
            tables.append(_c_array(f"seadrone_qp{a}_{tag}", vals))
        rows.append(
            f"  {{{len(v.w_index)}, {len(v.g_index)}, {len(v.h_nz)}, {len(v.jac_nz)}, "
            f"seadrone_qp{a}_w, seadrone_qp{a}_g, seadrone_qp{a}_h, seadrone_qp{a}_j, rti_qp{a}}},"
        )
    return "".join(tables), "\n".join(rows)


def _splice_hooks(src: str, cfg: OcpConfig) -> str:
    max_iter = int(cfg.sqp["max_iter"])
    src = splice(
        src, "static int casadi_f0(", fill(HOOKS, MAXITER=max_iter) + "\nstatic int casadi_f0("
    )
    src = splice(
        src,
        f"    if (iter_count >= {max_iter}) break;",
        "    if (iter_count >= seadrone_sqp_max_iter) break;",
    )
    conv = f"pr_inf < {cfg.sqp['tol_pr']!r} && du_inf < {cfg.sqp['tol_du']!r}) break;"
    src = splice(src, conv, conv.replace(") break;", ") { seadrone_sqp_converged = 1; break; }"))
    return splice(
        src,
        "    iter_count++;\n",
        "    iter_count++;\n    seadrone_sqp_iterations = (int) iter_count;\n",
    )


def generate_fast(out_dir: Path = GENERATED_DIR, cfg: OcpConfig | None = None) -> dict[str, Any]:
    """Write ``seadrone_sqp.c`` and ``.h``; return the manifest section describing them."""
    cfg = cfg or load_config()
    fp, sqp, data, variants, structure = build_functions(cfg)
    functions = [sqp, data] + [v.solver for v in variants]
    with tempfile.TemporaryDirectory() as tmp:
        cwd = Path.cwd()
        try:
            os.chdir(tmp)
            cg = ca.CodeGenerator(f"{NAME}.c", {"with_header": False})
            for f in functions:
                cg.add(f)
            cg.generate()
        finally:
            os.chdir(cwd)
        src = (Path(tmp) / f"{NAME}.c").read_text(encoding="utf-8")
    src = _splice_hooks(src, cfg)
    nnz_h = data.sparsity_out(0).nnz()
    nnz_j = data.sparsity_out(2).nnz()
    tables, rows = _variant_c(variants)
    api = fill(
        API,
        N_W=fp.layout.n_w,
        N_G=fp.layout.n_g,
        SZ_ARG=max(f.sz_arg() for f in functions),
        SZ_RES=max(f.sz_res() for f in functions),
        SZ_IW=max(1, max(f.sz_iw() for f in functions)),
        SZ_W=max(f.sz_w() for f in functions),
        NNZ_H=nnz_h,
        NNZ_J=nnz_j,
        N_VARIANTS=len(variants),
        MAX_SLOTS=cfg.obstacle_slots,
        VARIANT_TABLES=tables,
        VARIANT_ROWS=rows,
        RICCATI=rr.c_source(structure, cfg.steps),
    )
    # The id covers everything but itself: CasADi's code, the hooks, the API and its tables.
    body_id = hashlib.sha256((src + api).encode()).hexdigest()[:16]
    src += fill(api, ID=body_id)
    header = fill(HEADER, NNZ_H=nnz_h, NNZ_J=nnz_j)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out_dir / f"{NAME}.c", src)
    write_text_atomic(out_dir / f"{NAME}.h", header)
    return {
        "manifest_id": body_id,
        "c_sha256": hashlib.sha256(src.encode()).hexdigest(),
        "method": "sqpmethod (exact Hessian + regularisation, L1-merit line search) + qrqp; "
        "RTI: qrqp on the Gauss-Newton Hessian, one QP per number of obstacle slots in use, "
        "with or without the hazard half-planes",
        "options": dict(cfg.sqp),
        # w = scale * w_fast, block by block (blocks not named have scale 1).
        "variable_scale": {"thrusts": cfg.thrust_scale_n},
        "nnz_h": nnz_h,
        "nnz_jac_g": nnz_j,
        "qp_sizes": {
            f"{v.slots}{'h' if v.halfplanes else ''}": [len(v.w_index), len(v.g_index)]
            for v in variants
        },
    }
