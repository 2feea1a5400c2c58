"""Vessel profiles: the physical parameters of the boat, read from TOML.

The 3-DOF model (Fossen 2011, ch. 6; thesis eq. 2-9 to 2-12) uses

============  ==========================  ===========  =====================================
symbol        code name                   unit         meaning
============  ==========================  ===========  =====================================
m             ``mass_kg``                 kg           rigid-body mass
I_z           ``inertia_z_kg_m2``         kg m^2       yaw moment of inertia
-X_udot       ``added_mass_surge_kg``     kg           surge added mass (>= 0)
-Y_vdot       ``added_mass_sway_kg``      kg           sway added mass (>= 0)
-N_rdot       ``added_inertia_yaw_kg_m2`` kg m^2       yaw added inertia (>= 0)
X_u, X_|u|u   ``surge_linear/quadratic``  kg/s, kg/m   surge damping (positive magnitudes)
Y_v, Y_|v|v   ``sway_linear/quadratic``   kg/s, kg/m   sway damping
N_r, N_|r|r   ``yaw_linear/quadratic``    kg m^2/s,    yaw damping
                                          kg m^2
d_p           ``arm_m``                   m            lateral thruster offset from centre line
============  ==========================  ===========  =====================================

Profiles ship in ``firmware_bridge/vessel/profiles/`` (``wamv`` is the default, ``thesis``
reproduces the thesis's Table 1). A scenario may override any field with a table of the same shape.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from seadrone.firmware_bridge.vessel.settings import (
    SettingsError,
    Table,
    check_path_text,
    load_toml,
)

PROFILE_DIR = Path(__file__).resolve().parent / "profiles"
DEFAULT_PROFILE = "wamv"

#: Order of the model parameters that the generated solver takes at run time. The design
#: stage builds the OCP on this vector and the runtime fills it from the profile, so one
#: generated solver serves every profile.
MODEL_PARAMETER_NAMES: tuple[str, ...] = (
    "m11_kg",
    "m22_kg",
    "m33_kg_m2",
    "surge_linear_kg_s",
    "surge_quadratic_kg_m",
    "sway_linear_kg_s",
    "sway_quadratic_kg_m",
    "yaw_linear_kg_m2_s",
    "yaw_quadratic_kg_m2",
    "arm_m",
)

CURVES = ("vrx_glf", "linear")


def _glf(x: float, a: float, k: float, b: float, nu: float, c: float, m: float) -> float:
    """Generalised logistic function A + (K - A) / (C + exp(-B (x - M)))^(1/nu)."""
    return a + (k - a) / (c + math.exp(-b * (x - m))) ** (1.0 / nu)


# VRX thruster plugin (vrx_gazebo, thrust mapping type 1): separate logistic fits for the
# forward and reverse branches of the WAM-V's trolling motors, command in [-1, 1].
_VRX_FORWARD = (0.01, 59.82, 5.0, 0.38, 0.56, 0.28)
_VRX_REVERSE = (-199.13, -0.09, 8.84, 5.34, 0.99, -0.57)
_VRX_BRANCH_CMD = 0.01


@dataclass(frozen=True)
class ThrusterCurve:
    """Normalised command in [-1, 1] -> thrust in newtons, and its numerical inverse.

    ``vrx_glf`` is the VRX logistic curve; ``linear`` maps -1 -> ``thrust_min_n`` and
    +1 -> ``thrust_max_n`` with 0 -> 0 (what the thesis assumed).
    """

    kind: str
    thrust_min_n: float
    thrust_max_n: float

    def thrust_n(self, command: float) -> float:
        cmd = min(1.0, max(-1.0, float(command)))
        if self.kind == "linear":
            return cmd * (self.thrust_max_n if cmd >= 0.0 else -self.thrust_min_n)
        if cmd > _VRX_BRANCH_CMD:
            return min(_glf(cmd, *_VRX_FORWARD), self.thrust_max_n)
        if cmd < -_VRX_BRANCH_CMD:
            return max(_glf(cmd, *_VRX_REVERSE), self.thrust_min_n)
        # Inside the +-0.01 dead band VRX produces a fraction of a newton; call it zero so
        # that neutral command means exactly zero thrust and the curve is monotone.
        return 0.0

    @property
    def attainable_n(self) -> tuple[float, float]:
        """The thrust range the curve can really deliver (at command -1 and +1)."""
        return self.thrust_n(-1.0), self.thrust_n(1.0)

    def command(self, thrust_n: float) -> float:
        """Inverse of :meth:`thrust_n` by bisection; saturates outside the attainable range.

        Non-finite input raises ``ValueError``: the caller decides what neutral means.
        """
        t = float(thrust_n)
        if not math.isfinite(t):
            raise ValueError(f"thrust must be finite, got {thrust_n!r}")
        lo_n, hi_n = self.attainable_n
        if t >= hi_n:
            return 1.0
        if t <= lo_n:
            return -1.0
        if t == 0.0:
            return 0.0
        # Each branch is monotone increasing; search only the branch with the right sign.
        lo, hi = (_VRX_BRANCH_CMD, 1.0) if t > 0.0 else (-1.0, -_VRX_BRANCH_CMD)
        if self.kind == "linear":
            lo, hi = (0.0, 1.0) if t > 0.0 else (-1.0, 0.0)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if self.thrust_n(mid) < t:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)


@dataclass(frozen=True)
class PwmMap:
    """Normalised command -> RC PWM in microseconds (symmetric about neutral)."""

    neutral_us: int
    min_us: int
    max_us: int

    def pwm_us(self, command: float) -> int:
        cmd = min(1.0, max(-1.0, float(command)))
        span = (self.max_us - self.neutral_us) if cmd >= 0.0 else (self.neutral_us - self.min_us)
        return int(round(self.neutral_us + cmd * span))

    def command(self, pwm_us: float) -> float:
        p = float(pwm_us)
        span = (
            (self.max_us - self.neutral_us)
            if p >= self.neutral_us
            else (self.neutral_us - self.min_us)
        )
        return min(1.0, max(-1.0, (p - self.neutral_us) / span))


@dataclass(frozen=True)
class VesselProfile:
    """One boat's parameters (see the module docstring for the symbols)."""

    name: str
    description: str
    mass_kg: float
    inertia_z_kg_m2: float
    added_mass_surge_kg: float
    added_mass_sway_kg: float
    added_inertia_yaw_kg_m2: float
    surge_linear_kg_s: float
    surge_quadratic_kg_m: float
    sway_linear_kg_s: float
    sway_quadratic_kg_m: float
    yaw_linear_kg_m2_s: float
    yaw_quadratic_kg_m2: float
    arm_m: float
    thrust_min_n: float
    thrust_max_n: float
    thruster_time_constant_s: float
    curve: ThrusterCurve
    pwm: PwmMap
    hull_radius_m: float
    source: str = ""

    @property
    def m11_kg(self) -> float:
        return self.mass_kg + self.added_mass_surge_kg

    @property
    def m22_kg(self) -> float:
        return self.mass_kg + self.added_mass_sway_kg

    @property
    def m33_kg_m2(self) -> float:
        return self.inertia_z_kg_m2 + self.added_inertia_yaw_kg_m2

    @property
    def thrust_limits_n(self) -> tuple[float, float]:
        """Per-thruster bounds for the optimiser: the profile's limits cut to what the
        thruster curve can deliver, so the MPC never plans thrust the motor cannot make."""
        lo, hi = self.curve.attainable_n
        return max(self.thrust_min_n, lo), min(self.thrust_max_n, hi)

    def model_vector(self) -> np.ndarray:
        """The model parameters in :data:`MODEL_PARAMETER_NAMES` order."""
        return np.array([float(getattr(self, n)) for n in MODEL_PARAMETER_NAMES])


def _deep_merge(base: dict[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in override.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def resolve_profile_path(name_or_path: str) -> Path:
    """A profile name (``wamv``) or a path to a TOML file."""
    if name_or_path.endswith(".toml") or "/" in name_or_path:
        return Path(name_or_path)
    return PROFILE_DIR / f"{name_or_path}.toml"


def available_profiles() -> list[str]:
    return sorted(p.stem for p in PROFILE_DIR.glob("*.toml"))


def load_profile(
    name_or_path: str = DEFAULT_PROFILE,
    override: Mapping[str, Any] | None = None,
    override_source: str | Path = "",
) -> VesselProfile:
    """Load a profile by name or path, then apply an optional override table.

    Errors name the file (the profile, or ``override_source`` for a bad override key).
    """
    check_path_text(override_source or name_or_path, "vessel", name_or_path)
    path = resolve_profile_path(name_or_path)
    check_path_text(override_source or path, "vessel", str(path))
    if not path.exists() and "/" not in name_or_path and not name_or_path.endswith(".toml"):
        raise SettingsError(
            override_source or path,
            "vessel",
            f"unknown profile {name_or_path!r} (have: {', '.join(available_profiles())})",
        )
    data = load_toml(path)
    source: str | Path = path
    if override:
        data = _deep_merge(data, override)
        source = f"{override_source or path} (vessel_override on {path.name})"
    return parse_profile(data, source)


def parse_profile(data: Mapping[str, Any], source: str | Path) -> VesselProfile:
    t = Table(data, source)
    name = t.string("name")
    description = t.string("description", "")
    rb = t.table("rigid_body", required=True)
    dmp = t.table("damping", required=True)
    th = t.table("thrusters", required=True)
    pwm_t = th.table("pwm", required=True)
    hull = t.table("hull", required=True)
    thrust_min = th.number("thrust_min_n", maximum=0.0)
    thrust_max = th.number("thrust_max_n", positive=True)
    curve = ThrusterCurve(th.string("curve", "vrx_glf", choices=CURVES), thrust_min, thrust_max)
    pwm = PwmMap(
        neutral_us=pwm_t.integer("neutral_us", 1500, minimum=800, maximum=2200),
        min_us=pwm_t.integer("min_us", 1100, minimum=800, maximum=2200),
        max_us=pwm_t.integer("max_us", 1900, minimum=800, maximum=2200),
    )
    if not pwm.min_us < pwm.neutral_us < pwm.max_us:
        raise pwm_t.error("neutral_us", "must lie strictly between min_us and max_us")
    profile = VesselProfile(
        name=name,
        description=description,
        mass_kg=rb.number("mass_kg", positive=True),
        inertia_z_kg_m2=rb.number("inertia_z_kg_m2", positive=True),
        added_mass_surge_kg=rb.number("added_mass_surge_kg", 0.0, minimum=0.0),
        added_mass_sway_kg=rb.number("added_mass_sway_kg", 0.0, minimum=0.0),
        added_inertia_yaw_kg_m2=rb.number("added_inertia_yaw_kg_m2", 0.0, minimum=0.0),
        surge_linear_kg_s=dmp.number("surge_linear_kg_s", minimum=0.0),
        surge_quadratic_kg_m=dmp.number("surge_quadratic_kg_m", 0.0, minimum=0.0),
        sway_linear_kg_s=dmp.number("sway_linear_kg_s", minimum=0.0),
        sway_quadratic_kg_m=dmp.number("sway_quadratic_kg_m", 0.0, minimum=0.0),
        yaw_linear_kg_m2_s=dmp.number("yaw_linear_kg_m2_s", minimum=0.0),
        yaw_quadratic_kg_m2=dmp.number("yaw_quadratic_kg_m2", 0.0, minimum=0.0),
        arm_m=th.number("arm_m", positive=True),
        thrust_min_n=thrust_min,
        thrust_max_n=thrust_max,
        thruster_time_constant_s=th.number("time_constant_s", 0.0, minimum=0.0),
        curve=curve,
        pwm=pwm,
        hull_radius_m=hull.number("radius_m", minimum=0.0),
        source=str(source),
    )
    for tab in (rb, dmp, pwm_t, th, hull, t):
        tab.finish()
    return profile
