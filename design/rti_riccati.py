"""The RTI QP's stage structure, and the structured interior-point QP solver generated for it.

The real-time-iteration QP (``codegen_fast.py``) is a multiple-shooting QP: per node k the
state ``x_k`` (6), per interval the thrust ``u_k`` (2), per node k = 1..N one slack per
obstacle slot and one hazard slack, each in a soft constraint on the node's position only.
Its Gauss-Newton Hessian couples nothing across stages but ``u_k`` with ``u_{k-1}`` (the
thrust-rate term), and its constraint Jacobian is the dynamics' ``x_{k+1} - A_k x_k -
B_k u_k`` plus those position rows. qrqp solves it as a general sparse QP (a 332-row KKT
matrix with one slot in use); this solver works on the stages:

* a primal-dual interior-point method (Mehrotra predictor-corrector), so its cost does not
  depend on how many constraints change from one step to the next (an active-set method's
  does: the hazard rows that move every step made qrqp fail on a fifth of the steps);
* each slack is eliminated in closed form at its node (a 2x2 update of the position block),
  so the Newton system is an unconstrained linear-quadratic problem in ``(x, u)``;
* that problem is solved by a Riccati recursion over the N stages with the state augmented
  by the previous thrust (which carries the thrust-rate coupling): 8 states, 2 inputs;
* rows and slacks that are inert (row unbounded, slack fixed) are skipped when the
  inequalities are listed, so they cost a test each, not a row.

:func:`structure` reads where every nonzero of the Hessian and the Jacobian belongs (in the
layout of ``ocp.ParameterLayout``) and fails the code generation when one belongs nowhere:
the C then never meets a term it does not know about. The C itself is :data:`C_SOURCE`, a
fixed template filled with those index tables.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from seadrone.design.c_source import fill
from seadrone.design.ocp import OcpConfig, ParameterLayout

NX, NU = 6, 2
#: Interior-point iterations before the QP is handed to qrqp instead (a well-posed RTI QP
#: takes 8-15; more means a degenerate or badly scaled one).
MAX_ITER = 40
#: Convergence: linear-constraint residual (m, rad, m/s, scaled thrust), stationarity
#: residual (cost units per variable unit; the slack weights are 1e3), mean complementarity.
#: Near the end an active row's barrier weight is ~lambda^2 / mu (1e15 here) and the
#: Newton steps lose digits: tighter than this, the dual residual stalls at 1e-8..1e-7 on the
#: hazard QPs instead of going down. The answer is then within ~1e-6 of qrqp's.
TOL_PRIMAL = 1e-9
TOL_DUAL = 1e-6
TOL_MU = 1e-9
#: Starting point: each inequality's slack at max(its value at the start, T0), its
#: multiplier LAM0 (measured on the bench scenario's RTI QPs with and without hazard rows:
#: 7.9 and 9.6 iterations on average, against 10.2 and 13.1 with 1 and 1).
T0 = 0.1
LAM0 = 10.0


@dataclass(frozen=True)
class Structure:
    """Index tables (nonzero positions, -1 where structurally zero) for the C template."""

    positions: list[int]  # the state components the node rows act on (x, y)
    x_index: list[list[int]]  # [N+1][NX] variable index of x_k
    u_index: list[list[int]]  # [N][NU]
    h_xx: list[list[list[int]]]  # [N+1][NX][NX] H nonzero
    h_uu: list[list[list[int]]]  # [N][NU][NU]
    h_ux: list[list[list[int]]]  # [N][NU][NX]  (u_k, x_k)
    h_up: list[list[list[int]]]  # [N][NU][NU]  (u_k, u_{k-1}); all -1 for k = 0
    j_a: list[list[list[int]]]  # [N][NX][NX]  row x_{k+1}, column x_k (= -A_k)
    j_b: list[list[list[int]]]  # [N][NX][NU]  (= -B_k)
    groups: int  # slack groups per node: the slots, then the hazard slack
    rows_per_group: int
    g_slack: list[list[int]]  # [N][G] variable index of the group's slack
    g_h: list[list[int]]  # [N][G] H nonzero of its diagonal
    g_nrows: list[list[int]]  # [N][G]
    g_row: list[list[list[int]]]  # [N][G][R] constraint index
    g_js: list[list[list[int]]]  # [N][G][R] Jacobian nonzero of the slack's coefficient
    g_jp: list[list[list[list[int]]]]  # [N][G][R][P] Jacobian nonzeros on the positions


def _nz_map(sp: ca.Sparsity) -> dict[tuple[int, int], int]:
    rows, cols = sp.get_triplet()
    return {(int(r), int(c)): i for i, (r, c) in enumerate(zip(rows, cols, strict=True))}


def structure(cfg: OcpConfig, h: ca.SX, jac: ca.SX) -> Structure:
    """The tables for Hessian ``h`` and Jacobian ``jac`` of the fast problem's QP; raises
    ``RuntimeError`` if a nonzero falls outside the stage structure or a dynamics row's
    coefficient on its own state is not exactly the identity."""
    lay = ParameterLayout.of(cfg)
    n, k_slots, n_hp = cfg.steps, cfg.obstacle_slots, cfg.halfplanes
    vo, co = lay.variable_offsets(), lay.constraint_offsets()
    x0, u0 = vo["states"][0], vo["thrusts"][0]
    s0, z0 = vo["slacks"][0], vo["hazard_slacks"][0]
    r0, q0 = co["separation"][0], co["halfplanes"][0]
    hz, jz = _nz_map(h.sparsity()), _nz_map(jac.sparsity())
    h_used: set[int] = set()
    j_used: set[int] = set()

    def hnz(r: int, c: int) -> int:
        i = hz.get((r, c), -1)
        if i >= 0:
            h_used.add(i)
            h_used.add(hz[(c, r)])  # symmetric: the C reads one of the pair
        return i

    def jnz(r: int, c: int) -> int:
        i = jz.get((r, c), -1)
        if i >= 0:
            j_used.add(i)
        return i

    xi = [[x0 + NX * k + a for a in range(NX)] for k in range(n + 1)]
    ui = [[u0 + NU * k + a for a in range(NU)] for k in range(n)]
    h_xx = [[[hnz(r, c) for c in xi[k]] for r in xi[k]] for k in range(n + 1)]
    h_uu = [[[hnz(r, c) for c in ui[k]] for r in ui[k]] for k in range(n)]
    h_ux = [[[hnz(r, c) for c in xi[k]] for r in ui[k]] for k in range(n)]
    h_up = [[[hnz(r, c) if k else -1 for c in ui[k - 1]] for r in ui[k]] for k in range(n)]
    j_a = [[[jnz(NX * (k + 1) + r, c) for c in xi[k]] for r in range(NX)] for k in range(n)]
    j_b = [[[jnz(NX * (k + 1) + r, c) for c in ui[k]] for r in range(NX)] for k in range(n)]
    # Each dynamics row block has the identity on its own state (x_0's rows fix x_0).
    for k in range(n + 1):
        for r in range(NX):
            for c in range(NX):
                e = jac[NX * k + r, xi[k][c]]
                if not (e.is_zero() if r != c else e.is_one()):
                    raise RuntimeError(f"dynamics row {NX * k + r} is not x_{k} - ...")
                if r == c:
                    jnz(NX * k + r, xi[k][c])
    positions = sorted(
        {c - xi[k][0] for (r, c) in jz if r >= r0 for k in range(1, n + 1) if c in xi[k]}
    )
    groups, rpg = k_slots + 1, max(1, n_hp)
    g_slack, g_h, g_nrows, g_row, g_js, g_jp = [], [], [], [], [], []
    for k in range(1, n + 1):
        slack, hh, nr, rows, js, jp = [], [], [], [], [], []
        for g in range(groups):
            if g < k_slots:
                var, cons = s0 + g + k_slots * (k - 1), [r0 + g + k_slots * (k - 1)]
            else:
                var, cons = z0 + k - 1, [q0 + i + n_hp * (k - 1) for i in range(n_hp)]
            slack.append(var)
            hh.append(hnz(var, var))
            nr.append(len(cons))
            pad = rpg - len(cons)
            rows.append(cons + [-1] * pad)
            js.append([jnz(r, var) for r in cons] + [-1] * pad)
            jp.append(
                [[jnz(r, xi[k][p]) for p in positions] for r in cons]
                + [[-1] * len(positions)] * pad
            )
        g_slack.append(slack)
        g_h.append(hh)
        g_nrows.append(nr)
        g_row.append(rows)
        g_js.append(js)
        g_jp.append(jp)
    if len(h_used) != h.sparsity().nnz():
        raise RuntimeError("the RTI Hessian has nonzeros outside the stage structure")
    if len(j_used) != jac.sparsity().nnz():
        raise RuntimeError("the RTI Jacobian has nonzeros outside the stage structure")
    return Structure(
        positions, xi, ui, h_xx, h_uu, h_ux, h_up, j_a, j_b, groups, rpg,
        g_slack, g_h, g_nrows, g_row, g_js, g_jp,
    )  # fmt: skip


def _c_table(name: str, dims: list[int], values: object) -> str:
    flat: list[int] = []

    def walk(v: object) -> None:
        if isinstance(v, list):
            for e in v:
                walk(e)
        else:
            flat.append(int(v))  # type: ignore[call-overload]

    walk(values)
    shape = "".join(f"[{d}]" for d in dims)
    lines = [",".join(str(v) for v in flat[i : i + 24]) for i in range(0, len(flat), 24)]
    return f"static const int {name}{shape} = {{\n" + ",\n".join(lines) + "};\n"


def c_tables(st: Structure, n: int) -> str:
    g, r, p = st.groups, st.rows_per_group, len(st.positions)
    out = [
        f"#define RIC_N {n}\n#define RIC_NG {g}\n#define RIC_NR {r}\n#define RIC_NP {p}\n",
        _c_table("ric_pos", [p], st.positions),
        _c_table("ric_x", [n + 1, NX], st.x_index),
        _c_table("ric_u", [n, NU], st.u_index),
        _c_table("ric_hxx", [n + 1, NX, NX], st.h_xx),
        _c_table("ric_huu", [n, NU, NU], st.h_uu),
        _c_table("ric_hux", [n, NU, NX], st.h_ux),
        _c_table("ric_hup", [n, NU, NU], st.h_up),
        _c_table("ric_ja", [n, NX, NX], st.j_a),
        _c_table("ric_jb", [n, NX, NU], st.j_b),
        _c_table("ric_gs", [n, g], st.g_slack),
        _c_table("ric_gh", [n, g], st.g_h),
        _c_table("ric_gnr", [n, g], st.g_nrows),
        _c_table("ric_grow", [n, g, r], st.g_row),
        _c_table("ric_gjs", [n, g, r], st.g_js),
        _c_table("ric_gjp", [n, g, r, p], st.g_jp),
    ]
    return "".join(out)


C_SOURCE = r"""
/* ---- seadrone: structured interior-point QP for RTI (design/rti_riccati.py) ----
 * min 1/2 dw'H dw + grad'dw  s.t.  lba <= J dw <= uba, lbx <= dw <= ubx, on the stages:
 * Mehrotra predictor-corrector; per Newton system each slack is eliminated at its node and
 * the rest is a Riccati recursion over (x_k, u_{k-1}) with input u_k. */
@TABLES@
/* Small fixed-size loops: gcc's -O3 unrolls and schedules them (35 % fewer instructions
 * than -O2 on the bench's QPs, the same arithmetic: no reassociation without -ffast-math). */
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC push_options
#pragma GCC optimize("O3")
#endif
#define RIC_NX 6
#define RIC_NU 2
#define RIC_NA 8
#define RIC_NDYN (RIC_NX * (RIC_N + 1))
#define RIC_MAXI (RIC_N * (2 * RIC_NU + RIC_NG * (2 + 2 * RIC_NR)))
#define RIC_MAX_ITER @MAX_ITER@
#define RIC_TOL_PRIMAL @TOL_PRIMAL@
#define RIC_TOL_DUAL @TOL_DUAL@
#define RIC_TOL_MU @TOL_MU@
#define RIC_TAU 0.995
#define RIC_T0 @T0@
#define RIC_LAM0 @LAM0@

enum { RIC_BOUND = 0, RIC_ROW = 1 };
struct ric_ineq {
  int kind, node, var, group, r; /* node: stage (bound) or node 1..N (row); r: row of the group */
  double sign, bound;            /* c = sign * (J.y - bound) >= 0 */
};
static struct ric_ineq ric_in[RIC_MAXI];
static int ric_m, ric_iterations;
static double ric_t[RIC_MAXI], ric_lam[RIC_MAXI], ric_rp[RIC_MAXI], ric_rc[RIC_MAXI];
static double ric_dt[RIC_MAXI], ric_dl[RIC_MAXI], ric_dta[RIC_MAXI], ric_dla[RIC_MAXI];
static double ric_y[SEADRONE_N_W], ric_dy[SEADRONE_N_W], ric_rd[SEADRONE_N_W], ric_q[SEADRONE_N_W];
static double ric_nu[RIC_NDYN];
static char ric_fixed[SEADRONE_N_W];
static double ric_A[RIC_N][RIC_NX][RIC_NX], ric_B[RIC_N][RIC_NX][RIC_NU];
static double ric_Q[RIC_N + 1][RIC_NX][RIC_NX], ric_R[RIC_N][RIC_NU][RIC_NU];
static double ric_gd[RIC_N][RIC_NG], ric_gv[RIC_N][RIC_NG][RIC_NP];
static double ric_gw[RIC_N][RIC_NG][2 * RIC_NR], ric_ga[RIC_N][RIC_NG][2 * RIC_NR][RIC_NP];
static int ric_gn[RIC_N][RIC_NG];
static double ric_L[RIC_N + 1][RIC_NA][RIC_NA], ric_L21[RIC_N][RIC_NA][RIC_NU];
static double ric_L11[RIC_N][RIC_NU][RIC_NU], ric_Wp[RIC_N][RIC_NU];
static double ric_pv[RIC_N + 1][RIC_NA], ric_kf[RIC_N][RIC_NU];
static const double *ric_h, *ric_g, *ric_jac;

static double ric_hv(int i) { return i >= 0 ? ric_h[i] : 0.0; }
static double ric_jv(int i) { return i >= 0 ? ric_jac[i] : 0.0; }

/* sign * (J . v) of inequality e: its constraint's gradient applied to v */
static double ric_dot(const struct ric_ineq* e, const double* v) {
  double s;
  int p, k, g, r;
  if (e->kind == RIC_BOUND) return e->sign * v[e->var];
  k = e->node - 1; g = e->group; r = e->r;
  s = ric_jv(ric_gjs[k][g][r]) * v[e->var];
  for (p = 0; p < RIC_NP; ++p) s += ric_jv(ric_gjp[k][g][r][p]) * v[ric_x[e->node][ric_pos[p]]];
  return e->sign * s;
}

/* v += a * (gradient of e's constraint) */
static void ric_axpy(const struct ric_ineq* e, double a, double* v) {
  int p, k, g, r;
  a *= e->sign;
  if (e->kind == RIC_BOUND) { v[e->var] += a; return; }
  k = e->node - 1; g = e->group; r = e->r;
  v[e->var] += a * ric_jv(ric_gjs[k][g][r]);
  for (p = 0; p < RIC_NP; ++p) v[ric_x[e->node][ric_pos[p]]] += a * ric_jv(ric_gjp[k][g][r][p]);
}

static void ric_add(int kind, int node, int var, int group, int r, double sign, double bound) {
  struct ric_ineq* e = &ric_in[ric_m++];
  e->kind = kind; e->node = node; e->var = var; e->group = group; e->r = r;
  e->sign = sign; e->bound = bound;
}

/* The inequalities in use (finite bounds), fixed slacks; -3: a structure this solver does not
 * take (state bounds, fixed thrust, dynamics rows that are not equalities). */
static int ric_build(const double* lba, const double* uba, const double* lbx, const double* ubx) {
  int i, k, a, g, r, s, row;
  ric_m = 0;
  for (i = 0; i < SEADRONE_N_W; ++i) ric_fixed[i] = 0;
  for (i = 0; i < RIC_NDYN; ++i)
    if (!(lba[i] == uba[i]) || !isfinite(lba[i])) return -3;
  for (k = 0; k <= RIC_N; ++k)
    for (a = 0; a < RIC_NX; ++a)
      if (isfinite(lbx[ric_x[k][a]]) || isfinite(ubx[ric_x[k][a]])) return -3;
  for (k = 0; k < RIC_N; ++k)
    for (a = 0; a < RIC_NU; ++a) {
      i = ric_u[k][a];
      if (!(lbx[i] < ubx[i])) return -3;
      if (isfinite(lbx[i])) ric_add(RIC_BOUND, k, i, -1, a, 1.0, lbx[i]);
      if (isfinite(ubx[i])) ric_add(RIC_BOUND, k, i, -1, a, -1.0, ubx[i]);
    }
  for (k = 1; k <= RIC_N; ++k)
    for (g = 0; g < RIC_NG; ++g) {
      s = ric_gs[k - 1][g];
      if (!(lbx[s] <= ubx[s])) return -3;
      if (lbx[s] == ubx[s]) {
        ric_fixed[s] = 1;
      } else {
        if (isfinite(lbx[s])) ric_add(RIC_BOUND, k, s, g, -1, 1.0, lbx[s]);
        if (isfinite(ubx[s])) ric_add(RIC_BOUND, k, s, g, -1, -1.0, ubx[s]);
      }
      for (r = 0; r < ric_gnr[k - 1][g]; ++r) {
        row = ric_grow[k - 1][g][r];
        if (isfinite(lba[row])) ric_add(RIC_ROW, k, s, g, r, 1.0, lba[row]);
        if (isfinite(uba[row])) ric_add(RIC_ROW, k, s, g, r, -1.0, uba[row]);
      }
    }
  return 0;
}

/* rd = H y + grad - sum lam_i grad c_i, rp = c(y) - t */
static void ric_residuals(void) {
  const casadi_int* sp = rti_data_sparsity_out(0);
  const casadi_int *colind = sp + 2, *row = sp + 3 + SEADRONE_N_W;
  int c, k, i;
  for (i = 0; i < SEADRONE_N_W; ++i) ric_rd[i] = ric_g[i];
  for (c = 0; c < SEADRONE_N_W; ++c)
    for (k = (int) colind[c]; k < (int) colind[c + 1]; ++k) ric_rd[row[k]] += ric_h[k] * ric_y[c];
  for (i = 0; i < ric_m; ++i) {
    ric_axpy(&ric_in[i], -ric_lam[i], ric_rd);
    ric_rp[i] = ric_dot(&ric_in[i], ric_y) - ric_in[i].sign * ric_in[i].bound - ric_t[i];
  }
}

/* The dynamics rows' multipliers that make the states stationary (nu), and the largest
 * stationarity residual left on thrusts and free slacks. */
static double ric_dual_residual(void) {
  int k, r, c, g, s;
  double v, inf = 0.0;
  for (c = 0; c < RIC_NX; ++c) ric_nu[RIC_NX * RIC_N + c] = -ric_rd[ric_x[RIC_N][c]];
  for (k = RIC_N - 1; k >= 0; --k)
    for (c = 0; c < RIC_NX; ++c) {
      v = -ric_rd[ric_x[k][c]];
      for (r = 0; r < RIC_NX; ++r) v += ric_A[k][r][c] * ric_nu[RIC_NX * (k + 1) + r];
      ric_nu[RIC_NX * k + c] = v;
    }
  for (k = 0; k < RIC_N; ++k)
    for (c = 0; c < RIC_NU; ++c) {
      v = ric_rd[ric_u[k][c]];
      for (r = 0; r < RIC_NX; ++r) v -= ric_B[k][r][c] * ric_nu[RIC_NX * (k + 1) + r];
      inf = fmax(inf, fabs(v));
    }
  for (k = 0; k < RIC_N; ++k)
    for (g = 0; g < RIC_NG; ++g) {
      s = ric_gs[k][g];
      if (!ric_fixed[s]) inf = fmax(inf, fabs(ric_rd[s]));
    }
  return inf;
}

static int ric_riccati(void);

/* The Newton matrix with barrier weights lam/t, slacks eliminated, and its Riccati
 * factorisation. -4: not positive definite. */
static int ric_factor(void) {
  int k, a, b, c, i, g, p, q;
  double D, av[RIC_NP], bs;
  for (k = 0; k <= RIC_N; ++k)
    for (a = 0; a < RIC_NX; ++a)
      for (b = 0; b < RIC_NX; ++b) ric_Q[k][a][b] = ric_hv(ric_hxx[k][a][b]);
  for (k = 0; k < RIC_N; ++k) {
    for (a = 0; a < RIC_NU; ++a)
      for (b = 0; b < RIC_NU; ++b) ric_R[k][a][b] = ric_hv(ric_huu[k][a][b]);
    for (g = 0; g < RIC_NG; ++g) {
      ric_gd[k][g] = ric_hv(ric_gh[k][g]);
      ric_gn[k][g] = 0;
      for (p = 0; p < RIC_NP; ++p) ric_gv[k][g][p] = 0.0;
    }
  }
  for (i = 0; i < ric_m; ++i) {
    const struct ric_ineq* e = &ric_in[i];
    D = ric_lam[i] / ric_t[i];
    if (e->kind == RIC_BOUND) {
      if (e->group < 0) ric_R[e->node][e->r][e->r] += D;
      else ric_gd[e->node - 1][e->group] += D;
      continue;
    }
    k = e->node - 1; g = e->group;
    bs = ric_fixed[e->var] ? 0.0 : e->sign * ric_jv(ric_gjs[k][g][e->r]);
    for (p = 0; p < RIC_NP; ++p) av[p] = e->sign * ric_jv(ric_gjp[k][g][e->r][p]);
    if (bs == 0.0) { /* a hard row: its barrier goes straight onto the position block */
      for (p = 0; p < RIC_NP; ++p)
        for (q = 0; q < RIC_NP; ++q) ric_Q[e->node][ric_pos[p]][ric_pos[q]] += D * av[p] * av[q];
      continue;
    }
    c = ric_gn[k][g]++;
    ric_gw[k][g][c] = D * bs * bs;
    for (p = 0; p < RIC_NP; ++p) {
      ric_ga[k][g][c][p] = av[p] / bs;
      ric_gv[k][g][p] += D * bs * av[p];
    }
    ric_gd[k][g] += D * bs * bs;
  }
  /* Eliminating slack s of a group with rows (w_i, a_i) (w = D b^2, a = row / b) and the
   * rest h of its curvature (cost, bound barriers) adds to the position block
   *   sum w_i a_i a_i' - v v' / d
   *     = (h sum w_i a_i a_i' + sum_{i<j} w_i w_j (a_i - a_j)(a_i - a_j)') / d
   * with v = sum w_i a_i, d = h + sum w_i: the right-hand form has no cancellation, where the
   * left one loses everything once a barrier weight is 1e14 (an active row near the end). */
  for (k = 0; k < RIC_N; ++k)
    for (g = 0; g < RIC_NG; ++g) {
      double hrest, d = ric_gd[k][g], da[RIC_NP];
      int i2, j2;
      if (ric_fixed[ric_gs[k][g]]) continue;
      if (!(d > 0.0)) return -4;
      hrest = d;
      for (i2 = 0; i2 < ric_gn[k][g]; ++i2) hrest -= ric_gw[k][g][i2];
      if (hrest < 0.0) hrest = 0.0;
      for (i2 = 0; i2 < ric_gn[k][g]; ++i2) {
        const double* ai = ric_ga[k][g][i2];
        double wi = ric_gw[k][g][i2] / d;
        for (p = 0; p < RIC_NP; ++p)
          for (q = 0; q < RIC_NP; ++q)
            ric_Q[k + 1][ric_pos[p]][ric_pos[q]] += hrest * wi * ai[p] * ai[q];
        for (j2 = i2 + 1; j2 < ric_gn[k][g]; ++j2) {
          double wij = wi * ric_gw[k][g][j2];
          for (p = 0; p < RIC_NP; ++p) da[p] = ai[p] - ric_ga[k][g][j2][p];
          for (p = 0; p < RIC_NP; ++p)
            for (q = 0; q < RIC_NP; ++q)
              ric_Q[k + 1][ric_pos[p]][ric_pos[q]] += wij * da[p] * da[q];
        }
      }
    }
  return ric_riccati();
}

/* Cholesky of the n x n lower triangle of m (row-major, stride ld) in place. The pivots of
 * the first `strict` columns (the thrusts) are at least floor[j]: in exact arithmetic they
 * are (the thrust block is the cost's own, positive definite, plus positive semidefinite
 * terms), and a pivot computed below it has lost its digits to a barrier weight of 1e17 in
 * the same column. Later pivots that are not positive (a direction the cost does not see)
 * give a zero column. */
static int ric_chol(double* m, int n, int ld, int strict, const double* floor) {
  int i, j, c;
  for (j = 0; j < n; ++j) {
    double d = m[j * ld + j];
    for (c = 0; c < j; ++c) d -= m[j * ld + c] * m[j * ld + c];
    if (j < strict) {
      if (!(floor[j] > 0.0) || !isfinite(d)) return -4;
      d = fmax(d, floor[j]);
    } else if (!(d > 0.0)) {
      for (i = j; i < n; ++i) m[i * ld + j] = 0.0;
      continue;
    }
    d = sqrt(d);
    m[j * ld + j] = d;
    for (i = j + 1; i < n; ++i) {
      double s = m[i * ld + j];
      for (c = 0; c < j; ++c) s -= m[i * ld + c] * m[j * ld + c];
      m[i * ld + j] = s / d;
    }
  }
  return 0;
}

/* Square-root Riccati recursion over the augmented state xi_k = (x_k, u_{k-1}). Stage k's
 * cost is made positive semidefinite on its own by giving it the u_{k-1}^2 part of the
 * thrust-rate term (taken off stage k-1's u block): then the cost-to-go P_k = L_k L_k' is
 * one too, and each stage is one Cholesky of its 10 x 10 matrix in the order (u_k, x_k,
 * u_{k-1}), whose trailing block is L_k (no Schur-complement subtraction to lose
 * definiteness when a barrier weight is 1e14). */
static int ric_riccati(void) {
  int k, a, b, i, rc;
  double LF[RIC_NA][RIC_NA], M[RIC_NA + RIC_NU][RIC_NA + RIC_NU];
  for (k = 1; k < RIC_N; ++k)
    for (a = 0; a < RIC_NU; ++a) {
      double c = ric_hv(ric_hup[k][a][a]);
      for (b = 0; b < RIC_NU; ++b)
        if (b != a && ric_hv(ric_hup[k][a][b]) != 0.0) return -3;
      if (c > 0.0) return -3;
      ric_Wp[k][a] = -c;
      ric_R[k - 1][a][a] += c;
    }
  for (a = 0; a < RIC_NU; ++a) ric_Wp[0][a] = 0.0;
  for (a = 0; a < RIC_NA; ++a)
    for (b = 0; b < RIC_NA; ++b)
      ric_L[RIC_N][a][b] = (a < RIC_NX && b <= a) ? ric_Q[RIC_N][a][b] : 0.0;
  rc = ric_chol(&ric_L[RIC_N][0][0], RIC_NX, RIC_NA, 0, 0);
  if (rc) return rc;
  for (k = RIC_N - 1; k >= 0; --k) {
    double (*L)[RIC_NA] = ric_L[k + 1];
    /* LF = L' [B A; I 0], columns (u_k, x_k) */
    for (i = 0; i < RIC_NA; ++i) {
      for (b = 0; b < RIC_NU; ++b) {
        double s = 0.0;
        int r;
        for (r = i; r < RIC_NX; ++r) s += L[r][i] * ric_B[k][r][b];
        if (RIC_NX + b >= i) s += L[RIC_NX + b][i];
        LF[i][b] = s;
      }
      for (b = 0; b < RIC_NX; ++b) {
        double s = 0.0;
        int r;
        for (r = i; r < RIC_NX; ++r) s += L[r][i] * ric_A[k][r][b];
        LF[i][RIC_NU + b] = s;
      }
    }
    /* M = W_k + LF'LF in the order (u_k, x_k, u_{k-1}), lower triangle */
    for (a = 0; a < RIC_NA; ++a)
      for (b = 0; b <= a; ++b) {
        double s = 0.0;
        for (i = 0; i < RIC_NA; ++i) s += LF[i][a] * LF[i][b];
        if (a < RIC_NU) s += ric_R[k][a][b];
        else if (b < RIC_NU) s += ric_hv(ric_hux[k][b][a - RIC_NU]);
        else s += ric_Q[k][a - RIC_NU][b - RIC_NU];
        M[a][b] = s;
      }
    for (a = 0; a < RIC_NU; ++a) {
      for (b = 0; b < RIC_NU; ++b) M[RIC_NA + a][b] = ric_hv(ric_hup[k][b][a]);
      for (b = RIC_NU; b < RIC_NA + a; ++b) M[RIC_NA + a][b] = 0.0;
      M[RIC_NA + a][RIC_NA + a] = ric_Wp[k][a];
    }
    {
      /* the least eigenvalue of the stage's own thrust block bounds the pivots from below */
      double r00 = ric_R[k][0][0], r11 = ric_R[k][1][1], r01 = ric_R[k][0][1];
      double hi = 0.5 * (r00 + r11) + sqrt(0.25 * (r00 - r11) * (r00 - r11) + r01 * r01);
      double lo = (r00 * r11 - r01 * r01) / hi; /* not hi - 2 sqrt(..): cancels at 1e17 */
      double floor[RIC_NU];
      floor[0] = floor[1] = lo;
      rc = ric_chol(&M[0][0], RIC_NA + RIC_NU, RIC_NA + RIC_NU, RIC_NU, floor);
    }
    if (rc) return rc;
    for (a = 0; a < RIC_NU; ++a)
      for (b = 0; b < RIC_NU; ++b) ric_L11[k][a][b] = b <= a ? M[a][b] : 0.0;
    for (a = 0; a < RIC_NA; ++a) {
      for (b = 0; b < RIC_NU; ++b) ric_L21[k][a][b] = M[RIC_NU + a][b];
      for (b = 0; b < RIC_NA; ++b) ric_L[k][a][b] = b <= a ? M[RIC_NU + a][RIC_NU + b] : 0.0;
    }
  }
  return 0;
}

/* dy minimising 1/2 dy'M dy + q'dy on the dynamics' null space (dx_0 = 0), M factorised. */
static void ric_solve(const double* qv, double* dy) {
  int k, a, b, g, p;
  double qx[RIC_NX], xi[RIC_NA], du[RIC_NU], xn[RIC_NX];
  for (k = RIC_N; k >= 0; --k) {
    for (a = 0; a < RIC_NX; ++a) qx[a] = qv[ric_x[k][a]];
    if (k > 0)
      for (g = 0; g < RIC_NG; ++g) {
        int s = ric_gs[k - 1][g];
        if (ric_fixed[s]) continue;
        for (p = 0; p < RIC_NP; ++p)
          qx[ric_pos[p]] -= ric_gv[k - 1][g][p] * qv[s] / ric_gd[k - 1][g];
      }
    if (k == RIC_N) {
      for (a = 0; a < RIC_NA; ++a) ric_pv[k][a] = a < RIC_NX ? qx[a] : 0.0;
      continue;
    }
    {
      const double* pn = ric_pv[k + 1];
      double mu[RIC_NU], z[RIC_NU];
      for (a = 0; a < RIC_NU; ++a) {
        double s = qv[ric_u[k][a]] + pn[RIC_NX + a];
        for (b = 0; b < RIC_NX; ++b) s += ric_B[k][b][a] * pn[b];
        mu[a] = s;
      }
      z[0] = mu[0] / ric_L11[k][0][0];
      z[1] = (mu[1] - ric_L11[k][1][0] * z[0]) / ric_L11[k][1][1];
      ric_kf[k][0] = z[0];
      ric_kf[k][1] = z[1];
      for (a = 0; a < RIC_NA; ++a) {
        double s = 0.0;
        if (a < RIC_NX) {
          s = qx[a];
          for (b = 0; b < RIC_NX; ++b) s += ric_A[k][b][a] * pn[b];
        }
        ric_pv[k][a] = s - ric_L21[k][a][0] * z[0] - ric_L21[k][a][1] * z[1];
      }
    }
  }
  for (a = 0; a < RIC_NA; ++a) xi[a] = 0.0;
  for (a = 0; a < RIC_NX; ++a) dy[ric_x[0][a]] = 0.0;
  for (k = 0; k < RIC_N; ++k) {
    double v[RIC_NU];
    for (a = 0; a < RIC_NU; ++a) {
      double s = ric_kf[k][a];
      for (b = 0; b < RIC_NA; ++b) s += ric_L21[k][b][a] * xi[b];
      v[a] = s;
    }
    du[1] = -v[1] / ric_L11[k][1][1];
    du[0] = -(v[0] + ric_L11[k][1][0] * du[1]) / ric_L11[k][0][0];
    for (a = 0; a < RIC_NU; ++a) dy[ric_u[k][a]] = du[a];
    for (a = 0; a < RIC_NX; ++a) {
      double s = 0.0;
      for (b = 0; b < RIC_NX; ++b) s += ric_A[k][a][b] * xi[b];
      for (b = 0; b < RIC_NU; ++b) s += ric_B[k][a][b] * du[b];
      xn[a] = s;
    }
    for (a = 0; a < RIC_NX; ++a) { xi[a] = xn[a]; dy[ric_x[k + 1][a]] = xn[a]; }
    for (a = 0; a < RIC_NU; ++a) xi[RIC_NX + a] = du[a];
  }
  for (k = 0; k < RIC_N; ++k)
    for (g = 0; g < RIC_NG; ++g) {
      int s = ric_gs[k][g];
      double v = qv[s];
      if (ric_fixed[s]) { dy[s] = 0.0; continue; }
      for (p = 0; p < RIC_NP; ++p) v += ric_gv[k][g][p] * dy[ric_x[k + 1][ric_pos[p]]];
      dy[s] = -v / ric_gd[k][g];
    }
}

/* The step (dy, dt, dl) for complementarity target rc (t lam - sigma mu, + corrector) */
static void ric_direction(void) {
  int i;
  for (i = 0; i < SEADRONE_N_W; ++i) ric_q[i] = ric_rd[i];
  for (i = 0; i < ric_m; ++i)
    ric_axpy(&ric_in[i], (ric_rc[i] + ric_lam[i] * ric_rp[i]) / ric_t[i], ric_q);
  ric_solve(ric_q, ric_dy);
  for (i = 0; i < ric_m; ++i) {
    ric_dt[i] = ric_dot(&ric_in[i], ric_dy) + ric_rp[i];
    ric_dl[i] = -(ric_rc[i] + ric_lam[i] * ric_dt[i]) / ric_t[i];
  }
}

static double ric_max_step(void) {
  double a = 1.0;
  int i;
  for (i = 0; i < ric_m; ++i) {
    if (ric_dt[i] < 0.0) a = fmin(a, -ric_t[i] / ric_dt[i]);
    if (ric_dl[i] < 0.0) a = fmin(a, -ric_lam[i] / ric_dl[i]);
  }
  return a;
}

static double ric_cost(void) {
  const casadi_int* sp = rti_data_sparsity_out(0);
  const casadi_int *colind = sp + 2, *row = sp + 3 + SEADRONE_N_W;
  double f = 0.0;
  int c, k;
  for (c = 0; c < SEADRONE_N_W; ++c) {
    f += ric_g[c] * ric_y[c];
    for (k = (int) colind[c]; k < (int) colind[c + 1]; ++k)
      f += 0.5 * ric_y[row[k]] * ric_h[k] * ric_y[c];
  }
  return f;
}

/* 0 converged, 1 not in RIC_MAX_ITER, -3 structure not taken, -4 not positive definite. */
static int ric_ipm(const double* h, const double* grad, const double* jac_g, const double* lba,
                   const double* uba, const double* lbx, const double* ubx, double* dw,
                   double* cost, double* lam_a, double* lam_x) {
  int i, k, a, b, rc, it, conv = 0, nu_done = 0;
  double mu, mu_aff, sigma, alpha, c;
  ric_h = h; ric_g = grad; ric_jac = jac_g;
  rc = ric_build(lba, uba, lbx, ubx);
  if (rc) return rc;
  for (k = 0; k < RIC_N; ++k)
    for (a = 0; a < RIC_NX; ++a) {
      for (b = 0; b < RIC_NX; ++b) ric_A[k][a][b] = -ric_jv(ric_ja[k][a][b]);
      for (b = 0; b < RIC_NU; ++b) ric_B[k][a][b] = -ric_jv(ric_jb[k][a][b]);
    }
  /* Start: thrusts and slacks at 0 moved into their bounds, states on the dynamics. */
  for (i = 0; i < SEADRONE_N_W; ++i) ric_y[i] = fmin(fmax(0.0, lbx[i]), ubx[i]);
  for (a = 0; a < RIC_NX; ++a) ric_y[ric_x[0][a]] = lba[a];
  for (k = 0; k < RIC_N; ++k)
    for (a = 0; a < RIC_NX; ++a) {
      double s = lba[RIC_NX * (k + 1) + a];
      for (b = 0; b < RIC_NX; ++b) s += ric_A[k][a][b] * ric_y[ric_x[k][b]];
      for (b = 0; b < RIC_NU; ++b) s += ric_B[k][a][b] * ric_y[ric_u[k][b]];
      ric_y[ric_x[k + 1][a]] = s;
    }
  for (i = 0; i < ric_m; ++i) {
    c = ric_dot(&ric_in[i], ric_y) - ric_in[i].sign * ric_in[i].bound;
    ric_t[i] = fmax(c, RIC_T0);
    ric_lam[i] = RIC_LAM0;
  }
  for (it = 0;; ++it) {
    ric_residuals();
    mu = 0.0;
    for (i = 0; i < ric_m; ++i) mu += ric_t[i] * ric_lam[i];
    if (ric_m) mu /= ric_m;
    {
      double pinf = 0.0;
      for (i = 0; i < ric_m; ++i) pinf = fmax(pinf, fabs(ric_rp[i]));
      if (!(isfinite(pinf) && isfinite(mu))) { rc = -4; break; }
      /* the dual residual (a backward pass) only once the rest has converged */
      if (pinf <= RIC_TOL_PRIMAL && mu <= RIC_TOL_MU) {
        double dinf = ric_dual_residual();
        nu_done = 1;
        if (!isfinite(dinf)) { rc = -4; break; }
        if (dinf <= RIC_TOL_DUAL) { conv = 1; break; }
      } else {
        nu_done = 0;
      }
    }
    if (it >= RIC_MAX_ITER) break;
    rc = ric_factor();
    if (rc) break;
    for (i = 0; i < ric_m; ++i) ric_rc[i] = ric_t[i] * ric_lam[i];
    ric_direction();
    alpha = ric_max_step();
    mu_aff = 0.0;
    for (i = 0; i < ric_m; ++i) {
      mu_aff += (ric_t[i] + alpha * ric_dt[i]) * (ric_lam[i] + alpha * ric_dl[i]);
      ric_dta[i] = ric_dt[i];
      ric_dla[i] = ric_dl[i];
    }
    if (ric_m) mu_aff /= ric_m;
    sigma = mu > 0.0 ? mu_aff / mu : 0.0;
    sigma = sigma * sigma * sigma;
    for (i = 0; i < ric_m; ++i)
      ric_rc[i] = ric_t[i] * ric_lam[i] + ric_dta[i] * ric_dla[i] - sigma * mu;
    ric_direction();
    alpha = fmin(1.0, RIC_TAU * ric_max_step());
    for (i = 0; i < SEADRONE_N_W; ++i) ric_y[i] += alpha * ric_dy[i];
    for (i = 0; i < ric_m; ++i) {
      ric_t[i] += alpha * ric_dt[i];
      ric_lam[i] += alpha * ric_dl[i];
    }
  }
  ric_iterations = it;
  if (rc == 0 && !conv) rc = 1;
  if (!nu_done) ric_dual_residual(); /* the dynamics rows' multipliers */
  /* The answer in the QP's own conventions: H dw + grad + J'lam_a + lam_x = 0. */
  *cost = ric_cost();
  for (i = 0; i < SEADRONE_N_W; ++i) {
    dw[i] = ric_y[i];
    lam_x[i] = ric_fixed[i] ? -ric_rd[i] : 0.0;
  }
  for (i = 0; i < SEADRONE_N_G; ++i) lam_a[i] = i < RIC_NDYN ? ric_nu[i] : 0.0;
  for (i = 0; i < ric_m; ++i) {
    const struct ric_ineq* e = &ric_in[i];
    if (e->kind == RIC_BOUND) lam_x[e->var] -= e->sign * ric_lam[i];
    else lam_a[ric_grow[e->node - 1][e->group][e->r]] -= e->sign * ric_lam[i];
  }
  return rc;
}
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC pop_options
#endif
"""


def c_source(st: Structure, n: int) -> str:
    """The solver's C for structure ``st`` over ``n`` stages."""
    return fill(
        C_SOURCE,
        TABLES=c_tables(st, n),
        MAX_ITER=MAX_ITER,
        TOL_PRIMAL=repr(TOL_PRIMAL),
        TOL_DUAL=repr(TOL_DUAL),
        TOL_MU=repr(TOL_MU),
        T0=repr(T0),
        LAM0=repr(LAM0),
    )
