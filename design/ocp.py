"""The optimal control problem: multiple shooting over N RK4 intervals.

Decision vector ``w = [X_0 .. X_N, U_0 .. U_{N-1}, S, Z]`` with states ``X_k`` (6), thrusts
``U_k = [T_port, T_starboard]`` (N), obstacle slacks ``S[j, k]`` (>= 0, one per slot and node
k = 1..N) and hazard slacks ``Z_k`` (>= 0, one per node k = 1..N, shared by that node's
half-planes). Parameters ``p`` (everything that changes between steps, laid out in
:class:`ParameterLayout` and written to the manifest):

=================  ============  ===========================================================
block              size          meaning
=================  ============  ===========================================================
``x0``             6             measured state
``reference``      4 (N+1)       per node: x_ref, y_ref (m), yaw_ref (rad), u_ref (m/s)
``thrust_prev``    2             thrust applied now (for the first thrust-rate term), N
``obstacles``      5 K           per slot: x, y (m), vx, vy (m/s, ENU), clearance (m)
``current``        2             water current, ENU, m/s
``model``          10            vessel profile (``MODEL_PARAMETER_NAMES``)
``weights``        12            cost weights (``WEIGHT_NAMES``)
``halfplanes``     3 H N         per node k = 1..N and half-plane i: n_x, n_y (unit normal,
                                 ENU), offset (m); the boat's centre keeps n . p_k >= offset
=================  ============  ===========================================================

Cost (e_psi is the heading error, wrapped through ``2 (1 - cos e_psi)``)::

    J = sum_k=0..N-1 [ q_p |p_k - p_ref,k|^2 + q_psi 2(1 - cos e_psi,k) + q_u (u_k - u_ref,k)^2
                       + q_v v_k^2 + q_r r_k^2 + r_T |U_k / T_s|^2 + r_dT |(U_k - U_k-1) / T_s|^2 ]
      + q_pN |p_N - p_ref,N|^2 + q_psiN 2(1 - cos e_psi,N) + q_nuN |nu_N - [u_ref,N, 0, 0]|^2
      + sum_j,k [ w_1 S_jk + w_2 S_jk^2 ] + sum_k [ w_1 Z_k + w_2 Z_k^2 ]

Obstacle slot j is predicted at constant velocity, o_j(t_k) = o_j + v_j k dt, and enters as
the soft constraint ``|p_k - o_j(t_k)| + S_jk >= clearance_j``. A slot with clearance 0 is
inert. The slack keeps the problem feasible when a vessel comes too close; its exact-penalty
weight makes the optimiser use it only when there is no other way.

Charted hazards and the fence enter as H half-planes per node (a convex safe region around the
plan, chosen by the runtime every step: ``runtime/control/safe_region.py``), as the soft
linear constraint ``n_ki . p_k + Z_k >= offset_ki``. One slack per node for all of its
half-planes is an exact penalty on the node's deepest intrusion and keeps the KKT system
N variables smaller than a slack per half-plane. A half-plane with n = 0, offset = -1 is
inert: satisfied with Z_k = 0 whatever p_k is.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca

from seadrone.design import model as vm
from seadrone.firmware_bridge.vessel.settings import Table, load_toml

CONFIG_PATH = Path(__file__).resolve().parent / "mpc.toml"
NREF = 4  # x, y, yaw, u per node
NOBS = 5  # x, y, vx, vy, clearance per slot
NHP = 3  # n_x, n_y, offset per half-plane
#: A half-plane with these values (n = 0, offset = -1) holds for every position with Z = 0.
INERT_HALFPLANE = (0.0, 0.0, -1.0)
WEIGHT_NAMES: tuple[str, ...] = (
    "position",
    "heading",
    "surge",
    "sway",
    "yaw_rate",
    "thrust",
    "thrust_rate",
    "terminal_position",
    "terminal_heading",
    "terminal_velocity",
    "slack_linear",
    "slack_quadratic",
)
DISTANCE_EPS_M2 = 1e-4  # keeps the distance differentiable when a centre is on the path


@dataclass(frozen=True)
class OcpConfig:
    steps: int
    step_s: float
    rk4_substeps: int
    obstacle_slots: int
    halfplanes: int
    weights: dict[str, float]
    thrust_scale_n: float
    ipopt_common: dict[str, Any] = field(default_factory=dict)
    ipopt_cold: dict[str, Any] = field(default_factory=dict)
    ipopt_warm: dict[str, Any] = field(default_factory=dict)
    # a warm solve's options when the structured KKT factorisation is registered with Ipopt
    # (design/kkt_ldl.c): added after the warm ones
    ipopt_warm_kkt: dict[str, Any] = field(default_factory=dict)
    sqp: dict[str, Any] = field(default_factory=dict)


def load_config(path: Path = CONFIG_PATH, **override: Any) -> OcpConfig:
    t = Table(load_toml(path), path)
    hz = t.table("horizon", required=True)
    wt = t.table("weights", required=True)
    sc = t.table("scaling", required=True)
    ip = t.table("ipopt", required=True)
    sq = t.table("sqp", required=True)
    cfg = dict(
        steps=hz.integer("steps", minimum=2),
        step_s=hz.number("step_s", positive=True),
        rk4_substeps=hz.integer("rk4_substeps", 1, minimum=1),
        obstacle_slots=hz.integer("obstacle_slots", minimum=1),
        halfplanes=hz.integer("halfplanes", minimum=1),
        weights={n: wt.number(n, minimum=0.0) for n in WEIGHT_NAMES},
        thrust_scale_n=sc.number("thrust_n", positive=True),
        ipopt_common=dict(ip.raw("common") or {}),
        ipopt_cold=dict(ip.raw("cold") or {}),
        ipopt_warm=dict(ip.raw("warm") or {}),
        ipopt_warm_kkt=dict(ip.raw("warm_kkt") or {}),
        sqp={
            "max_iter": sq.integer("max_iter", minimum=1),
            "qp_max_iter": sq.integer("qp_max_iter", minimum=1),
            "tol_pr": sq.number("tol_pr", positive=True),
            "tol_du": sq.number("tol_du", positive=True),
            "qp_min_lam": sq.number("qp_min_lam", minimum=0.0),
            "hessian_regularization": sq.number("hessian_regularization", minimum=0.0),
        },
    )
    for tab in (hz, wt, sc, sq, t):
        tab.finish()
    cfg.update(override)
    return OcpConfig(**cfg)  # type: ignore[arg-type]


@dataclass(frozen=True)
class ParameterLayout:
    """Offsets of the parameter blocks in ``p`` and of the variable blocks in ``w``."""

    steps: int
    slots: int
    halfplanes: int

    @classmethod
    def of(cls, cfg: OcpConfig) -> ParameterLayout:
        return cls(cfg.steps, cfg.obstacle_slots, cfg.halfplanes)

    @property
    def blocks(self) -> list[tuple[str, int]]:
        n, k = self.steps, self.slots
        return [
            ("x0", vm.NX),
            ("reference", NREF * (n + 1)),
            ("thrust_prev", vm.NU),
            ("obstacles", NOBS * k),
            ("current", vm.NCURRENT),
            ("model", vm.NMODEL),
            ("weights", len(WEIGHT_NAMES)),
            ("halfplanes", NHP * self.halfplanes * n),
        ]

    def offsets(self) -> dict[str, tuple[int, int]]:
        out, at = {}, 0
        for name, size in self.blocks:
            out[name] = (at, size)
            at += size
        return out

    @property
    def n_p(self) -> int:
        return sum(s for _, s in self.blocks)

    @property
    def n_w(self) -> int:
        n = self.steps
        return vm.NX * (n + 1) + vm.NU * n + self.slots * n + n

    @property
    def n_g(self) -> int:
        n = self.steps
        return vm.NX * (n + 1) + self.slots * n + self.halfplanes * n

    def variable_offsets(self) -> dict[str, tuple[int, int]]:
        nx_all = vm.NX * (self.steps + 1)
        nu_all = vm.NU * self.steps
        return {
            "states": (0, nx_all),
            "thrusts": (nx_all, nu_all),
            "slacks": (nx_all + nu_all, self.slots * self.steps),
            "hazard_slacks": (nx_all + nu_all + self.slots * self.steps, self.steps),
        }

    def constraint_offsets(self) -> dict[str, tuple[int, int]]:
        nd = vm.NX * (self.steps + 1)
        ns = self.slots * self.steps
        return {
            "dynamics": (0, nd),
            "separation": (nd, ns),
            "halfplanes": (nd + ns, self.halfplanes * self.steps),
        }


def build_nlp(cfg: OcpConfig) -> tuple[dict[str, ca.SX], ParameterLayout]:
    """The NLP ``{x, p, f, g}`` for CasADi's ``nlpsol``. Bounds are set by the caller."""
    nlp, lay, _ = _build(cfg)
    return nlp, lay


def _build(cfg: OcpConfig) -> tuple[dict[str, ca.SX], ParameterLayout, ca.SX]:
    n, k_slots, dt = cfg.steps, cfg.obstacle_slots, cfg.step_s
    lay = ParameterLayout.of(cfg)
    X = ca.SX.sym("X", vm.NX, n + 1)
    U = ca.SX.sym("U", vm.NU, n)
    S = ca.SX.sym("S", k_slots, n)
    Z = ca.SX.sym("Z", n)
    p = ca.SX.sym("p", lay.n_p)
    off = lay.offsets()

    def block(name: str) -> ca.SX:
        a, size = off[name]
        return p[a : a + size]

    x0 = block("x0")
    ref = ca.reshape(block("reference"), NREF, n + 1)
    thrust_prev = block("thrust_prev")
    obs = ca.reshape(block("obstacles"), NOBS, k_slots)
    hp = ca.reshape(block("halfplanes"), NHP, cfg.halfplanes * n)  # column i + H (k - 1)
    current = block("current")
    theta = block("model")
    wv = dict(zip(WEIGHT_NAMES, ca.vertsplit(block("weights")), strict=True))
    F = vm.discrete_dynamics(dt, cfg.rk4_substeps)
    ts = cfg.thrust_scale_n

    # The cost is a sum of squared residuals plus the slacks' linear penalty, so that the
    # real-time-iteration solver can use its Gauss-Newton Hessian (always convex). The
    # heading residual 2 sin(e/2) squares to 2 (1 - cos e): wrapped, smooth.
    residuals: list[ca.SX] = []

    def add(weight: ca.SX, r: ca.SX) -> None:
        residuals.append(ca.sqrt(weight) * r)

    def tracking(xk: ca.SX, rk: ca.SX, w_pos: ca.SX, w_head: ca.SX, w_surge: ca.SX) -> None:
        add(w_pos, xk[0] - rk[0])
        add(w_pos, xk[1] - rk[1])
        add(w_head, 2.0 * ca.sin(0.5 * (xk[2] - rk[2])))
        add(w_surge, xk[3] - rk[3])

    g = [X[:, 0] - x0]
    u_last = thrust_prev
    for k in range(n):
        xk, uk = X[:, k], U[:, k]
        tracking(xk, ref[:, k], wv["position"], wv["heading"], wv["surge"])
        add(wv["sway"], xk[4])
        add(wv["yaw_rate"], xk[5])
        for i in range(vm.NU):
            add(wv["thrust"], uk[i] / ts)
            add(wv["thrust_rate"], (uk[i] - u_last[i]) / ts)
        u_last = uk
        g.append(X[:, k + 1] - F(xk, uk, current, theta))
    tracking(
        X[:, n], ref[:, n], wv["terminal_position"], wv["terminal_heading"], wv["terminal_velocity"]
    )
    add(wv["terminal_velocity"], X[4, n])
    add(wv["terminal_velocity"], X[5, n])

    sep = []
    linear: Any = 0  # a casadi SX once the first slack is added
    for k in range(1, n + 1):
        for j in range(k_slots):
            ox = obs[0, j] + obs[2, j] * (k * dt)
            oy = obs[1, j] + obs[3, j] * (k * dt)
            dist = ca.sqrt((X[0, k] - ox) ** 2 + (X[1, k] - oy) ** 2 + DISTANCE_EPS_M2)
            s = S[j, k - 1]
            sep.append(dist + s - obs[4, j])
            linear += wv["slack_linear"] * s
            add(wv["slack_quadratic"], s)
    # After the obstacle terms, so that the cost of a problem whose hazard slacks are zero
    # is summed in the same order as without them (the same bits).
    halfplanes = []
    for k in range(1, n + 1):
        z = Z[k - 1]
        for i in range(cfg.halfplanes):
            c = hp[:, i + cfg.halfplanes * (k - 1)]
            halfplanes.append(c[0] * X[0, k] + c[1] * X[1, k] + z - c[2])
        linear += wv["slack_linear"] * z
        add(wv["slack_quadratic"], z)
    r = ca.vertcat(*residuals)
    J = ca.sumsqr(r) + linear
    w = ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(S), Z)
    nlp = {"x": w, "p": p, "f": J, "g": ca.vertcat(*g, *sep, *halfplanes)}
    return nlp, lay, r


def build_gauss_newton(cfg: OcpConfig) -> tuple[dict[str, ca.SX], ca.SX, ParameterLayout]:
    """The NLP of :func:`build_nlp` and its residual vector ``r`` (``f = |r|^2 + linear``)."""
    nlp, lay, r = _build(cfg)
    return nlp, r, lay
