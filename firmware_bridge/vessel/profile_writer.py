"""A vessel profile written back to TOML (what ``seadrone identify --out`` produces).

The text has the layout of ``profiles/wamv.toml`` so that ``load_profile(path)`` reads it as
it is; :func:`write_profile` checks that before it replaces the file, atomically
(:func:`write_text_atomic`: a reader never sees half a profile).
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from pathlib import Path

from seadrone.firmware_bridge.vessel.profile import VesselProfile, parse_profile
from seadrone.firmware_bridge.vessel.settings import write_text_atomic


def _num(v: float) -> str:
    return repr(float(f"{float(v):.9g}"))


def _str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def profile_toml(profile: VesselProfile, comments: Sequence[str] = ()) -> str:
    p = profile
    lines = [f"# {c}" if c else "#" for c in comments]
    lines += [
        f"name = {_str(p.name)}",
        f"description = {_str(p.description)}",
        "",
        "[rigid_body]",
        f"mass_kg = {_num(p.mass_kg)}",
        f"inertia_z_kg_m2 = {_num(p.inertia_z_kg_m2)}",
        f"added_mass_surge_kg = {_num(p.added_mass_surge_kg)}",
        f"added_mass_sway_kg = {_num(p.added_mass_sway_kg)}",
        f"added_inertia_yaw_kg_m2 = {_num(p.added_inertia_yaw_kg_m2)}",
        "",
        "[damping]",
        f"surge_linear_kg_s = {_num(p.surge_linear_kg_s)}",
        f"surge_quadratic_kg_m = {_num(p.surge_quadratic_kg_m)}",
        f"sway_linear_kg_s = {_num(p.sway_linear_kg_s)}",
        f"sway_quadratic_kg_m = {_num(p.sway_quadratic_kg_m)}",
        f"yaw_linear_kg_m2_s = {_num(p.yaw_linear_kg_m2_s)}",
        f"yaw_quadratic_kg_m2 = {_num(p.yaw_quadratic_kg_m2)}",
        "",
        "[thrusters]",
        f"arm_m = {_num(p.arm_m)}",
        f"thrust_min_n = {_num(p.thrust_min_n)}",
        f"thrust_max_n = {_num(p.thrust_max_n)}",
        f"time_constant_s = {_num(p.thruster_time_constant_s)}",
        f"curve = {_str(p.curve.kind)}",
        "",
        "[thrusters.pwm]",
        f"neutral_us = {p.pwm.neutral_us}",
        f"min_us = {p.pwm.min_us}",
        f"max_us = {p.pwm.max_us}",
        "",
        "[hull]",
        f"radius_m = {_num(p.hull_radius_m)}",
        "",
    ]
    return "\n".join(lines)


def write_profile(path: str | Path, profile: VesselProfile, comments: Sequence[str] = ()) -> None:
    """Write ``profile`` as TOML, atomically, after checking that it parses back."""
    text = profile_toml(profile, comments)
    parse_profile(tomllib.loads(text), path)  # raises SettingsError if it would not load
    write_text_atomic(path, text)


__all__ = ["profile_toml", "write_profile"]
