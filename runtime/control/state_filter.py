"""Velocity-aided smoothing of the GPS position the control loop feeds to the MPC.

Raw GNSS fixes jitter by decimetres from sample to sample. The MPC's terminal weights turn
that jitter into thrust (tens of newtons at the goal, where it should rest), so the loop
smooths position with the velocity it is also given, then moves the estimate forward by the
age of the fix (the fix is up to one control period old when the step runs)::

    symbol  code name        unit  meaning
    ------  ---------------  ----  -------------------------------------------------------
    p_k     _xy_m            m     smoothed ENU position at the time of fix k
    z_k     x_m, y_m         m     fix k (GLOBAL_POSITION_INT through pymap3d)
    v_k     velocity_enu     m/s   ground velocity with fix k (ENU)
    a       position_gain    -     weight of a new fix, 0 < a <= 1 (1: no smoothing)

    predict   p_k^- = p_{k-1} + v_{k-1} (t_k - t_{k-1})
    correct   p_k   = p_k^- + a (z_k - p_k^-)
    output    p(t)  = p_k + v_k (t - t_k)

With white fix noise sigma the smoothed noise is sigma sqrt(a / (2 - a)) (0.2 m -> 0.06 m at
a = 0.15); because the prediction uses the measured velocity, a boat at constant velocity
is followed without lag. A gap longer than ``max_gap_s`` or a jump larger than ``max_jump_m``
restarts from the fix (better a noisy truth than a smooth fiction).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PositionFilterConfig:
    """``[filter]`` in the runtime config."""

    position_gain: float = 0.15
    max_gap_s: float = 1.0
    max_jump_m: float = 5.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.position_gain) and 0.0 < self.position_gain <= 1.0):
            raise ValueError(f"position_gain must be in (0, 1], got {self.position_gain!r}")
        for name in ("max_gap_s", "max_jump_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be > 0, got {value!r}")


class PositionFilter:
    """One filter per run; feed every step, it folds in each fix once (by its time)."""

    def __init__(self, config: PositionFilterConfig | None = None) -> None:
        self.config = config or PositionFilterConfig()
        self._xy_m: np.ndarray | None = None
        self._v_m_s = np.zeros(2)
        self._t_s = -math.inf
        self.restarts = 0

    def reset(self) -> None:
        self._xy_m = None
        self._t_s = -math.inf

    def update(
        self,
        x_m: float,
        y_m: float,
        velocity_enu_m_s: np.ndarray,
        fix_s: float,
        now_s: float,
    ) -> tuple[float, float]:
        """The smoothed position at ``now_s`` given the newest fix (taken at ``fix_s``)."""
        z = np.array([x_m, y_m], dtype=float)
        v = np.asarray(velocity_enu_m_s, dtype=float).reshape(2)
        cfg = self.config
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(v))):
            raise ValueError("position filter: non-finite fix or velocity")
        if fix_s > self._t_s:
            if self._xy_m is None or fix_s - self._t_s > cfg.max_gap_s:
                self._restart(z)
            else:
                predicted = self._xy_m + self._v_m_s * (fix_s - self._t_s)
                if float(np.hypot(*(z - predicted))) > cfg.max_jump_m:
                    self._restart(z)
                else:
                    self._xy_m = predicted + cfg.position_gain * (z - predicted)
            self._v_m_s = v
            self._t_s = fix_s
        assert self._xy_m is not None
        out = self._xy_m + self._v_m_s * max(0.0, now_s - self._t_s)
        return float(out[0]), float(out[1])

    def _restart(self, z: np.ndarray) -> None:
        if self._xy_m is not None:
            self.restarts += 1
        self._xy_m = z.copy()
