"""Code generation of the fast solver: the same OCP as ``codegen.py``, as plain C + libm.

``generated/seadrone_sqp.c`` holds three CasADi functions and a small ``seadrone_sqp_*`` /
``seadrone_rti_*`` API (declared in ``generated/seadrone_sqp.h``):

* ``mpc_sqp``   CasADi's ``sqpmethod`` (exact Hessian of the Lagrangian, L1-merit line
  search) with the ``qrqp`` active-set QP solver: the full-convergence mode. Two splices make
  its iteration cap a run-time argument and report whether it stopped on its tolerances
  (CasADi's generated sqpmethod returns 0 either way).
* ``rti_data``  at a linearisation point: the Gauss-Newton Hessian 2 J_r' J_r of the cost's
  residuals (convex by construction; the exact one is not, through the heading term and the
  constraints' curvature), the cost gradient, the constraint Jacobian and values.
* ``rti_qp``    ``qrqp`` on that QP: the real-time-iteration feedback step.

qrqp was chosen over the other QP methods CasADi can generate (``osqp`` needs its own
library; ``qpoases`` is not code-generated): it emits self-contained C, handles the sparse
KKT system directly and warm-starts from the previous active set.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path
from typing import Any

import casadi as ca

from seadrone.generated import GENERATED_DIR

from .codegen import _fill, _splice, _write_atomic
from .ocp import OcpConfig, build_gauss_newton, load_config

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
    }


def sqp_options(cfg: OcpConfig) -> dict[str, Any]:
    return {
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
    }


def build_functions(cfg: OcpConfig) -> tuple[ca.Function, ca.Function, ca.Function]:
    nlp, r, _ = build_gauss_newton(cfg)
    sqp = ca.nlpsol("mpc_sqp", "sqpmethod", nlp, sqp_options(cfg))
    w, p = nlp["x"], nlp["p"]
    Jr = ca.jacobian(r, w)
    H = 2 * ca.mtimes(Jr.T, Jr)
    grad = ca.gradient(nlp["f"], w)
    Jg = ca.jacobian(nlp["g"], w)
    data = ca.Function(
        "rti_data", [w, p], [H, grad, Jg, nlp["g"]], ["w", "p"], ["h", "grad", "jac_g", "g"]
    )
    qp = ca.conic("rti_qp", "qrqp", {"h": H.sparsity(), "a": Jg.sparsity()}, qrqp_options(cfg))
    return sqp, data, qp


HOOKS = """
/* ---- seadrone: hooks spliced into CasADi's sqpmethod (see design/codegen_fast.py) ---- */
static int seadrone_sqp_max_iter = @MAXITER@;
static int seadrone_sqp_iterations = 0;
static int seadrone_sqp_converged = 0;
"""

API = """
/* ---- seadrone: the C API (declared in seadrone_sqp.h) ---- */
#define SEADRONE_SQP_MANIFEST_ID "@ID@"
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

int seadrone_rti_qp(const double* h, const double* grad, const double* jac_g,
                    const double* lba, const double* uba, const double* lbx, const double* ubx,
                    const double* dw0, const double* lam_x0, const double* lam_a0, double* dw,
                    double* cost, double* lam_a, double* lam_x) {
  seadrone_arg[0] = h; seadrone_arg[1] = grad; seadrone_arg[2] = jac_g; seadrone_arg[3] = lba;
  seadrone_arg[4] = uba; seadrone_arg[5] = lbx; seadrone_arg[6] = ubx; seadrone_arg[7] = dw0;
  seadrone_arg[8] = lam_x0; seadrone_arg[9] = lam_a0;
  seadrone_res[0] = dw; seadrone_res[1] = cost; seadrone_res[2] = lam_a; seadrone_res[3] = lam_x;
  return rti_qp(seadrone_arg, seadrone_res, seadrone_iw, seadrone_w, 0);
}
int seadrone_rti_nnz_h(void) { return @NNZ_H@; }
int seadrone_rti_nnz_jac_g(void) { return @NNZ_J@; }
const char* seadrone_sqp_manifest_id(void) { return SEADRONE_SQP_MANIFEST_ID; }
"""

HEADER = """/* SeaDrone MPC fast solver API (SQP and real-time iteration), from `make codegen`.
 * Plain C and libm only. One instance per process (static work memory).
 * seadrone_sqp_solve: arrays as seadrone_mpc_solve; returns 0 unless a function evaluation
 * failed; seadrone_sqp_last_converged() says whether it met its tolerances.
 * seadrone_rti_prepare: QP data at w (h[NNZ_H], grad[N_W], jac_g[NNZ_J], g[N_G]).
 * seadrone_rti_qp: solves min 1/2 dw'H dw + grad'dw s.t. lba <= J dw <= uba, lbx <= dw <= ubx.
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
int seadrone_rti_qp(const double* h, const double* grad, const double* jac_g,
                    const double* lba, const double* uba, const double* lbx, const double* ubx,
                    const double* dw0, const double* lam_x0, const double* lam_a0, double* dw,
                    double* cost, double* lam_a, double* lam_x);
int seadrone_rti_nnz_h(void);
int seadrone_rti_nnz_jac_g(void);
const char* seadrone_sqp_manifest_id(void);
/* CasADi's compressed-column sparsity of rti_data's outputs (0 h, 1 grad, 2 jac_g, 3 g):
 * [nrow, ncol, colind[ncol+1], row[nnz]]. */
const long long* rti_data_sparsity_out(long long i);
"""


def generate_fast(out_dir: Path = GENERATED_DIR, cfg: OcpConfig | None = None) -> dict[str, Any]:
    """Write ``seadrone_sqp.c`` and ``.h``; return the manifest section describing them."""
    cfg = cfg or load_config()
    sqp, data, qp = build_functions(cfg)
    with tempfile.TemporaryDirectory() as tmp:
        cwd = Path.cwd()
        try:
            os.chdir(tmp)
            cg = ca.CodeGenerator(f"{NAME}.c", {"with_header": False})
            for f in (sqp, data, qp):
                cg.add(f)
            cg.generate()
        finally:
            os.chdir(cwd)
        src = (Path(tmp) / f"{NAME}.c").read_text(encoding="utf-8")
    max_iter = int(cfg.sqp["max_iter"])
    src = _splice(
        src, "static int casadi_f0(", _fill(HOOKS, MAXITER=max_iter) + "\nstatic int casadi_f0("
    )
    src = _splice(
        src,
        f"    if (iter_count >= {max_iter}) break;",
        "    if (iter_count >= seadrone_sqp_max_iter) break;",
    )
    conv = f"pr_inf < {cfg.sqp['tol_pr']!r} && du_inf < {cfg.sqp['tol_du']!r}) break;"
    conv_c = conv.replace("1e-06", "1e-06").replace("0.0001", "0.0001")
    src = _splice(
        src, conv_c, conv_c.replace(") break;", ") { seadrone_sqp_converged = 1; break; }")
    )
    src = _splice(
        src,
        "    iter_count++;\n",
        "    iter_count++;\n    seadrone_sqp_iterations = (int) iter_count;\n",
    )
    body_id = hashlib.sha256(src.encode()).hexdigest()[:16]
    sizes = [(f.sz_arg(), f.sz_res(), f.sz_iw(), f.sz_w()) for f in (sqp, data, qp)]
    nnz_h = data.sparsity_out(0).nnz()
    nnz_j = data.sparsity_out(2).nnz()
    src += _fill(
        API,
        ID=body_id,
        SZ_ARG=max(s[0] for s in sizes),
        SZ_RES=max(s[1] for s in sizes),
        SZ_IW=max(1, max(s[2] for s in sizes)),
        SZ_W=max(s[3] for s in sizes),
        NNZ_H=nnz_h,
        NNZ_J=nnz_j,
    )
    header = _fill(HEADER, NNZ_H=nnz_h, NNZ_J=nnz_j)
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_atomic(out_dir / f"{NAME}.c", src)
    _write_atomic(out_dir / f"{NAME}.h", header)
    return {
        "manifest_id": body_id,
        "c_sha256": hashlib.sha256(src.encode()).hexdigest(),
        "method": "sqpmethod (exact Hessian, L1-merit line search) + qrqp; RTI: qrqp on the "
        "Gauss-Newton Hessian",
        "options": dict(cfg.sqp),
        "nnz_h": nnz_h,
        "nnz_jac_g": nnz_j,
    }
