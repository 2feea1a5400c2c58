"""Plausibility gates and velocity-aided smoothing of the measurements the loop feeds the MPC.

Every measurement is checked against physics and the vessel's envelope *before* it reaches the
position filter, the current estimator or the guidance (issue 13, item 1). A rejected value is
never used: the position coasts on the velocity-aided prediction, an implausible velocity or
yaw rate is replaced by the last plausible one. Rejections are counted here and logged by the
caller; several in a row give a neutral reason (:attr:`Verdict.neutral_reason`).

Smoothing. Raw GNSS fixes jitter by decimetres from sample to sample. The MPC's terminal
weights turn that jitter into thrust (tens of newtons at the goal, where it should rest), so
the loop smooths position with the velocity it is also given, then moves the estimate forward
by the age of the fix (the fix is up to one control period old when the step runs)::

    symbol  code name        unit  meaning
    ------  ---------------  ----  -------------------------------------------------------
    p_k     _xy_m            m     smoothed ENU position at the time of fix k
    z_k     x_m, y_m         m     fix k (GLOBAL_POSITION_INT through pymap3d)
    v_k     velocity_enu     m/s   ground velocity with fix k (ENU)
    a       position_gain    -     weight of a new fix, 0 < a <= 1 (1: no smoothing)
    V       max_speed_m_s    m/s   the envelope's speed over ground (below)
    e       max_jump_m       m     what GNSS noise alone may move a fix (the gate's floor)

    predict   p_k^- = p_{k-1} + v_{k-1} (t_k - t_{k-1})
    gate      |z_k - p_k^-| <= e + (V + |v_{k-1}|) (t_k - t_{k-1})
    correct   p_k   = p_k^- + a (z_k - p_k^-)
    output    p(t)  = p_k + v_k (t - t_k)

With white fix noise sigma the smoothed noise is sigma sqrt(a / (2 - a)) (0.2 m -> 0.06 m at
a = 0.15); because the prediction uses the measured velocity, a boat at constant velocity
is followed without lag.

The position gate. In ``dt`` the boat cannot have moved more than ``V dt`` from where it was,
and the prediction is within ``|v| dt`` of that, so a fix further than ``e + (V + |v|) dt``
from the prediction is a jump the boat could not have made: it is *rejected* (counted in
``PositionFilter.rejected``), the estimate coasts on the prediction and the fix reaches
neither the estimator nor the guidance, so route progress (forward-only) cannot be moved by
it. Before this gate a jump > ``max_jump_m`` *reset* the filter to the fix, and one glitched
frame moved the route's progress 27 m ahead.

Choices (documented defaults):

* ``max_jump_m = 5.0`` m: the gate's floor, GNSS noise and multipath of a plain (non-RTK)
  receiver; at 10 Hz the WAM-V's envelope adds ``(5.4 + |v|) * 0.1`` ~ 0.7 m per fix.
* ``max_gap_s = 1.0`` s: after a gap in fixes longer than this an accepted fix restarts the
  estimate (the gate has grown with the gap: an outage of T seconds accepts a fix within
  ``e + (V + |v|) T``, a genuinely re-acquired position).
* ``reacquire_fixes = 5``: a sustained real jump (a re-acquired fix after an outage that the
  boat could not have covered, a receiver switching datum) is accepted after this many
  consecutive rejected fixes that agree with *each other* (each within the gate of the
  previous rejected one, predicted by its velocity): the filter then restarts from the
  newest one (``restarts``). Scattered glitches never agree and never restart it.
* ``neutral_after = 3``: this many consecutive rejections (fixes for position, steps for
  velocity and yaw rate) give ``Verdict.neutral_reason``: the caller sends neutral thrust with
  that reason until plausible data returns. With 10 Hz telemetry that is 0.3 s, inside the
  0.5 s the design allows from bad telemetry to neutral; 3 < 5 so a real jump is flown in
  neutral for two fixes, then control resumes from the new position.
* The envelope from the vessel profile (:func:`envelope_from_profile`): speed over ground
  ``V = 1.5 x`` the terminal surge speed at full forward thrust on both thrusters (from the
  profile's surge damping) ``+ 2 m/s`` of water current (the largest prior current the config
  accepts); yaw rate ``R = 2 x`` the steady yaw rate at full differential thrust (from the yaw
  damping) ``+ 0.2 rad/s`` of gyro noise. WAM-V: V = 5.4 m/s, R = 1.96 rad/s (112 deg/s).
  A velocity above ``V`` or a yaw rate above ``R`` is rejected (a gyro reporting 1e30 rad/s).
* Timestamps: a fix older than the last one folded is ignored (out-of-order), a fix stamped
  in the future (``fix_s > now_s`` + 1 ms) is rejected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from seadrone.firmware_bridge.vessel.profile import VesselProfile

#: Envelope margins (module docstring).
SPEED_MARGIN = 1.5
CURRENT_ALLOWANCE_M_S = 2.0
YAW_RATE_MARGIN = 2.0
GYRO_NOISE_RAD_S = 0.2
#: A fix may be stamped this far after ``now_s`` (clock granularity), no further.
_FUTURE_TOLERANCE_S = 1e-3


@dataclass(frozen=True)
class PositionFilterConfig:
    """``[filter]`` in the runtime config (defaults: module docstring)."""

    position_gain: float = 0.15
    max_gap_s: float = 1.0
    max_jump_m: float = 5.0
    reacquire_fixes: int = 5
    neutral_after: int = 3

    def __post_init__(self) -> None:
        if not (math.isfinite(self.position_gain) and 0.0 < self.position_gain <= 1.0):
            raise ValueError(f"position_gain must be in (0, 1], got {self.position_gain!r}")
        for name in ("max_gap_s", "max_jump_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be > 0, got {value!r}")
        for name in ("reacquire_fixes", "neutral_after"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class Envelope:
    """What the vessel can physically do, with margins (module docstring)."""

    max_speed_m_s: float
    max_yaw_rate_rad_s: float


def _positive_root(a: float, b: float, c: float) -> float:
    """The positive root of a x^2 + b x = c (a, b >= 0, not both 0; c > 0)."""
    if a <= 0.0:
        return c / b
    return (-b + math.sqrt(b * b + 4.0 * a * c)) / (2.0 * a)


def envelope_from_profile(profile: VesselProfile) -> Envelope:
    """Speed and yaw-rate limits from the profile's thrust and damping (module docstring)."""
    lo_n, hi_n = profile.thrust_limits_n
    surge_a, surge_b = profile.surge_quadratic_kg_m, profile.surge_linear_kg_s
    yaw_a, yaw_b = profile.yaw_quadratic_kg_m2, profile.yaw_linear_kg_m2_s
    if surge_a + surge_b > 0.0 and hi_n > 0.0:
        u_max = _positive_root(surge_a, surge_b, 2.0 * hi_n)
    else:
        u_max = 10.0  # an undamped profile: no physical bound, take a fast boat's
    torque = profile.arm_m * (hi_n - lo_n)
    r_max = _positive_root(yaw_a, yaw_b, torque) if yaw_a + yaw_b > 0.0 and torque > 0 else 2.0
    return Envelope(
        max_speed_m_s=SPEED_MARGIN * u_max + CURRENT_ALLOWANCE_M_S,
        max_yaw_rate_rad_s=YAW_RATE_MARGIN * r_max + GYRO_NOISE_RAD_S,
    )


#: Without a profile: generous limits of a small boat (what the filter alone is tested with).
DEFAULT_ENVELOPE = Envelope(max_speed_m_s=10.0, max_yaw_rate_rad_s=3.0)


class PositionFilter:
    """One filter per run; feed every step, it folds in each fix once (by its time).

    ``last_accepted`` says whether the newest fix was used; ``rejected`` counts rejected
    fixes, ``rejected_in_a_row`` the current streak, ``restarts`` the re-initialisations.
    """

    def __init__(
        self, config: PositionFilterConfig | None = None, max_speed_m_s: float | None = None
    ) -> None:
        self.config = config or PositionFilterConfig()
        self.max_speed_m_s = (
            DEFAULT_ENVELOPE.max_speed_m_s if max_speed_m_s is None else float(max_speed_m_s)
        )
        self._xy_m: np.ndarray | None = None
        self._v_m_s = np.zeros(2)
        self._t_s = -math.inf
        self.restarts = 0
        self.rejected = 0
        self.rejected_in_a_row = 0
        self.last_accepted = True
        self.last_innovation_m = 0.0
        self.last_gate_m = math.inf
        # The chain of consecutive rejected fixes that agree with each other: newest fix,
        # its velocity and time, and how many agree.
        self._chain: tuple[np.ndarray, np.ndarray, float, int] | None = None

    def reset(self) -> None:
        self._xy_m = None
        self._t_s = -math.inf
        self._chain = None
        self.rejected_in_a_row = 0

    def gate_m(self, dt_s: float, speed_m_s: float) -> float:
        """How far from the prediction a fix may be after ``dt_s`` (module docstring)."""
        return self.config.max_jump_m + (self.max_speed_m_s + speed_m_s) * max(0.0, dt_s)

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
        if fix_s > now_s + _FUTURE_TOLERANCE_S:
            self._reject(z, v, fix_s, math.inf, 0.0)  # stamped in the future: not a fix
        elif fix_s > self._t_s:
            if self._xy_m is None:
                self._restart(z)
                self._accepted(0.0, math.inf)
            else:
                dt = fix_s - self._t_s
                predicted = self._xy_m + self._v_m_s * dt
                innovation = float(np.hypot(*(z - predicted)))
                gate = self.gate_m(dt, float(np.hypot(*self._v_m_s)))
                if innovation > gate:
                    self._reject(z, v, fix_s, innovation, gate)
                    if not self.last_accepted:  # coast (unless the jump was re-acquired)
                        self._xy_m = predicted
                elif dt > cfg.max_gap_s:
                    self._restart(z)
                    self._accepted(innovation, gate)
                else:
                    self._xy_m = predicted + cfg.position_gain * (z - predicted)
                    self._accepted(innovation, gate)
            self._v_m_s = v
            self._t_s = fix_s
        if self._xy_m is None:  # only a future-stamped first fix: nothing to say yet
            raise ValueError("position filter: no plausible fix yet")
        out = self._xy_m + self._v_m_s * max(0.0, now_s - self._t_s)
        return float(out[0]), float(out[1])

    def _accepted(self, innovation_m: float, gate_m: float) -> None:
        self.last_accepted = True
        self.rejected_in_a_row = 0
        self._chain = None
        self.last_innovation_m = innovation_m
        self.last_gate_m = gate_m

    def _reject(
        self, z: np.ndarray, v: np.ndarray, fix_s: float, innovation_m: float, gate_m: float
    ) -> None:
        self.last_accepted = False
        self.rejected += 1
        self.rejected_in_a_row += 1
        self.last_innovation_m = innovation_m
        self.last_gate_m = gate_m
        if not math.isfinite(innovation_m):
            return  # a future stamp never starts a re-acquisition chain
        agree = 1
        if self._chain is not None:
            cz, cv, ct, n = self._chain
            dt = fix_s - ct
            if float(np.hypot(*(z - (cz + cv * dt)))) <= self.gate_m(dt, float(np.hypot(*cv))):
                agree = n + 1
        self._chain = (z.copy(), v.copy(), fix_s, agree)
        if agree >= self.config.reacquire_fixes:
            # A sustained, self-consistent jump is real: start again from it.
            self._restart(z)
            self._accepted(innovation_m, gate_m)

    def _restart(self, z: np.ndarray) -> None:
        if self._xy_m is not None:
            self.restarts += 1
        self._xy_m = z.copy()


@dataclass(frozen=True)
class Verdict:
    """What :meth:`Plausibility.check` made of one step's measurements.

    ``xy_m``: the position to use (filtered; the prediction when the fix was rejected);
    ``ground_enu_m_s`` and ``r_rad_s``: the velocity and yaw rate to use (the last plausible
    ones when this step's were rejected); ``fix_used``: the fix reached the filter's
    correction (only then may it reach the current estimator); ``rejected``: what was
    rejected this step (one line each, for the log); ``neutral_reason``: set when rejections
    have gone on for ``neutral_after`` in a row: the caller sends neutral with it.
    """

    xy_m: tuple[float, float]
    ground_enu_m_s: np.ndarray
    r_rad_s: float
    fix_used: bool
    rejected: tuple[str, ...] = ()
    neutral_reason: str | None = None
    new_streak: bool = False  # a run of rejections starts this step: log it once


@dataclass
class Plausibility:
    """The gates in front of the filter, the estimator and the guidance (module docstring).

    ``check(state, ground_enu_m_s, fix_s, now_s)`` once per step; ``counts`` are totals per
    kind (``position``, ``velocity``, ``yaw_rate``) for the run summary. A step with a
    rejection after a step without one sets ``Verdict.new_streak`` (the caller logs that one
    line; every rejection is in the step record and the counts).
    """

    position_filter: PositionFilter
    envelope: Envelope = DEFAULT_ENVELOPE
    counts: dict[str, int] = field(
        default_factory=lambda: {"position": 0, "velocity": 0, "yaw_rate": 0}
    )
    _last_ground: np.ndarray = field(default_factory=lambda: np.zeros(2))
    _last_r: float = 0.0
    _bad_velocity_steps: int = 0
    _bad_yaw_rate_steps: int = 0
    _in_streak: bool = False

    @classmethod
    def for_profile(
        cls, profile: VesselProfile, config: PositionFilterConfig | None = None
    ) -> Plausibility:
        env = envelope_from_profile(profile)
        return cls(PositionFilter(config, env.max_speed_m_s), env)

    def check(
        self, state: np.ndarray, ground_enu_m_s: np.ndarray, fix_s: float, now_s: float
    ) -> Verdict:
        env = self.envelope
        f = self.position_filter
        rejected: list[str] = []
        ground = np.asarray(ground_enu_m_s, dtype=float).reshape(2)
        speed = float(np.hypot(*ground)) if np.all(np.isfinite(ground)) else math.inf
        if speed <= env.max_speed_m_s:
            self._last_ground = ground.copy()
            self._bad_velocity_steps = 0
        else:
            self.counts["velocity"] += 1
            self._bad_velocity_steps += 1
            rejected.append(f"speed {speed:.3g} m/s > {env.max_speed_m_s:.3g} m/s")
            ground = self._last_ground
        r = float(state[5])
        if math.isfinite(r) and abs(r) <= env.max_yaw_rate_rad_s:
            self._last_r = r
            self._bad_yaw_rate_steps = 0
        else:
            self.counts["yaw_rate"] += 1
            self._bad_yaw_rate_steps += 1
            rejected.append(f"yaw rate {r:.3g} rad/s beyond {env.max_yaw_rate_rad_s:.3g} rad/s")
            r = self._last_r
        before = f.rejected
        xy = f.update(float(state[0]), float(state[1]), ground, fix_s, now_s)
        new_fix_rejected = f.rejected > before
        if new_fix_rejected:
            self.counts["position"] += 1
            if math.isfinite(f.last_innovation_m):
                rejected.append(
                    f"position jump {f.last_innovation_m:.3g} m > gate {f.last_gate_m:.3g} m"
                )
            else:
                rejected.append(f"fix stamped {fix_s - now_s:.3g} s in the future")
        neutral = None
        n = f.config.neutral_after
        if f.rejected_in_a_row >= n:
            neutral = f"{f.rejected_in_a_row} position fixes in a row implausible"
        elif self._bad_velocity_steps >= n:
            neutral = f"{self._bad_velocity_steps} velocities in a row implausible"
        elif self._bad_yaw_rate_steps >= n:
            neutral = f"{self._bad_yaw_rate_steps} yaw rates in a row implausible"
        streak = bool(rejected) or f.rejected_in_a_row > 0
        new_streak = bool(rejected) and not self._in_streak
        self._in_streak = streak
        return Verdict(
            new_streak=new_streak,
            xy_m=xy,
            ground_enu_m_s=ground,
            r_rad_s=r,
            fix_used=f.last_accepted and f.rejected_in_a_row == 0,
            rejected=tuple(rejected),
            neutral_reason=neutral,
        )

    def summary(self) -> dict[str, int]:
        return {**self.counts, "restarts": self.position_filter.restarts}
