"""The fast solver (``generated/seadrone_sqp.c``, plain C + libm) through cffi.

Two ways to use the same OCP as the Ipopt solver, both warm-started from the previous plan:

* ``sqp``  CasADi's generated sqpmethod (regularised exact Hessian, L1-merit line search,
  qrqp QPs) run to its tolerances (``tol_pr``, ``tol_du`` in the manifest) within
  ``max_iter`` iterations;
* ``rti``  real-time iteration: after a step has been sent, :meth:`prepare` linearises the
  OCP at the shifted plan (Gauss-Newton Hessian, gradient, constraint Jacobian, with the
  parameters predicted one period ahead); when the next state arrives, :meth:`feedback`
  only puts it into the initial-state rows and solves one QP (qrqp with only the obstacle
  slots in use; with ``rti_qp = "ipm"`` first the structured interior point of
  ``design/rti_riccati.py``). The feedback delay is that QP.

The library works in scaled variables (``w = scale * w_fast``, ``fast_solver.variable_scale``
in the manifest: thrusts divided by the cost's thrust scale); this module scales in and out,
so callers see the OCP's own variables and multipliers.

Every answer is checked (finite, bounds, the QP's linearised constraints, the linearisation
point's dynamics defect); the caller falls back to Ipopt in the same step when a check fails.
Arrays in a :class:`FastAnswer` are this solver's buffers: valid until its next call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cffi
import numpy as np

from seadrone.runtime.control.solver_types import (
    Manifest,
    SolverLoadError,
    WarmStart,
    cdef_from_header,
    verify_library,
)

RTI_MAX_DEFECT = 0.5  # largest dynamics defect (m, rad, m/s) of a usable linearisation point
FEASIBILITY_TOL = 1e-5  # bound and linear-constraint violation accepted from a QP or SQP


@dataclass
class FastAnswer:
    ok: bool
    w: np.ndarray
    lam_w: np.ndarray
    lam_g: np.ndarray
    iterations: int
    reason: str = ""


class _Buffers:
    """Arrays handed to C, allocated once, with their cffi pointers cast once."""

    def __init__(self, ffi: Any, **sizes: int) -> None:
        self.arrays: dict[str, np.ndarray] = {}
        self.ptrs: dict[str, Any] = {}
        for name, n in sizes.items():
            a = np.zeros(n)
            self.arrays[name] = a
            self.ptrs[name] = ffi.cast("double *", ffi.from_buffer(a))


@dataclass
class _Linearisation:
    w: np.ndarray  # scaled linearisation point
    lam_w: np.ndarray  # scaled multipliers of the plan it came from
    lam_g: np.ndarray
    defect: float


@dataclass
class FastSolver:
    manifest: Manifest
    lib: Any
    ffi: Any
    sqp_max_iter: int = 10  # from the manifest at load; a run may lower it
    _lin: _Linearisation | None = None
    _scale: np.ndarray = field(default_factory=lambda: np.ones(0))
    _inv_scale: np.ndarray = field(default_factory=lambda: np.ones(0))
    _buf: _Buffers | None = None
    #: "qrqp": qrqp with the obstacle slots in use (the default); "ipm": the structured
    #: interior point first, qrqp when it does not converge (docs/solver.md: measured, and
    #: why it is not the default yet: its answers stop ~1e-8 from the QP's vertex, and in
    #: the pier-across closed loop RTI alone then stalls at the corner, where qrqp's failed
    #: QPs had handed the steps to Ipopt).
    rti_qp: str = "qrqp"
    last_qp_method: str = ""  # "ipm" (the structured interior point) or "qrqp" (its fallback)
    last_qp_iterations: int = 0  # the interior point's, of the last feedback
    qrqp_fallbacks: int = 0  # feedbacks the interior point handed to qrqp, since load

    @classmethod
    def load(cls, manifest: Manifest, library: Path) -> FastSolver:
        if not library.exists():
            raise SolverLoadError(f"{library}: fast solver library not found (run `make build`)")
        verify_library(library)
        ffi = cffi.FFI()
        ffi.cdef(cdef_from_header(manifest.path.with_name("seadrone_sqp.h").read_text()))
        try:
            lib = ffi.dlopen(str(library))
        except OSError as e:
            raise SolverLoadError(f"{library}: cannot be loaded ({e})") from None
        want = manifest.data["fast_solver"]["manifest_id"]
        got = ffi.string(lib.seadrone_sqp_manifest_id()).decode()
        if got != want:
            raise SolverLoadError(
                f"{library}: built from {got}, manifest says {want} (run `make build`)"
            )
        solver = cls(manifest, lib, ffi, int(manifest.data["fast_solver"]["options"]["max_iter"]))
        solver._setup()
        return solver

    def _setup(self) -> None:
        m, lib = self.manifest, self.lib
        n_w, n_g = m.dim("n_w"), m.dim("n_g")
        sp = lib.rti_data_sparsity_out(2)
        if int(sp[0]) != n_g or int(sp[1]) != n_w:
            raise SolverLoadError("fast solver's Jacobian does not match the manifest dimensions")
        if int(lib.seadrone_rti_max_slots()) != m.slots:
            raise SolverLoadError("fast solver's QP variants do not match the obstacle slots")
        self._scale = np.ones(n_w)
        for block, s in self.manifest.data["fast_solver"]["variable_scale"].items():
            self._scale[m.block("variables", block)] = float(s)
        self._inv_scale = 1.0 / self._scale
        self._buf = _Buffers(
            self.ffi,
            # sqp
            w0=n_w,
            lam_w0=n_w,
            lbw=n_w,
            ubw=n_w,
            w=n_w,
            f=1,
            g=n_g,
            lam_w=n_w,
            lam_g=n_g,
            # rti
            lin_w=n_w,
            lin_lam_w=n_w,
            lin_lam_g=n_g,
            h=int(lib.seadrone_rti_nnz_h()),
            grad=n_w,
            jac=int(lib.seadrone_rti_nnz_jac_g()),
            lin_g=n_g,
            lba=n_g,
            uba=n_g,
            lbx=n_w,
            ubx=n_w,
            dw0=n_w,
            dw=n_w,
            cost=1,
            lam_a=n_g,
            lam_x=n_w,
            violation=1,
        )
        # Answers in the OCP's variables (what FastAnswer hands out).
        self._out_w = np.zeros(n_w)
        self._out_lam_w = np.zeros(n_w)
        self._out_lam_g = np.zeros(n_g)
        dyn = m.block("constraints", "dynamics")
        self._dyn_tail = slice(dyn.start + 6, dyn.stop)
        # Resolve every entry point now: cffi binds them on first use, and the first control
        # step should not pay for that.
        for name in (
            "seadrone_sqp_solve",
            "seadrone_rti_prepare",
            "seadrone_rti_ipm",
            "seadrone_rti_qp",
        ):
            getattr(lib, name)

    def warm_up(
        self,
        p: np.ndarray,
        guess: WarmStart,
        lbw: np.ndarray,
        ubw: np.ndarray,
        lbg: np.ndarray,
        ubg: np.ndarray,
    ) -> None:
        """Run every entry point once (one SQP iteration, a preparation, both QP solvers)
        and forget the answers: see ``MpcSolver``'s load."""
        max_iter, self.sqp_max_iter = self.sqp_max_iter, 1
        try:
            self.sqp(p, guess, lbw, ubw, lbg, ubg)
        finally:
            self.sqp_max_iter = max_iter
        self.prepare(p, guess)
        self.feedback(guess.w[:6], lbw, ubw, lbg, ubg)
        self._qrqp(None, True)  # the QP fallback too, on the data feedback left
        self.forget()
        self.qrqp_fallbacks = 0

    def _ptr(self, a: np.ndarray) -> Any:
        return self.ffi.cast("double *", self.ffi.from_buffer(a))

    @staticmethod
    def _violation(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
        return max(0.0, float(np.maximum(lo - v, v - hi).max()))

    # ---- sqp -----------------------------------------------------------------------------
    def sqp(
        self,
        p: np.ndarray,
        guess: WarmStart,
        lbw: np.ndarray,
        ubw: np.ndarray,
        lbg: np.ndarray,
        ubg: np.ndarray,
    ) -> FastAnswer:
        b = self._buf
        assert b is not None
        a, q = b.arrays, b.ptrs
        inv, sc = self._inv_scale, self._scale
        np.multiply(guess.w, inv, out=a["w0"])
        np.multiply(guess.lam_w, sc, out=a["lam_w0"])  # d/dw_fast = scale * d/dw
        np.multiply(lbw, inv, out=a["lbw"])
        np.multiply(ubw, inv, out=a["ubw"])
        rc = self.lib.seadrone_sqp_solve(
            self.sqp_max_iter,
            self._ptr(p),
            q["w0"],
            q["lam_w0"],
            self._ptr(guess.lam_g),
            q["lbw"],
            q["ubw"],
            self._ptr(lbg),
            self._ptr(ubg),
            q["w"],
            q["f"],
            q["g"],
            q["lam_w"],
            q["lam_g"],
        )
        w = np.multiply(a["w"], sc, out=self._out_w)
        lam_w = np.multiply(a["lam_w"], inv, out=self._out_lam_w)
        lam_g = self._out_lam_g
        lam_g[:] = a["lam_g"]
        iters = int(self.lib.seadrone_sqp_last_iterations())
        reason = ""
        if rc != 0:
            reason = f"sqp evaluation error {rc}"
        elif not self.lib.seadrone_sqp_last_converged():
            reason = f"sqp did not converge in {iters} iterations"
        elif not (math.isfinite(float(w.sum())) and math.isfinite(float(a["f"][0]))):
            reason = "sqp returned non-finite values"
        else:
            viol = max(self._violation(a["g"], lbg, ubg), self._violation(w, lbw, ubw))
            if viol > FEASIBILITY_TOL:
                reason = f"sqp plan violates its constraints by {viol:.2e}"
        return FastAnswer(not reason, w, lam_w, lam_g, iters, reason)

    # ---- real-time iteration --------------------------------------------------------------
    def forget(self) -> None:
        self._lin = None

    @property
    def prepared(self) -> bool:
        return self._lin is not None

    def prepare(self, p: np.ndarray, ws: WarmStart) -> None:
        """Linearise at ``ws`` (already shifted to the next step) with parameters ``p``."""
        b = self._buf
        assert b is not None
        a, q = b.arrays, b.ptrs
        np.multiply(ws.w, self._inv_scale, out=a["lin_w"])
        np.multiply(ws.lam_w, self._scale, out=a["lin_lam_w"])
        a["lin_lam_g"][:] = ws.lam_g
        rc = self.lib.seadrone_rti_prepare(
            self._ptr(p), q["lin_w"], q["h"], q["grad"], q["jac"], q["lin_g"]
        )
        finite = all(math.isfinite(float(a[k].sum())) for k in ("h", "grad", "jac", "lin_g"))
        if rc != 0 or not finite:
            self._lin = None
            return
        defect = float(np.max(np.abs(a["lin_g"][self._dyn_tail]), initial=0.0))  # 0-5: x0
        self._lin = _Linearisation(a["lin_w"], a["lin_lam_w"], a["lin_lam_g"], defect)

    def feedback(
        self,
        x0: np.ndarray,
        lbw: np.ndarray,
        ubw: np.ndarray,
        lbg: np.ndarray,
        ubg: np.ndarray,
        slots: int | None = None,
        halfplanes: bool = True,
    ) -> FastAnswer:
        """One QP from the prepared linearisation with the new state ``x0``. ``slots`` is
        the number of obstacle slots in use (they come first; the others are inert); the
        QP then leaves the inert ones out. None means all of them. ``halfplanes`` False
        leaves the hazard half-planes out (all of them must be inert then)."""
        lin = self._lin
        self._lin = None  # one QP per linearisation
        if lin is None:
            return self._unanswered("rti not prepared")
        if lin.defect > RTI_MAX_DEFECT:
            return self._unanswered(f"rti linearisation point has dynamics defect {lin.defect:.2f}")
        b = self._buf
        assert b is not None
        a = b.arrays
        inv = self._inv_scale
        # Infinite bounds stay infinite through the subtraction (inf - finite = inf).
        lba, uba, lbx, ubx = a["lba"], a["uba"], a["lbx"], a["ubx"]
        np.subtract(lbg, a["lin_g"], out=lba)
        np.subtract(ubg, a["lin_g"], out=uba)
        lba[:6] = uba[:6] = x0 - lin.w[:6]  # the new state enters here, and only here
        np.multiply(lbw, inv, out=lbx)
        lbx -= lin.w
        np.multiply(ubw, inv, out=ubx)
        ubx -= lin.w
        if self.rti_qp != "ipm":
            self.last_qp_iterations = 0
            self.last_qp_method = "qrqp"
            rc = self._qrqp(slots, halfplanes)
        else:
            rc = self._ipm_or_qrqp(slots, halfplanes)
        w = np.add(lin.w, a["dw"], out=self._out_w)
        w *= self._scale
        lam_w = np.multiply(a["lam_x"], inv, out=self._out_lam_w)
        lam_g = self._out_lam_g
        lam_g[:] = a["lam_a"]
        viol = float(a["violation"][0])
        reason = ""
        if rc != 0:
            reason = f"rti qp error {rc}"
        elif not math.isfinite(viol):
            reason = "rti qp returned non-finite values"
        elif not self._feasible(viol, a["dw"]):
            reason = f"rti qp not solved (violation {viol:.2e})"
        return FastAnswer(not reason, w, lam_w, lam_g, 1, reason)

    @staticmethod
    def _feasible(violation: float, dw: np.ndarray) -> bool:
        return math.isfinite(violation) and violation <= FEASIBILITY_TOL * max(
            1.0, float(np.abs(dw).max())
        )

    def _ipm_or_qrqp(self, slots: int | None, halfplanes: bool) -> int:
        b = self._buf
        assert b is not None
        a, q = b.arrays, b.ptrs
        rc = int(
            self.lib.seadrone_rti_ipm(
                q["h"],
                q["grad"],
                q["jac"],
                q["lba"],
                q["uba"],
                q["lbx"],
                q["ubx"],
                q["dw"],
                q["cost"],
                q["lam_a"],
                q["lam_x"],
                q["violation"],
            )
        )
        self.last_qp_iterations = int(self.lib.seadrone_rti_ipm_iterations())
        self.last_qp_method = "ipm"
        if rc != 0 or not self._feasible(float(a["violation"][0]), a["dw"]):
            # The structured interior point did not converge (or met a structure it does
            # not take): the general sparse active-set QP of the same problem answers.
            rc = self._qrqp(slots, halfplanes)
            self.last_qp_method = "qrqp"
            self.qrqp_fallbacks += 1
        return rc

    def _qrqp(self, slots: int | None, halfplanes: bool) -> int:
        """qrqp on the QP in the buffers, warm-started from the linearisation's multipliers,
        with only the first ``slots`` obstacle slots (and the half-planes if ``halfplanes``)."""
        b = self._buf
        assert b is not None
        q = b.ptrs
        return int(
            self.lib.seadrone_rti_qp(
                self.manifest.slots if slots is None else slots,
                1 if halfplanes else 0,
                q["h"],
                q["grad"],
                q["jac"],
                q["lba"],
                q["uba"],
                q["lbx"],
                q["ubx"],
                q["dw0"],
                q["lin_lam_w"],
                q["lin_lam_g"],
                q["dw"],
                q["cost"],
                q["lam_a"],
                q["lam_x"],
                q["violation"],
            )
        )

    def _unanswered(self, reason: str) -> FastAnswer:
        n_w, n_g = self.manifest.dim("n_w"), self.manifest.dim("n_g")
        return FastAnswer(False, np.zeros(n_w), np.zeros(n_w), np.zeros(n_g), 0, reason)
