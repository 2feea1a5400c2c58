"""The fast solver (``generated/seadrone_sqp.c``, plain C + libm) through cffi.

Two ways to use the same OCP as the Ipopt solver, both warm-started from the previous plan:

* ``sqp``  CasADi's generated sqpmethod (exact Hessian, L1-merit line search, qrqp QPs) run
  to its tolerances (``tol_pr``, ``tol_du`` in the manifest) within ``max_iter`` iterations;
* ``rti``  real-time iteration: after a step has been sent, :meth:`prepare` linearises the
  OCP at the shifted plan (Gauss-Newton Hessian, gradient, constraint Jacobian, with the
  parameters predicted one period ahead); when the next state arrives, :meth:`feedback`
  only puts it into the initial-state rows and solves one QP. The feedback delay is that QP.

Every answer is checked (finite, bounds, the QP's linearised constraints, the linearisation
point's dynamics defect); the caller falls back to Ipopt in the same step when a check fails.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cffi
import numpy as np

from .solver_types import Manifest, SolverLoadError, WarmStart, cdef_from_header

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


@dataclass
class _Linearisation:
    w: np.ndarray
    h: np.ndarray
    grad: np.ndarray
    jac: np.ndarray
    g: np.ndarray
    lam_w: np.ndarray
    lam_g: np.ndarray
    defect: float


@dataclass
class FastSolver:
    manifest: Manifest
    lib: Any
    ffi: Any
    sqp_max_iter: int = 10  # from the manifest at load; a run may lower it
    _rows: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    _cols: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    _lin: _Linearisation | None = None

    @classmethod
    def load(cls, manifest: Manifest, library: Path) -> FastSolver:
        if not library.exists():
            raise SolverLoadError(f"{library}: fast solver library not found (run `make build`)")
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
        solver._read_jacobian_pattern()
        return solver

    def _read_jacobian_pattern(self) -> None:
        sp = self.lib.rti_data_sparsity_out(2)
        nrow, ncol = int(sp[0]), int(sp[1])
        colind = np.array([sp[2 + i] for i in range(ncol + 1)], dtype=np.int64)
        nnz = int(colind[-1])
        self._rows = np.array([sp[3 + ncol + k] for k in range(nnz)], dtype=np.int64)
        self._cols = np.repeat(np.arange(ncol), np.diff(colind))
        if nrow != self.manifest.dim("n_g") or ncol != self.manifest.dim("n_w"):
            raise SolverLoadError("fast solver's Jacobian does not match the manifest dimensions")

    def _ptr(self, a: np.ndarray) -> Any:
        return self.ffi.cast("double *", self.ffi.from_buffer(a))

    # ---- checks ---------------------------------------------------------------------------
    @staticmethod
    def _violation(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
        return float(np.max(np.maximum(lo - v, 0.0) + np.maximum(v - hi, 0.0), initial=0.0))

    def _jac_times(self, jac: np.ndarray, dw: np.ndarray) -> np.ndarray:
        return np.bincount(
            self._rows, weights=jac * dw[self._cols], minlength=self.manifest.dim("n_g")
        )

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
        m = self.manifest
        w = np.zeros(m.dim("n_w"))
        g = np.zeros(m.dim("n_g"))
        lam_w = np.zeros(m.dim("n_w"))
        lam_g = np.zeros(m.dim("n_g"))
        f = np.zeros(1)
        rc = self.lib.seadrone_sqp_solve(
            self.sqp_max_iter,
            self._ptr(p),
            self._ptr(guess.w),
            self._ptr(guess.lam_w),
            self._ptr(guess.lam_g),
            self._ptr(lbw),
            self._ptr(ubw),
            self._ptr(lbg),
            self._ptr(ubg),
            self._ptr(w),
            self._ptr(f),
            self._ptr(g),
            self._ptr(lam_w),
            self._ptr(lam_g),
        )
        iters = int(self.lib.seadrone_sqp_last_iterations())
        reason = ""
        if rc != 0:
            reason = f"sqp evaluation error {rc}"
        elif not self.lib.seadrone_sqp_last_converged():
            reason = f"sqp did not converge in {iters} iterations"
        elif not (np.all(np.isfinite(w)) and np.isfinite(f[0])):
            reason = "sqp returned non-finite values"
        else:
            viol = max(self._violation(g, lbg, ubg), self._violation(w, lbw, ubw))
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
        m = self.manifest
        h = np.zeros(int(self.lib.seadrone_rti_nnz_h()))
        jac = np.zeros(int(self.lib.seadrone_rti_nnz_jac_g()))
        grad = np.zeros(m.dim("n_w"))
        g = np.zeros(m.dim("n_g"))
        w = ws.w.copy()
        rc = self.lib.seadrone_rti_prepare(
            self._ptr(p), self._ptr(w), self._ptr(h), self._ptr(grad), self._ptr(jac), self._ptr(g)
        )
        dyn = m.block("constraints", "dynamics")
        defect = float(np.max(np.abs(g[dyn][6:]), initial=0.0))  # rows 0-5 are x0, set later
        finite = all(np.all(np.isfinite(a)) for a in (h, grad, jac, g))
        if rc != 0 or not finite:
            self._lin = None
            return
        self._lin = _Linearisation(w, h, grad, jac, g, ws.lam_w.copy(), ws.lam_g.copy(), defect)

    def feedback(
        self, x0: np.ndarray, lbw: np.ndarray, ubw: np.ndarray, lbg: np.ndarray, ubg: np.ndarray
    ) -> FastAnswer:
        m = self.manifest
        lin = self._lin
        self._lin = None  # one QP per linearisation
        n_w, n_g = m.dim("n_w"), m.dim("n_g")
        if lin is None:
            return FastAnswer(
                False, np.zeros(n_w), np.zeros(n_w), np.zeros(n_g), 0, "rti not prepared"
            )
        if lin.defect > RTI_MAX_DEFECT:
            return FastAnswer(
                False,
                lin.w,
                lin.lam_w,
                lin.lam_g,
                0,
                f"rti linearisation point has dynamics defect {lin.defect:.2f}",
            )
        # Infinite bounds stay infinite through the subtraction (inf - finite = inf).
        lba = lbg - lin.g
        uba = ubg - lin.g
        lba[:6] = uba[:6] = x0 - lin.w[:6]  # the new state enters here, and only here
        lbx = lbw - lin.w
        ubx = ubw - lin.w
        dw = np.zeros(n_w)
        cost = np.zeros(1)
        lam_a = np.zeros(n_g)
        lam_x = np.zeros(n_w)
        dw0 = np.zeros(n_w)
        rc = self.lib.seadrone_rti_qp(
            self._ptr(lin.h),
            self._ptr(lin.grad),
            self._ptr(lin.jac),
            self._ptr(lba),
            self._ptr(uba),
            self._ptr(lbx),
            self._ptr(ubx),
            self._ptr(dw0),
            self._ptr(lin.lam_w),
            self._ptr(lin.lam_g),
            self._ptr(dw),
            self._ptr(cost),
            self._ptr(lam_a),
            self._ptr(lam_x),
        )
        w = lin.w + dw
        reason = ""
        if rc != 0:
            reason = f"rti qp error {rc}"
        elif not np.all(np.isfinite(dw)):
            reason = "rti qp returned non-finite values"
        else:
            lin_viol = self._violation(self._jac_times(lin.jac, dw), lba, uba)
            box_viol = self._violation(w, lbw, ubw)
            if max(lin_viol, box_viol) > FEASIBILITY_TOL * max(1.0, float(np.max(np.abs(dw)))):
                reason = f"rti qp not solved (violation {max(lin_viol, box_viol):.2e})"
        return FastAnswer(not reason, w, lam_x, lam_a, 1, reason)
