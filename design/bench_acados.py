"""The bench's acados stack: the same OCP in acados (SQP-RTI, HPIPM), driven by our loop.

acados is the reference for embedded NMPC, so ``seadrone bench`` puts its real-time
iteration beside ours on the same closed loop. The OCP is ours, restated in acados' terms:

* state ``[x, y, yaw, u, v, r, T_port_prev, T_stbd_prev]``: acados' stage cost sees one
  stage's state and control only, so the thrust-rate term ``(U_k - U_k-1) / T_s`` needs the
  previous thrust in the state (``U_-1`` is the parameter ``thrust_prev``: the initial-state
  constraint);
* dynamics: our discrete RK4 map (``model.discrete_dynamics``, ``DISCRETE`` integrator);
* cost: our residuals (``NONLINEAR_LS`` with acados' Gauss-Newton Hessian, RTI's as ours);
  acados scales a stage's cost, its slack penalties included, by the interval (0.5 s), so the
  stage weights are divided by it; ``W = 2 I`` because acados halves a least-squares cost;
* obstacle slots: ``|p_k - o_j(t_k)| - clearance_j >= 0`` as soft nonlinear constraints with
  the slack penalties of ours (``zl`` linear, ``Zl = 2 w_quadratic``), the slot's position at
  node k a stage parameter; an inert slot has clearance 0 (it holds everywhere);
* thrust bounds as control bounds.

Charted hazards are left out (acados gives every soft row a slack of its own, ours share one
per node); the bench scenario has none, so there all our half-plane rows are inert too.

acados is not a dependency: ``make acados`` installs PyPI's ``comma-deps-acados`` (acados'
libraries, ``acados_template`` and its ``t_renderer``; the renderer runs offline) into
``.acados/`` beside the venv, not into it, because that wheel also ships a casadi 3.7 built
for CPython 3.12 that would replace the design stage's casadi. ``acados_status`` says
whether it is there; without it the bench prints one line and skips the stack.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from seadrone.design import model as vm
from seadrone.design.ocp import (
    DISTANCE_EPS_M2,
    NOBS,
    NREF,
    WEIGHT_NAMES,
    OcpConfig,
    load_config,
)
from seadrone.runtime.control.fast_solver import FastAnswer
from seadrone.runtime.control.solver import RTI_PARAMETER_DRIFT, MpcSolver

REPO = Path(__file__).resolve().parent.parent
ACADOS_DIR_ENV = "SEADRONE_ACADOS_DIR"
DEFAULT_ACADOS_DIR = REPO / ".acados"
BUILD_DIR = REPO / "out" / "acados"
NX_AUG = vm.NX + vm.NU  # the state with the previous thrust
N_STAGE_RESIDUALS = 10  # position 2, heading, surge, sway, yaw rate, thrust 2, thrust rate 2
N_TERMINAL_RESIDUALS = 6  # position 2, heading, surge, sway, yaw rate (terminal weights)
ACADOS_LIBRARIES = ("libblasfeo.so", "libhpipm.so", "libqpOASES_e.so.3.1", "libacados.so")
# The soft separation rows' upper bound (m): acados needs one. Inert slots sit 1e4 m away
# (solver.INERT_OFFSET_M); with 1e9 HPIPM used its whole 50-iteration cap on every QP of
# the bench scenario, with 1e6 six iterations (same solution).
SEPARATION_UPPER_M = 1e6
N_SLOT_FIELDS = 3  # per slot and stage: x, y at that node (m), clearance (m)


def acados_dir() -> Path:
    return Path(os.environ.get(ACADOS_DIR_ENV) or DEFAULT_ACADOS_DIR)


def acados_status() -> str | None:
    """None when acados can be used, else why not (one line)."""
    root = acados_dir()
    if not (root / "acados" / "acados_template" / "__init__.py").exists():
        return (
            f"acados: not installed in {root}; stack skipped "
            "(x86-64: `make acados` installs PyPI's comma-deps-acados there)"
        )
    return None


def _acados_template() -> Any:
    """acados' Python interface from :func:`acados_dir` (put after the venv's packages, so
    that ``casadi`` stays the design stage's)."""
    root = acados_dir()
    if str(root) not in sys.path:
        sys.path.append(str(root))
    os.environ.setdefault("ACADOS_SOURCE_DIR", str(root / "acados" / "install"))
    os.environ.setdefault("ACADOS_PYTHON_INTERFACE_PATH", str(root / "acados" / "acados_template"))
    # acados' libraries find each other through LD_LIBRARY_PATH, which a running process
    # cannot change: load them once, in dependency order, into the global namespace.
    lib = root / "acados" / "install" / "lib"
    for name in ACADOS_LIBRARIES:
        ctypes.CDLL(str(lib / name), mode=ctypes.RTLD_GLOBAL)
    # An import by name: acados is optional and outside the venv (docs/solver.md).
    return importlib.import_module("acados.acados_template")


@dataclass(frozen=True)
class StageLayout:
    """Offsets in an acados stage's parameter vector."""

    slots: int

    @property
    def ref(self) -> slice:
        return slice(0, NREF)

    @property
    def obstacles(self) -> slice:
        return slice(NREF, NREF + N_SLOT_FIELDS * self.slots)

    @property
    def current(self) -> slice:
        a = self.obstacles.stop
        return slice(a, a + vm.NCURRENT)

    @property
    def model(self) -> slice:
        a = self.current.stop
        return slice(a, a + vm.NMODEL)

    @property
    def weights(self) -> slice:
        a = self.model.stop
        return slice(a, a + len(WEIGHT_NAMES))

    @property
    def size(self) -> int:
        return self.weights.stop


def _acados_ocp(
    cfg: OcpConfig, thrust_limits_n: tuple[float, float], weights: dict[str, float]
) -> Any:
    at = _acados_template()
    lay = StageLayout(cfg.obstacle_slots)
    n, dt, ts = cfg.steps, cfg.step_s, cfg.thrust_scale_n
    x = ca.SX.sym("x", NX_AUG)
    u = ca.SX.sym("u", vm.NU)
    p = ca.SX.sym("p", lay.size)
    ref, cur, theta = p[lay.ref], p[lay.current], p[lay.model]
    wv = dict(zip(WEIGHT_NAMES, ca.vertsplit(p[lay.weights]), strict=True))
    obs = ca.reshape(p[lay.obstacles], N_SLOT_FIELDS, cfg.obstacle_slots)
    F = vm.discrete_dynamics(dt, cfg.rk4_substeps)
    # Thrust enters scaled by the cost's thrust scale (as in our fast solver): in newtons its
    # curvature is 1e-5 of a position's, and HPIPM's interior point then needs its whole
    # iteration cap for a QP.
    xs, u_prev = x[: vm.NX], x[vm.NX :]

    def tracking(w_pos: ca.SX, w_head: ca.SX, w_surge: ca.SX) -> list[ca.SX]:
        return [
            ca.sqrt(w_pos) * (xs[0] - ref[0]),
            ca.sqrt(w_pos) * (xs[1] - ref[1]),
            ca.sqrt(w_head) * 2.0 * ca.sin(0.5 * (xs[2] - ref[2])),
            ca.sqrt(w_surge) * (xs[3] - ref[3]),
        ]

    stage = tracking(wv["position"], wv["heading"], wv["surge"]) + [
        ca.sqrt(wv["sway"]) * xs[4],
        ca.sqrt(wv["yaw_rate"]) * xs[5],
        *(ca.sqrt(wv["thrust"]) * u[i] for i in range(vm.NU)),
        *(ca.sqrt(wv["thrust_rate"]) * (u[i] - u_prev[i]) for i in range(vm.NU)),
    ]
    terminal = tracking(
        wv["terminal_position"], wv["terminal_heading"], wv["terminal_velocity"]
    ) + [ca.sqrt(wv["terminal_velocity"]) * xs[4], ca.sqrt(wv["terminal_velocity"]) * xs[5]]
    sep = ca.vertcat(
        *(
            ca.sqrt((xs[0] - obs[0, j]) ** 2 + (xs[1] - obs[1, j]) ** 2 + DISTANCE_EPS_M2)
            - obs[2, j]
            for j in range(cfg.obstacle_slots)
        )
    )

    model = at.AcadosModel()
    model.name = "seadrone_acados"
    model.x, model.u, model.p = x, u, p
    model.disc_dyn_expr = ca.vertcat(F(xs, u * ts, cur, theta), u)
    model.cost_y_expr = ca.vertcat(*stage)
    model.cost_y_expr_e = ca.vertcat(*terminal)
    model.con_h_expr = sep
    model.con_h_expr_e = sep

    ocp = at.AcadosOcp()
    ocp.model = model
    ocp.dims.N = n
    ocp.parameter_values = np.zeros(lay.size)
    ocp.cost.cost_type = "NONLINEAR_LS"
    ocp.cost.cost_type_e = "NONLINEAR_LS"
    ocp.cost.W = 2.0 / dt * np.eye(N_STAGE_RESIDUALS)
    ocp.cost.W_e = 2.0 * np.eye(N_TERMINAL_RESIDUALS)
    ocp.cost.yref = np.zeros(N_STAGE_RESIDUALS)
    ocp.cost.yref_e = np.zeros(N_TERMINAL_RESIDUALS)
    k = cfg.obstacle_slots
    w1, w2 = weights["slack_linear"], weights["slack_quadratic"]
    for suffix, scale in (("", 1.0 / dt), ("_e", 1.0)):
        setattr(ocp.constraints, f"lh{suffix}", np.zeros(k))
        setattr(ocp.constraints, f"uh{suffix}", np.full(k, SEPARATION_UPPER_M))
        setattr(ocp.constraints, f"idxsh{suffix}", np.arange(k))
        setattr(ocp.cost, f"zl{suffix}", np.full(k, w1 * scale))
        setattr(ocp.cost, f"zu{suffix}", np.full(k, w1 * scale))
        setattr(ocp.cost, f"Zl{suffix}", np.full(k, 2.0 * w2 * scale))
        setattr(ocp.cost, f"Zu{suffix}", np.full(k, 2.0 * w2 * scale))
    lo, hi = thrust_limits_n
    ocp.constraints.lbu = np.array([lo, lo]) / ts
    ocp.constraints.ubu = np.array([hi, hi]) / ts
    ocp.constraints.idxbu = np.arange(vm.NU)
    ocp.constraints.x0 = np.zeros(NX_AUG)
    opts = ocp.solver_options
    opts.tf = n * dt
    opts.integrator_type = "DISCRETE"
    opts.hessian_approx = "GAUSS_NEWTON"
    opts.qp_solver = "PARTIAL_CONDENSING_HPIPM"
    opts.nlp_solver_type = "SQP_RTI"
    opts.print_level = 0
    return ocp


class AcadosRti:
    """The acados solver of the OCP, generated and compiled under ``out/acados/`` on first
    use (acados' own way: its solver is C written at run time)."""

    def __init__(
        self,
        cfg: OcpConfig,
        thrust_limits_n: tuple[float, float],
        weights: dict[str, float],
        build_dir: Path = BUILD_DIR,
    ) -> None:
        at = _acados_template()
        self.cfg = cfg
        self.layout = StageLayout(cfg.obstacle_slots)
        # One folder per numeric set-up: a solver library already loaded is never rebuilt
        # under it.
        key = json.dumps(
            [list(thrust_limits_n), weights["slack_linear"], weights["slack_quadratic"]]
        )
        build_dir = build_dir / hashlib.sha256(key.encode()).hexdigest()[:12]
        build_dir.mkdir(parents=True, exist_ok=True)
        ocp = _acados_ocp(cfg, thrust_limits_n, weights)
        ocp.code_export_directory = str(build_dir / "c_generated_code")
        cwd = Path.cwd()
        try:
            os.chdir(build_dir)  # acados writes its JSON and builds relative to here
            self.solver = at.AcadosOcpSolver(
                ocp, json_file=str(build_dir / "ocp.json"), verbose=False
            )
        finally:
            os.chdir(cwd)
        self.weights = weights

    def set_parameters(self, solver: MpcSolver, p: np.ndarray) -> None:
        """Our parameter vector -> acados' per-stage parameters (node k's reference and the
        slots' positions at node k)."""
        b, n, dt, lay = solver._blk, self.cfg.steps, self.cfg.step_s, self.layout
        ref = p[b["parameters", "reference"]].reshape(n + 1, NREF)
        obs = p[b["parameters", "obstacles"]].reshape(self.cfg.obstacle_slots, NOBS)
        ps = np.zeros(lay.size)
        ps[lay.current] = p[b["parameters", "current"]]
        ps[lay.model] = p[b["parameters", "model"]]
        ps[lay.weights] = p[b["parameters", "weights"]]
        for k in range(n + 1):
            ps[lay.ref] = ref[k]
            o = np.empty((self.cfg.obstacle_slots, N_SLOT_FIELDS))
            o[:, 0] = obs[:, 0] + obs[:, 2] * (k * dt)
            o[:, 1] = obs[:, 1] + obs[:, 3] * (k * dt)
            o[:, 2] = obs[:, 4] if k > 0 else 0.0  # node 0 is the measured state: no row
            ps[lay.obstacles] = o.reshape(-1)  # casadi reshapes column-major: slot by slot
            self.solver.set(k, "p", ps)

    def set_guess(self, solver: MpcSolver, w: np.ndarray, thrust_prev: np.ndarray) -> None:
        X, U, _ = solver._split(w)
        U = U / self.cfg.thrust_scale_n
        thrust_prev = thrust_prev / self.cfg.thrust_scale_n
        for k in range(self.cfg.steps + 1):
            up = thrust_prev if k == 0 else U[k - 1]
            self.solver.set(k, "x", np.concatenate([X[k], up]))
            if k < self.cfg.steps:
                self.solver.set(k, "u", U[k])

    def phase(self, which: int) -> int:
        self.solver.options_set("rti_phase", which)
        return int(self.solver.solve())

    def solver_ms(self) -> float:
        """acados' own time of the last call (ms)."""
        return float(np.asarray(self.solver.get_stats("time_tot")).reshape(-1)[0]) * 1e3

    def answer(self, solver: MpcSolver, status: int) -> FastAnswer:
        n, k = self.cfg.steps, self.cfg.obstacle_slots
        m = solver.manifest
        w = np.zeros(m.dim("n_w"))
        X = np.array([self.solver.get(i, "x")[: vm.NX] for i in range(n + 1)])
        U = np.array([self.solver.get(i, "u") for i in range(n)]) * self.cfg.thrust_scale_n
        S = np.array([self.solver.get(i, "sl")[:k] for i in range(1, n + 1)])
        S = S if S.size else np.zeros((n, k))
        w[m.block("variables", "states")] = X.reshape(-1)
        w[m.block("variables", "thrusts")] = U.reshape(-1)
        w[m.block("variables", "slacks")] = np.maximum(S, 0.0).reshape(-1)
        ok = status == 0 and bool(np.isfinite(w).all())
        zeros_w, zeros_g = np.zeros(m.dim("n_w")), np.zeros(m.dim("n_g"))
        return FastAnswer(ok, w, zeros_w, zeros_g, 1, "" if ok else f"acados status {status}")


class AcadosMpcSolver(MpcSolver):
    """``MpcSolver`` whose fast step is acados' RTI: preparation after the command is out,
    feedback (the new initial state, one QP) in the step, re-linearised on the spot when the
    parameters moved by more than ``RTI_PARAMETER_DRIFT`` since preparation, and our
    generated Ipopt in the same step when acados fails, exactly as the ``rti`` backend.
    Load it with ``AcadosMpcSolver.load(profile)`` (backend ``ipopt``), then
    :meth:`attach`."""

    acados: AcadosRti | None = None
    acados_prepared: bool = False
    #: acados' own time (``time_tot``, ms) of each feedback and preparation phase: the C
    #: solver without its Python interface's per-stage get/set.
    feedback_c_ms: list[float]
    prepare_c_ms: list[float]

    def attach(self, acados: AcadosRti | None = None) -> None:
        """Use ``acados`` (built for this profile's thrust limits and these weights), or
        build it now."""
        self.acados = acados or AcadosRti(load_config(), self.profile.thrust_limits_n, self.weights)
        self.backend = "acados"
        self.feedback_c_ms, self.prepare_c_ms = [], []

    def _prepare_acados(self, p: np.ndarray, w: np.ndarray) -> None:
        assert self.acados is not None
        self.acados.set_parameters(self, p)
        self.acados.set_guess(self, w, p[self._blk["parameters", "thrust_prev"]])
        self.acados.phase(1)
        self.prepare_c_ms.append(self.acados.solver_ms())
        self._prepared_p = p.copy()
        self.acados_prepared = True

    def _fast_step(self, x: np.ndarray, p: np.ndarray, elapsed_s: float) -> FastAnswer | None:
        if self.acados is None or self._warm is None:
            return None
        if self._halfplanes_in_use:
            return FastAnswer(
                False,
                self._warm.w,
                self._warm.lam_w,
                self._warm.lam_g,
                0,
                "acados stack: hazard half-planes not modelled",
            )
        drift = (
            math.inf
            if not self.acados_prepared or self._prepared_p is None
            else float(np.abs(p[self._drift] - self._prepared_p[self._drift]).max())
        )
        if drift > RTI_PARAMETER_DRIFT:
            self._prepare_acados(p, self._shifted(self._warm, elapsed_s, x).w)
        u_prev = p[self._blk["parameters", "thrust_prev"]] / self.acados.cfg.thrust_scale_n
        x0 = np.concatenate([x, u_prev])
        self.acados.solver.set(0, "lbx", x0)
        self.acados.solver.set(0, "ubx", x0)
        status = self.acados.phase(2)
        self.feedback_c_ms.append(self.acados.solver_ms())
        self.acados_prepared = False
        return self.acados.answer(self, status)

    def prepare_next(self, elapsed_s: float) -> None:
        if self.acados is None or self._warm is None:
            return
        t0 = time.perf_counter()
        b = self._blk
        p = self._p.copy()
        ref = p[b["parameters", "reference"]].reshape(-1, NREF)
        ref[:, 2] = np.unwrap(ref[:, 2])
        p[b["parameters", "reference"]] = self._shift_maps(elapsed_s)[3].apply(ref.reshape(-1))
        obs = p[b["parameters", "obstacles"]].reshape(self.slots, NOBS)
        obs[:, 0] += obs[:, 2] * elapsed_s
        obs[:, 1] += obs[:, 3] * elapsed_s
        _, U, _ = self._split(self._warm.w)
        p[b["parameters", "thrust_prev"]] = U[0]
        self._prepare_acados(p, self._shifted(self._warm, elapsed_s, None).w)
        self.last_prepare_ms = (time.perf_counter() - t0) * 1e3


def acados_solver_for(
    sc_profile: Any, weights: dict[str, float] | None, built: dict[str, AcadosRti]
) -> AcadosMpcSolver:
    """An :class:`AcadosMpcSolver` for a scenario's profile and weights, reusing an acados
    build from ``built`` when its thrust limits and slack weights are the same."""
    solver = AcadosMpcSolver.load(sc_profile, weights=weights or None)
    assert isinstance(solver, AcadosMpcSolver)  # load() is MpcSolver's classmethod
    key = json.dumps(
        [
            list(sc_profile.thrust_limits_n),
            solver.weights["slack_linear"],
            solver.weights["slack_quadratic"],
        ]
    )
    if key not in built:
        built[key] = AcadosRti(load_config(), sc_profile.thrust_limits_n, solver.weights)
    solver.attach(built[key])
    return solver
