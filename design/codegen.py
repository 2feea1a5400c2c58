"""Code generation: the OCP -> a complete Ipopt solver in C, a small header and a manifest.

``make codegen`` runs :func:`generate` and writes, into ``generated/``:

* ``seadrone_mpc.c``  CasADi's generated solver (its own runtime embedded) followed by the
  small ``seadrone_mpc_*`` API below;
* ``seadrone_mpc.h``  that API, in plain C types only, which is also what cffi reads;
* ``manifest.json``   the contract between the stages: dimensions, variable and parameter
  layout, weights, option sets, casadi version and a hash of the C file.

CasADi freezes Ipopt options into the C file. Cold and warm solves want different options
(see ``mpc.toml``); instead of generating the 3 MB solver twice, the cold options go through
CasADi and two small hooks are spliced into CasADi's Ipopt runtime: one adds the warm options
after CasADi's own when warm mode is selected (Ipopt lets a later value override an earlier
one), and one records Ipopt's iteration count and return status, which CasADi's generated
code does not return. The splice points are checked to occur exactly once, so a CasADi
upgrade that moves them fails loudly here instead of producing a solver without them.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import casadi as ca

from seadrone.design import model as vm
from seadrone.design.c_source import fill, splice
from seadrone.design.codegen_fast import generate_fast
from seadrone.design.ocp import (
    INERT_HALFPLANE,
    NHP,
    NOBS,
    NREF,
    WEIGHT_NAMES,
    OcpConfig,
    build_nlp,
    load_config,
)
from seadrone.firmware_bridge.vessel.profile import (
    DEFAULT_PROFILE,
    MODEL_PARAMETER_NAMES,
    load_profile,
)
from seadrone.firmware_bridge.vessel.settings import write_text_atomic
from seadrone.generated import GENERATED_DIR

NAME = "seadrone_mpc"
KKT_LDL_SOURCE = Path(__file__).with_name("kkt_ldl.c")  # spliced into the hooks
CASADI_FUNCTION = "mpc_ipopt"  # must not collide with CasADi's "seadrone_mpc_" prefix
STATE_NAMES = ("x", "y", "yaw", "u", "v", "r")
THRUST_NAMES = ("port", "starboard")


def ipopt_options(cfg: OcpConfig) -> dict[str, Any]:
    """Options for CasADi's nlpsol (the cold set; warm extras are spliced in)."""
    opts: dict[str, Any] = {
        f"ipopt.{k}": v for k, v in {**cfg.ipopt_common, **cfg.ipopt_cold}.items()
    }
    opts["print_time"] = False
    # Without error_on_fail the generated function returns 0 even when Ipopt fails.
    opts["error_on_fail"] = True
    return opts


def build_solver(cfg: OcpConfig, name: str = CASADI_FUNCTION, **extra: Any) -> ca.Function:
    nlp, _ = build_nlp(cfg)
    opts = ipopt_options(cfg)
    opts.update(extra)
    return ca.nlpsol(name, "ipopt", nlp, opts)


def _c_option(call_target: str, key: str, value: Any) -> str:
    if isinstance(value, bool):
        raise TypeError(f"ipopt option {key}: use 'yes'/'no', not a boolean")
    if isinstance(value, int):
        return f'  AddIpoptIntOption({call_target}, "{key}", {value});'
    if isinstance(value, float):
        return f'  AddIpoptNumOption({call_target}, "{key}", {value!r});'
    return f'  AddIpoptStrOption({call_target}, "{key}", "{value}");'


#: CasADi's per-call problem creation and solve call, replaced by the kept, reduced problem.
CASADI_CREATE = """  d->ipopt = CreateIpoptProblem(
                p_nlp->nx, (double *) d_nlp->lbz, (double *) d_nlp->ubz,
                p_nlp->ng, (double *) d_nlp->lbz+p_nlp->nx,
                           (double *) d_nlp->ubz+p_nlp->nx,
                p->nnz_a, p->nnz_h, 0,
                p->eval_f, p->eval_g, p->eval_grad_f,
                p->eval_jac_g, p->eval_h);
"""
CASADI_SOLVE = (
    "  d->status = IpoptSolve(d->ipopt, d_nlp->z, d_nlp->z + p_nlp->nx, &d_nlp->objective,"
    " d_nlp->lam+p_nlp->nx, d->z_L, d->z_U, d);\n"
)

HOOKS_PRELUDE = """
/* ---- seadrone: hooks spliced into CasADi's Ipopt runtime (see design/codegen.py) ---- */
#include <time.h>
static int seadrone_warm_mode = 0;
static int seadrone_iterations = -1;
static int seadrone_ipopt_status = -100;
/* The solve's deadline on CLOCK_MONOTONIC (s; 0 = none), set per call from the time left
   in the control period: the callback stops Ipopt once it has passed (User_Requested_Stop),
   in Ipopt 3.11 and 3.14 alike (3.11 has no max_wall_time; max_cpu_time counts CPU, not
   the wall time the period is made of). */
static double seadrone_deadline_s = 0.0;
static int seadrone_deadline_hit = 0;
static double seadrone_monotonic_s(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double) t.tv_sec + 1e-9 * (double) t.tv_nsec;
}
static bool seadrone_intermediate_cb(ipindex alg_mod, ipindex iter_count, ipnumber obj_value,
    ipnumber inf_pr, ipnumber inf_du, ipnumber mu, ipnumber d_norm,
    ipnumber regularization_size, ipnumber alpha_du, ipnumber alpha_pr, ipindex ls_trials,
    UserDataPtr user_data) {
  seadrone_iterations = (int) iter_count;
  if (seadrone_deadline_s > 0.0 && seadrone_monotonic_s() > seadrone_deadline_s) {
    seadrone_deadline_hit = 1;
    return false;
  }
  return true;
}
@KKT_LDL@
/* The structured factorisation registered with this Ipopt (1), or not available (0: the
   warm solve stays on MUMPS). 3.11 (Debian bookworm): its linear-solver loader's
   LSL_setMA27; 3.14: Ma27TSolverInterface::SetFunctions (a static C++ member: C calling
   convention, its mangled name). Weak, so a libipopt without them loads all the same. */
#ifdef SEADRONE_IPOPT311_COMPAT_H
extern void LSL_setMA27(void* ma27ad, void* ma27bd, void* ma27cd, void* ma27id)
    __attribute__((weak));
static int seadrone_kkt_register(void) {
  if (!LSL_setMA27) return 0;
  LSL_setMA27((void*) seadrone_ma27ad, (void*) seadrone_ma27bd, (void*) seadrone_ma27cd,
              (void*) seadrone_ma27id);
  return 1;
}
#else
#define SEADRONE_MA27_SETFUNCTIONS \
  _ZN5Ipopt20Ma27TSolverInterface12SetFunctionsEPFvPiS1_PKiS3_S1_S1_S1_S1_S1_S1_S1_PdS1_S4_EPFvS1_S1_S3_S3_S4_S1_S1_S1_S1_S1_S1_S1_S1_S4_S1_EPFvS1_S4_S1_S1_S1_S4_S1_S4_S1_S1_S1_S1_EPFvS1_S4_E
extern void SEADRONE_MA27_SETFUNCTIONS(void* ma27a, void* ma27b, void* ma27c, void* ma27i)
    __attribute__((weak));
static int seadrone_kkt_register(void) {
  if (!SEADRONE_MA27_SETFUNCTIONS) return 0;
  SEADRONE_MA27_SETFUNCTIONS((void*) seadrone_ma27ad, (void*) seadrone_ma27bd,
                             (void*) seadrone_ma27cd, (void*) seadrone_ma27id);
  return 1;
}
#endif
static int seadrone_kkt_in_use = 0; /* the last warm solve factorised with it */
static void seadrone_add_warm_options(IpoptProblem ipopt) {
  if (!seadrone_warm_mode) return;
@WARM@
  seadrone_kkt_in_use = seadrone_kkt_register();
  if (seadrone_kkt_in_use) {
@WARM_KKT@
  }
}
/* ---- seadrone: the problem a warm solve's Ipopt sees, kept across calls (issue 18) ----
   CasADi's code creates the Ipopt problem on every call and hands it every variable and row.
   For a warm solve (every control step but the first and a retry) a problem is created
   once per set of bounds and kept: IpoptSolve runs again on it (no option registration, no
   problem construction per call). A cold solve keeps CasADi's own problem, as it was.
   And it holds only what can move: variables whose bounds are equal (the slacks of unused
   obstacle slots and hazard nodes) are left out, as Ipopt's fixed_variable_treatment
   make_parameter would leave them out, and so are rows without a bound (the separation rows
   of unused slots, unused half-planes), which Ipopt would otherwise carry as free
   inequalities with a slack each, in the KKT matrix MUMPS factorises at every iteration.
   The callbacks expand to CasADi's full vectors, call CasADi's own callbacks and gather
   back. Fixed variables keep their bound value; a left-out row's multiplier is 0, as is a
   fixed variable's (what Ipopt 3.11 reports for them). */
#include <stdlib.h>
#include <string.h>
#define SEADRONE_KEPT_PROBLEMS 6
#define SEADRONE_INF_BOUND 1e19 /* Ipopt's nlp_lower/upper_bound_inf */
struct seadrone_kept {
  int in_use, warm;
  unsigned long last_used;
  double* bounds;            /* lbz, ubz as given (2 (nx + ng)): the key */
  ipindex n, m, nnz_a, nnz_h;
  ipindex *xi, *gi, *ai, *hi; /* kept entry -> CasADi's index */
  ipindex *a_row, *a_col, *h_row, *h_col;
  double *x_l, *x_u, *g_l, *g_u;
  IpoptProblem ipopt;
};
static struct seadrone_kept seadrone_kept[SEADRONE_KEPT_PROBLEMS];
static unsigned long seadrone_clock = 0;
static struct seadrone_kept* seadrone_now = 0;
static int seadrone_kept_solve = 0; /* this call runs on a kept problem (else CasADi's own) */
/* Full-size work vectors (CasADi's sizes), allocated once. */
static double *seadrone_x, *seadrone_buf, *seadrone_lam, *seadrone_jac, *seadrone_hess;
static double *seadrone_xr, *seadrone_gr, *seadrone_lgr, *seadrone_zlr, *seadrone_zur;

static void seadrone_expand(const struct seadrone_kept* k, const ipnumber* x) {
  for (ipindex i = 0; i < k->n; ++i) seadrone_x[k->xi[i]] = x[i];
}
static bool seadrone_f(ipindex n, ipnumber* x, bool new_x, ipnumber* obj, UserDataPtr ud) {
  struct casadi_ipopt_data* d = (struct casadi_ipopt_data*) ud;
  seadrone_expand(seadrone_now, x);
  return d->prob->eval_f(d->prob->nlp->nx, seadrone_x, new_x, obj, ud);
}
static bool seadrone_grad_f(ipindex n, ipnumber* x, bool new_x, ipnumber* grad, UserDataPtr ud) {
  struct casadi_ipopt_data* d = (struct casadi_ipopt_data*) ud;
  const struct seadrone_kept* k = seadrone_now;
  seadrone_expand(k, x);
  if (!d->prob->eval_grad_f(d->prob->nlp->nx, seadrone_x, new_x, seadrone_buf, ud)) return false;
  for (ipindex i = 0; i < k->n; ++i) grad[i] = seadrone_buf[k->xi[i]];
  return true;
}
static bool seadrone_g(ipindex n, ipnumber* x, bool new_x, ipindex m, ipnumber* g, UserDataPtr ud) {
  struct casadi_ipopt_data* d = (struct casadi_ipopt_data*) ud;
  const struct seadrone_kept* k = seadrone_now;
  seadrone_expand(k, x);
  if (!d->prob->eval_g(d->prob->nlp->nx, seadrone_x, new_x, d->prob->nlp->ng, seadrone_buf, ud))
    return false;
  for (ipindex i = 0; i < k->m; ++i) g[i] = seadrone_buf[k->gi[i]];
  return true;
}
static bool seadrone_jac_g(ipindex n, ipnumber* x, bool new_x, ipindex m, ipindex nele,
                           ipindex* i_row, ipindex* j_col, ipnumber* values, UserDataPtr ud) {
  struct casadi_ipopt_data* d = (struct casadi_ipopt_data*) ud;
  const struct seadrone_kept* k = seadrone_now;
  if (!values) {
    memcpy(i_row, k->a_row, sizeof(ipindex) * k->nnz_a);
    memcpy(j_col, k->a_col, sizeof(ipindex) * k->nnz_a);
    return true;
  }
  seadrone_expand(k, x);
  if (!d->prob->eval_jac_g(d->prob->nlp->nx, seadrone_x, new_x, d->prob->nlp->ng,
                           d->prob->nnz_a, 0, 0, seadrone_jac, ud))
    return false;
  for (ipindex i = 0; i < k->nnz_a; ++i) values[i] = seadrone_jac[k->ai[i]];
  return true;
}
static bool seadrone_h(ipindex n, ipnumber* x, bool new_x, ipnumber obj_factor, ipindex m,
                       ipnumber* lambda, bool new_lambda, ipindex nele, ipindex* i_row,
                       ipindex* j_col, ipnumber* values, UserDataPtr ud) {
  struct casadi_ipopt_data* d = (struct casadi_ipopt_data*) ud;
  const struct seadrone_kept* k = seadrone_now;
  if (!values) {
    memcpy(i_row, k->h_row, sizeof(ipindex) * k->nnz_h);
    memcpy(j_col, k->h_col, sizeof(ipindex) * k->nnz_h);
    return true;
  }
  seadrone_expand(k, x);
  for (ipindex i = 0; i < k->m; ++i) seadrone_lam[k->gi[i]] = lambda[i];
  if (!d->prob->eval_h(d->prob->nlp->nx, seadrone_x, new_x, obj_factor, d->prob->nlp->ng,
                       seadrone_lam, new_lambda, d->prob->nnz_h, 0, 0, seadrone_hess, ud))
    return false;
  for (ipindex i = 0; i < k->nnz_h; ++i) values[i] = seadrone_hess[k->hi[i]];
  return true;
}

static void seadrone_forget(struct seadrone_kept* k) {
  if (!k->in_use) return;
  FreeIpoptProblem(k->ipopt);
  free(k->bounds); free(k->xi); free(k->gi); free(k->ai); free(k->hi);
  free(k->a_row); free(k->a_col); free(k->h_row); free(k->h_col);
  free(k->x_l); free(k->x_u); free(k->g_l); free(k->g_u);
  memset(k, 0, sizeof *k);
}

/* The kept problem for these bounds and this option set, made if there is none (the least
   recently used one is replaced). NULL when out of memory or Ipopt refuses the problem. */
static IpoptProblem seadrone_problem(struct casadi_ipopt_data* d) {
  const struct casadi_ipopt_prob* p = d->prob;
  const struct casadi_nlpsol_prob* p_nlp = p->nlp;
  const struct casadi_nlpsol_data* d_nlp = d->nlp;
  casadi_int nx = p_nlp->nx, ng = p_nlp->ng, nz = nx + ng;
  struct seadrone_kept* k = 0;
  struct seadrone_kept* oldest = &seadrone_kept[0];
  ipindex *x_at, *g_at;
  casadi_int i, cc, el;
  if (!seadrone_x) {
    seadrone_x = malloc(sizeof(double) * nx);
    seadrone_buf = malloc(sizeof(double) * (nx > ng ? nx : ng));
    seadrone_lam = calloc(ng ? ng : 1, sizeof(double));
    seadrone_jac = malloc(sizeof(double) * (p->nnz_a ? p->nnz_a : 1));
    seadrone_hess = malloc(sizeof(double) * (p->nnz_h ? p->nnz_h : 1));
    seadrone_xr = malloc(sizeof(double) * nx);
    seadrone_zlr = malloc(sizeof(double) * nx);
    seadrone_zur = malloc(sizeof(double) * nx);
    seadrone_gr = malloc(sizeof(double) * (ng ? ng : 1));
    seadrone_lgr = malloc(sizeof(double) * (ng ? ng : 1));
    if (!seadrone_x || !seadrone_buf || !seadrone_lam || !seadrone_jac || !seadrone_hess ||
        !seadrone_xr || !seadrone_zlr || !seadrone_zur || !seadrone_gr || !seadrone_lgr)
      return 0;
  }
  seadrone_clock++;
  for (i = 0; i < SEADRONE_KEPT_PROBLEMS; ++i) {
    struct seadrone_kept* c = &seadrone_kept[i];
    if (c->in_use && c->warm == seadrone_warm_mode &&
        memcmp(c->bounds, d_nlp->lbz, sizeof(double) * nz) == 0 &&
        memcmp(c->bounds + nz, d_nlp->ubz, sizeof(double) * nz) == 0) {
      c->last_used = seadrone_clock;
      seadrone_now = c;
      return c->ipopt;
    }
    if (!c->in_use || (oldest->in_use && c->last_used < oldest->last_used)) oldest = c;
  }
  k = oldest;
  seadrone_forget(k);
  k->bounds = malloc(sizeof(double) * 2 * nz);
  k->xi = malloc(sizeof(ipindex) * nx);
  k->gi = malloc(sizeof(ipindex) * (ng ? ng : 1));
  x_at = malloc(sizeof(ipindex) * nx);
  g_at = malloc(sizeof(ipindex) * (ng ? ng : 1));
  if (!k->bounds || !k->xi || !k->gi || !x_at || !g_at) {
    free(x_at); free(g_at); k->in_use = 1; k->ipopt = 0; seadrone_forget(k);
    return 0;
  }
  memcpy(k->bounds, d_nlp->lbz, sizeof(double) * nz);
  memcpy(k->bounds + nz, d_nlp->ubz, sizeof(double) * nz);
  k->n = 0;
  for (i = 0; i < nx; ++i) {
    x_at[i] = -1;
    if (d_nlp->lbz[i] != d_nlp->ubz[i]) { x_at[i] = k->n; k->xi[k->n++] = (ipindex) i; }
  }
  k->m = 0;
  for (i = 0; i < ng; ++i) {
    double lo = d_nlp->lbz[nx + i], hi = d_nlp->ubz[nx + i];
    g_at[i] = -1;
    if (lo > -SEADRONE_INF_BOUND || hi < SEADRONE_INF_BOUND) {
      g_at[i] = k->m; k->gi[k->m++] = (ipindex) i;
    }
  }
  k->ai = malloc(sizeof(ipindex) * (p->nnz_a ? p->nnz_a : 1));
  k->a_row = malloc(sizeof(ipindex) * (p->nnz_a ? p->nnz_a : 1));
  k->a_col = malloc(sizeof(ipindex) * (p->nnz_a ? p->nnz_a : 1));
  k->hi = malloc(sizeof(ipindex) * (p->nnz_h ? p->nnz_h : 1));
  k->h_row = malloc(sizeof(ipindex) * (p->nnz_h ? p->nnz_h : 1));
  k->h_col = malloc(sizeof(ipindex) * (p->nnz_h ? p->nnz_h : 1));
  k->x_l = malloc(sizeof(double) * (k->n ? k->n : 1));
  k->x_u = malloc(sizeof(double) * (k->n ? k->n : 1));
  k->g_l = malloc(sizeof(double) * (k->m ? k->m : 1));
  k->g_u = malloc(sizeof(double) * (k->m ? k->m : 1));
  k->in_use = 1;
  k->ipopt = 0;
  if (!k->ai || !k->a_row || !k->a_col || !k->hi || !k->h_row || !k->h_col || !k->x_l ||
      !k->x_u || !k->g_l || !k->g_u) {
    free(x_at); free(g_at); seadrone_forget(k);
    return 0;
  }
  /* CasADi's sparsity patterns are compressed columns: column = variable (Jacobian) or
     the Hessian's column; the same order as casadi_ipopt_sparsity. */
  k->nnz_a = 0;
  {
    const casadi_int* sp = p->sp_a;
    const casadi_int* colind = sp + 2;
    const casadi_int* row = colind + sp[1] + 1;
    for (cc = 0; cc < sp[1]; ++cc)
      for (el = colind[cc]; el < colind[cc + 1]; ++el)
        if (g_at[row[el]] >= 0 && x_at[cc] >= 0) {
          k->ai[k->nnz_a] = (ipindex) el;
          k->a_row[k->nnz_a] = g_at[row[el]];
          k->a_col[k->nnz_a] = x_at[cc];
          k->nnz_a++;
        }
  }
  k->nnz_h = 0;
  if (p->sp_h) {
    const casadi_int* sp = p->sp_h;
    const casadi_int* colind = sp + 2;
    const casadi_int* row = colind + sp[1] + 1;
    for (cc = 0; cc < sp[1]; ++cc)
      for (el = colind[cc]; el < colind[cc + 1]; ++el)
        if (x_at[row[el]] >= 0 && x_at[cc] >= 0) {
          k->hi[k->nnz_h] = (ipindex) el;
          k->h_row[k->nnz_h] = x_at[row[el]];
          k->h_col[k->nnz_h] = x_at[cc];
          k->nnz_h++;
        }
  }
  for (i = 0; i < k->n; ++i) {
    k->x_l[i] = d_nlp->lbz[k->xi[i]];
    k->x_u[i] = d_nlp->ubz[k->xi[i]];
  }
  for (i = 0; i < k->m; ++i) {
    k->g_l[i] = d_nlp->lbz[nx + k->gi[i]];
    k->g_u[i] = d_nlp->ubz[nx + k->gi[i]];
  }
  free(x_at); free(g_at);
  k->warm = seadrone_warm_mode;
  k->last_used = seadrone_clock;
  k->ipopt = CreateIpoptProblem(k->n, k->x_l, k->x_u, k->m, k->g_l, k->g_u, k->nnz_a,
                                k->nnz_h, 0, seadrone_f, seadrone_g, seadrone_grad_f,
                                seadrone_jac_g, seadrone_h);
  if (!k->ipopt) { seadrone_forget(k); return 0; }
  SetIntermediateCallback(k->ipopt, seadrone_intermediate_cb);
  seadrone_now = k;
  return k->ipopt;
}

/* IpoptSolve on the kept problem, from and into CasADi's full vectors (d->nlp->z: x then g,
   d->nlp->lam: x's multipliers then g's, d->z_L/z_U: the bound multipliers). */
static enum ApplicationReturnStatus seadrone_solve(struct casadi_ipopt_data* d) {
  const struct seadrone_kept* k = seadrone_now;
  struct casadi_nlpsol_data* d_nlp = d->nlp;
  casadi_int nx = d->prob->nlp->nx, ng = d->prob->nlp->ng, i;
  enum ApplicationReturnStatus status;
  if (!d->ipopt || !k) return Insufficient_Memory;
  for (i = 0; i < nx; ++i)  /* a fixed variable sits at its bound, as Ipopt would put it */
    seadrone_x[i] = d_nlp->lbz[i] == d_nlp->ubz[i] ? d_nlp->lbz[i] : d_nlp->z[i];
  for (i = 0; i < k->n; ++i) {
    seadrone_xr[i] = d_nlp->z[k->xi[i]];
    seadrone_zlr[i] = d->z_L[k->xi[i]];
    seadrone_zur[i] = d->z_U[k->xi[i]];
  }
  for (i = 0; i < k->m; ++i) seadrone_lgr[i] = d_nlp->lam[nx + k->gi[i]];
  memset(seadrone_lam, 0, sizeof(double) * ng);
  {  /* the KKT rows' split for the structured factorisation (design/kkt_ldl.c) */
    ipindex n_d = 0;
    for (i = 0; i < k->m; ++i) n_d += k->g_l[i] != k->g_u[i];
    sd_ldl_hint_x = (int) k->n;
    sd_ldl_hint_c = (int) (k->m - n_d);
    sd_ldl_hint_d = (int) n_d;
  }
  status = IpoptSolve(d->ipopt, seadrone_xr, seadrone_gr, &d_nlp->objective, seadrone_lgr,
                      seadrone_zlr, seadrone_zur, d);
  seadrone_expand(k, seadrone_xr);
  memcpy(d_nlp->z, seadrone_x, sizeof(double) * nx);
  memset(d->z_L, 0, sizeof(double) * nx);
  memset(d->z_U, 0, sizeof(double) * nx);
  for (i = 0; i < k->n; ++i) {
    d->z_L[k->xi[i]] = seadrone_zlr[i];
    d->z_U[k->xi[i]] = seadrone_zur[i];
  }
  memset(d_nlp->lam + nx, 0, sizeof(double) * ng);
  for (i = 0; i < k->m; ++i) d_nlp->lam[nx + k->gi[i]] = seadrone_lgr[i];
  /* every row's value at the answer, the left-out ones too */
  if (!d->prob->eval_g(nx, d_nlp->z, true, ng, d_nlp->z + nx, d)) status = Invalid_Number_Detected;
  return status;
}
"""

API_TEMPLATE = """
/* ---- seadrone: the C API (declared in seadrone_mpc.h) ---- */
static const casadi_real* seadrone_arg[@SZ_ARG@];
static casadi_real* seadrone_res[@SZ_RES@];
static casadi_int seadrone_iw[@SZ_IW@];
static casadi_real seadrone_w[@SZ_W@];
static int seadrone_mem = -1;

int seadrone_mpc_solve(int warm, const double* p, const double* w0, const double* lam_w0,
                       const double* lam_g0, const double* lbw, const double* ubw,
                       const double* lbg, const double* ubg, double* w, double* objective,
                       double* g, double* lam_w, double* lam_g) {
  int rc;
  if (seadrone_mem < 0) {
    seadrone_mem = @FN@_checkout();
    if (seadrone_mem < 0) return -1;
  }
  seadrone_warm_mode = warm ? 1 : 0;
  seadrone_iterations = -1;
  seadrone_ipopt_status = -100;
  seadrone_deadline_hit = 0;
  seadrone_arg[0] = w0;
  seadrone_arg[1] = p;
  seadrone_arg[2] = lbw;
  seadrone_arg[3] = ubw;
  seadrone_arg[4] = lbg;
  seadrone_arg[5] = ubg;
  seadrone_arg[6] = lam_w0;
  seadrone_arg[7] = lam_g0;
  seadrone_res[0] = w;
  seadrone_res[1] = objective;
  seadrone_res[2] = g;
  seadrone_res[3] = lam_w;
  seadrone_res[4] = lam_g;
  seadrone_res[5] = 0;
  rc = @FN@(seadrone_arg, seadrone_res, seadrone_iw, seadrone_w, seadrone_mem);
  return rc;
}

int seadrone_mpc_last_iterations(void) { return seadrone_iterations; }
int seadrone_mpc_last_ipopt_status(void) { return seadrone_ipopt_status; }
void seadrone_mpc_set_deadline(double monotonic_s) { seadrone_deadline_s = monotonic_s; }
int seadrone_mpc_last_deadline_hit(void) { return seadrone_deadline_hit; }
int seadrone_mpc_kkt_count(int which) {
  if (which == 5) return seadrone_kkt_in_use;
  return which >= 0 && which < 5 ? (int) seadrone_ldl_stats[which] : -1;
}
int seadrone_mpc_n_w(void) { return SEADRONE_MPC_N_W; }
int seadrone_mpc_n_g(void) { return SEADRONE_MPC_N_G; }
int seadrone_mpc_n_p(void) { return SEADRONE_MPC_N_P; }
const char* seadrone_mpc_manifest_id(void) { return SEADRONE_MPC_MANIFEST_ID; }
"""

HEADER_TEMPLATE = """/* SeaDrone MPC generated solver API. Written by `make codegen`; do not edit.
 *
 * One solver instance per process (work memory is static). Return codes of
 * seadrone_mpc_solve: 0 solved, 1 failed, 2 iteration or time limit, -1 no memory.
 * Arrays: p[N_P], w0/lbw/ubw/w/lam_w0/lam_w[N_W], lbg/ubg/g/lam_g0/lam_g[N_G].
 * This file is read by cffi as it stands: plain C types and integer #defines only.
 */
#define SEADRONE_MPC_N_W @NW@
#define SEADRONE_MPC_N_G @NG@
#define SEADRONE_MPC_N_P @NP@
#define SEADRONE_MPC_HORIZON @N@
#define SEADRONE_MPC_OBSTACLE_SLOTS @K@
#define SEADRONE_MPC_HALFPLANES @H@

int seadrone_mpc_solve(int warm, const double* p, const double* w0, const double* lam_w0,
                       const double* lam_g0, const double* lbw, const double* ubw,
                       const double* lbg, const double* ubg, double* w, double* objective,
                       double* g, double* lam_w, double* lam_g);
int seadrone_mpc_last_iterations(void);
int seadrone_mpc_last_ipopt_status(void);
/* Stop the next solves once CLOCK_MONOTONIC passes monotonic_s (0: no deadline); whether
 * the last solve was stopped so. */
void seadrone_mpc_set_deadline(double monotonic_s);
int seadrone_mpc_last_deadline_hit(void);
/* The warm solves' structured KKT factorisation (design/kkt_ldl.c), counted since load:
 * which = 0 sparse factorisations, 1 dense fallbacks, 2 singular, 3 analyses made,
 * 4 analyses reused; 5: 1 when the last warm solve used it (0: MUMPS). */
int seadrone_mpc_kkt_count(int which);
int seadrone_mpc_n_w(void);
int seadrone_mpc_n_g(void);
int seadrone_mpc_n_p(void);
const char* seadrone_mpc_manifest_id(void);
"""


def manifest(cfg: OcpConfig, c_sha256: str, fast: dict[str, Any]) -> dict[str, Any]:
    _, lay = build_nlp(cfg)
    profile = load_profile(DEFAULT_PROFILE)
    return {
        "name": NAME,
        "casadi_version": ca.CasadiMeta.version(),
        "solver": "ipopt",
        "horizon": {"steps": cfg.steps, "step_s": cfg.step_s, "rk4_substeps": cfg.rk4_substeps},
        "obstacle_slots": cfg.obstacle_slots,
        "halfplanes": cfg.halfplanes,
        "dimensions": {"n_w": lay.n_w, "n_g": lay.n_g, "n_p": lay.n_p, "nx": vm.NX, "nu": vm.NU},
        "state_names": list(STATE_NAMES),
        "state_units": ["m", "m", "rad", "m/s", "m/s", "rad/s"],
        "thrust_names": list(THRUST_NAMES),
        "variables": {k: list(v) for k, v in lay.variable_offsets().items()},
        "constraints": {k: list(v) for k, v in lay.constraint_offsets().items()},
        "parameters": {k: list(v) for k, v in lay.offsets().items()},
        "reference_fields": ["x_m", "y_m", "yaw_rad", "u_m_s"],
        "obstacle_fields": ["x_m", "y_m", "vx_m_s", "vy_m_s", "clearance_m"],
        "n_reference_fields": NREF,
        "n_obstacle_fields": NOBS,
        "halfplane_fields": ["n_x", "n_y", "offset_m"],
        "n_halfplane_fields": NHP,
        "inert_halfplane": list(INERT_HALFPLANE),
        "model_parameters": list(MODEL_PARAMETER_NAMES),
        "weights": {n: cfg.weights[n] for n in WEIGHT_NAMES},
        "thrust_scale_n": cfg.thrust_scale_n,
        "ipopt_options": {
            "common": cfg.ipopt_common,
            "cold": cfg.ipopt_cold,
            "warm": cfg.ipopt_warm,
            "warm_kkt": cfg.ipopt_warm_kkt,
            "frozen_by_casadi": {"linear_solver": "mumps"},
        },
        "return_codes": {"0": "solved", "1": "failed", "2": "iteration or time limit"},
        "default_profile": {"name": profile.name, "model": profile.model_vector().tolist()},
        "c_sha256": c_sha256,
        "fast_solver": fast,
    }


def generate(out_dir: Path = GENERATED_DIR, cfg: OcpConfig | None = None) -> dict[str, Path]:
    """Write the C solver, header and manifest into ``out_dir`` (atomically, file by file)."""
    cfg = cfg or load_config()
    _, lay = build_nlp(cfg)
    solver = build_solver(cfg)
    with tempfile.TemporaryDirectory() as tmp:
        cwd = Path.cwd()
        try:
            os.chdir(tmp)
            cg = ca.CodeGenerator(f"{NAME}.c", {"with_header": False})
            cg.add(solver)
            cg.generate()
        finally:
            os.chdir(cwd)
        src = (Path(tmp) / f"{NAME}.c").read_text(encoding="utf-8")

    warm = "\n".join(_c_option("ipopt", k, v) for k, v in cfg.ipopt_warm.items())
    warm_kkt = "\n".join(_c_option("ipopt", k, v) for k, v in cfg.ipopt_warm_kkt.items())
    prelude = fill(
        HOOKS_PRELUDE,
        KKT_LDL=KKT_LDL_SOURCE.read_text(encoding="utf-8"),
        WARM=warm,
        WARM_KKT=warm_kkt,
    )
    src = splice(src, "void casadi_ipopt_presolve(", prelude + "\nvoid casadi_ipopt_presolve(")
    # A warm solve's problem: kept across calls, without fixed variables and free rows
    # (seadrone_problem / seadrone_solve in HOOKS_PRELUDE). A cold solve keeps CasADi's own.
    src = splice(
        src,
        CASADI_CREATE,
        "  seadrone_kept_solve = 0;\n  if (seadrone_warm_mode) {\n"
        "    d->ipopt = seadrone_problem(d);\n    seadrone_kept_solve = d->ipopt != 0;\n  }\n"
        "  if (!seadrone_kept_solve) {\n"
        + CASADI_CREATE
        + "  SetIntermediateCallback(d->ipopt, seadrone_intermediate_cb);\n  }\n",
    )
    src = splice(
        src,
        CASADI_SOLVE,
        "  if (seadrone_kept_solve) {\n    d->status = seadrone_solve(d);\n  } else {\n"
        + CASADI_SOLVE
        + "  }\n",
    )
    # Warm options must come after CasADi's AddIpopt*Option calls, which follow presolve.
    src = splice(
        src,
        '  AddIpoptStrOption(d->ipopt, "linear_solver","mumps");\n  casadi_ipopt_solve(d);',
        '  AddIpoptStrOption(d->ipopt, "linear_solver","mumps");\n'
        "  seadrone_add_warm_options(d->ipopt);\n"
        "  casadi_ipopt_solve(d);",
    )
    src = splice(  # a warm solve's problem is kept (seadrone_problem), not freed
        src,
        "  FreeIpoptProblem(d->ipopt);\n",
        "  seadrone_ipopt_status = (int) d->status;\n"
        "  if (!seadrone_kept_solve) FreeIpoptProblem(d->ipopt);\n",
    )
    dims = dict(
        NW=lay.n_w, NG=lay.n_g, NP=lay.n_p, N=cfg.steps, K=cfg.obstacle_slots, H=cfg.halfplanes
    )
    header = fill(HEADER_TEMPLATE, **dims)
    body_hash = hashlib.sha256(src.encode()).hexdigest()[:16]
    src += "\n" + "".join(
        f"#define SEADRONE_MPC_{name} {dims[key]}\n"
        for name, key in (("N_W", "NW"), ("N_G", "NG"), ("N_P", "NP"))
    )
    src += f'#define SEADRONE_MPC_MANIFEST_ID "{body_hash}"\n'
    src += fill(
        API_TEMPLATE,
        FN=CASADI_FUNCTION,
        SZ_ARG=solver.sz_arg(),
        SZ_RES=solver.sz_res(),
        SZ_IW=max(1, solver.sz_iw()),
        SZ_W=solver.sz_w(),
    )
    c_sha = hashlib.sha256(src.encode()).hexdigest()

    fast = generate_fast(out_dir, cfg)
    man = manifest(cfg, c_sha, fast)
    man["manifest_id"] = body_hash
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "c": out_dir / f"{NAME}.c",
        "h": out_dir / f"{NAME}.h",
        "sqp_c": out_dir / "seadrone_sqp.c",
        "sqp_h": out_dir / "seadrone_sqp.h",
        "manifest": out_dir / "manifest.json",
    }
    write_text_atomic(paths["c"], src)
    write_text_atomic(paths["h"], header)
    write_text_atomic(paths["manifest"], json.dumps(man, indent=2, sort_keys=False) + "\n")
    return paths


def main() -> int:
    paths = generate()
    for p in paths.values():
        print(f"wrote {p} ({p.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
