"""Identification manoeuvres against the SITL stub on simulated time, and the closed-loop
check of a fitted profile (the workstation's evidence for ``seadrone identify``).

* :func:`perturbed_profile`: a hidden "true" boat, every model parameter of a base profile
  moved by up to +-``spread`` (seeded). Parameters that are zero in the base (the WAM-V has no
  added mass and no quadratic sway/yaw drag) get up to ``spread`` of a reference scale instead
  (the rigid-body mass/inertia; the linear coefficient times 1 m/s or 1 rad/s).
* :func:`fly_manoeuvre`: one ``seadrone manoeuvre`` programme (the real
  :class:`ManoeuvreRunner`, ``Link``, ``VehicleSession``, ``ThrustCommander``) against an
  in-process :class:`SitlStub` with that boat, its sensor noise and a current, on the
  lockstep harness's clock (``lockstep.py``). Writes the step log (JSON lines) and a
  ``.tlog`` stamped with simulated time.
* :func:`closed_loop`: the MPC given one profile flying a route on a plant of another.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from seadrone.firmware_bridge.mavlink.clock import Clock
from seadrone.firmware_bridge.mavlink.codec import TlogWriter
from seadrone.firmware_bridge.mavlink.flight_log import FlightLog
from seadrone.firmware_bridge.sitl.stub import StubWorld
from seadrone.firmware_bridge.vessel.frames import ground_velocity_from_body
from seadrone.firmware_bridge.vessel.plant import Plant
from seadrone.firmware_bridge.vessel.profile import VesselProfile
from seadrone.runtime.control.controller import Controller
from seadrone.runtime.control.estimator import CurrentEstimator
from seadrone.runtime.control.solver import MpcSolver
from seadrone.runtime.evaluation.hil import DEFAULT_ORIGIN
from seadrone.runtime.evaluation.lockstep import LockstepRig
from seadrone.runtime.evaluation.scenario import Scenario
from seadrone.runtime.evaluation.simulate import controller_config, ground_measurement
from seadrone.runtime.service.config import RuntimeConfig, parse_runtime_config
from seadrone.runtime.service.manoeuvre import (
    ManoeuvreResult,
    ManoeuvreRunner,
    ManoeuvreSettings,
    programme,
)

#: Model fields of a profile that a perturbation moves, and the reference scale used when
#: the base value is zero.
PERTURBED_FIELDS: dict[str, tuple[str, str]] = {
    "mass_kg": ("rigid_body", ""),
    "inertia_z_kg_m2": ("rigid_body", ""),
    "added_mass_surge_kg": ("rigid_body", "mass_kg"),
    "added_mass_sway_kg": ("rigid_body", "mass_kg"),
    "added_inertia_yaw_kg_m2": ("rigid_body", "inertia_z_kg_m2"),
    "surge_linear_kg_s": ("damping", ""),
    "surge_quadratic_kg_m": ("damping", "surge_linear_kg_s"),
    "sway_linear_kg_s": ("damping", ""),
    "sway_quadratic_kg_m": ("damping", "sway_linear_kg_s"),
    "yaw_linear_kg_m2_s": ("damping", ""),
    "yaw_quadratic_kg_m2": ("damping", "yaw_linear_kg_m2_s"),
    "arm_m": ("thrusters", ""),
    "thruster_time_constant_s": ("thrusters", ""),
}


def perturbed_profile(
    base: VesselProfile, seed: int, spread: float = 0.3, name: str = "hidden-truth"
) -> VesselProfile:
    """``base`` with every model parameter moved by up to +-``spread`` (module docstring)."""
    rng = np.random.default_rng(seed)
    changes: dict[str, Any] = {}
    for f, (_, ref) in PERTURBED_FIELDS.items():
        v = float(getattr(base, f))
        if v != 0.0:
            changes[f] = v * (1.0 + rng.uniform(-spread, spread))
        else:
            changes[f] = float(getattr(base, ref)) * rng.uniform(0.3 * spread, spread)
    return dataclasses.replace(
        base, name=name, source=f"perturbed {base.name} seed {seed}", **changes
    )


def manoeuvre_runtime_config(vessel_spec: str, name: str = "manoeuvre") -> RuntimeConfig:
    """The runtime config a boat would use (the mission is unused by manoeuvres)."""
    cfg: dict[str, Any] = {
        "name": name,
        "link": {"endpoint": "lockstep", "baud": 115200},
        "vehicle": {"profile": vessel_spec, "mode": "MANUAL"},
        "origin": {
            "latitude_deg": DEFAULT_ORIGIN.latitude_deg,
            "longitude_deg": DEFAULT_ORIGIN.longitude_deg,
        },
        "mission": {"goal": {"x": 0.0, "y": 0.0}},
    }
    return parse_runtime_config(cfg, f"{name}.toml")


class SimTimeTlog(TlogWriter):
    """A ``.tlog`` stamped with the lockstep clock (plus a fixed epoch), not wall time."""

    def __init__(self, path: str | Path, clock: Clock, epoch_s: float = 1.7e9) -> None:
        super().__init__(path)
        self.clock = clock
        self.epoch_s = epoch_s

    def write(self, frame: bytes, unix_time_s: float | None = None) -> None:
        super().write(frame, self.epoch_s + self.clock.now_s())


def fly_manoeuvre(
    kind: str,
    world: StubWorld,
    vessel_spec: str = "wamv",
    settings: ManoeuvreSettings | None = None,
    log_path: str | Path | None = None,
    tlog_path: str | Path | None = None,
    solver: MpcSolver | None = None,
    on_step: Callable[[LockstepRig], None] | None = None,
    stop: threading.Event | None = None,
) -> ManoeuvreResult:
    """One manoeuvre in lockstep (module docstring); the runtime knows only ``vessel_spec``.
    ``on_step(rig)`` runs after every physics step (tests script faults with it); ``stop``
    stands for SIGINT."""
    config = manoeuvre_runtime_config(vessel_spec, kind)
    rig = LockstepRig(
        config,
        world,
        solver=solver,
        log_level=logging.INFO,
        log_path=str(log_path) if log_path else None,
    )
    runner = ManoeuvreRunner(
        config,
        rig.link,
        rig.telemetry,
        rig.session,
        programme(kind, config.vehicle.profile, (settings or ManoeuvreSettings()).level),
        kind,
        settings or ManoeuvreSettings(),
        clock=rig.clock,
    )
    if on_step is not None:
        rig.hooks.append(lambda: on_step(rig))
    rig.start()
    tlog = SimTimeTlog(tlog_path, rig.clock) if tlog_path else None
    if tlog is not None:
        rig.link._tlog = tlog  # the link writes every frame sent and received through it
    try:
        runner.run(stop or threading.Event(), lambda: "SIGINT")
        runner.shutdown()
    finally:
        rig.stop("manoeuvre done")
        if tlog is not None:
            tlog.close()
    return runner.result


def closed_loop(
    scenario: Scenario,
    plant_profile: VesselProfile,
    model_profile: VesselProfile,
    backend: str = "ipopt",
) -> dict[str, float]:
    """The MPC (told ``model_profile``, with the on-line current estimate) flying
    ``scenario``'s route on a plant with ``plant_profile``: cross-track figures."""
    cfg = controller_config(scenario)
    solver = MpcSolver.load(model_profile, weights=cfg.weights or None, backend=backend)
    solver.reset()
    ctrl = Controller.for_route(scenario.route, model_profile, solver, cfg)
    current = np.array(scenario.current_enu_m_s)
    plant = Plant(plant_profile, np.array(scenario.start_state), current)
    estimator = CurrentEstimator(model_profile)
    current_param = np.zeros(2)
    period = cfg.control_period_s
    cross: list[float] = []
    steps = int(round(scenario.duration_s / period))
    t = 0.0
    for k in range(steps):
        t = k * period
        plan = ctrl.step(plant.state, t, [], current_param)
        ctrl.prepare()
        state = plant.step(plan.thrust_n, period)
        est = estimator.update(ground_measurement(t + period, state, current), plan.thrust_n)
        if est.valid:
            current_param = np.asarray(est.current_enu_m_s, dtype=float)
        prog = ctrl.guidance.progress(state[0], state[1])
        cross.append(abs(prog.cross_track_m))
        if prog.remaining_m <= cfg.arrival_radius_m:
            break
    c = np.array(cross)
    return {
        "mean_cross_track_m": round(float(c.mean()), 4),
        "max_cross_track_m": round(float(c.max()), 4),
        "time_s": round(t + period, 1),
        "finished": float(bool(cross) and prog.remaining_m <= cfg.arrival_radius_m),
    }


def world_with(
    profile: VesselProfile,
    current_speed_m_s: float,
    current_toward_deg: float,
    seed: int,
    start_yaw_deg: float = 90.0,
) -> StubWorld:
    """A stub world with this boat, the stub's default sensor noise and a current."""
    a = math.radians(current_toward_deg)  # nautical: toward north = +y
    current = (current_speed_m_s * math.sin(a), current_speed_m_s * math.cos(a))
    return StubWorld(
        profile=profile,
        start_state=(0.0, 0.0, math.radians(start_yaw_deg), 0.0, 0.0, 0.0),
        origin=DEFAULT_ORIGIN,
        current_enu_m_s=current,
        seed=seed,
    )


__all__ = [
    "PERTURBED_FIELDS",
    "SimTimeTlog",
    "closed_loop",
    "fly_manoeuvre",
    "manoeuvre_runtime_config",
    "perturbed_profile",
    "simulate_manoeuvre",
    "world_with",
]


def simulate_manoeuvre(
    kind: str,
    truth: VesselProfile,
    model: VesselProfile,
    current_enu_m_s: tuple[float, float] = (0.0, 0.0),
    seed: int = 0,
    noise: bool = True,
    period_s: float = 0.1,
    start_yaw_deg: float = 90.0,
    command_delay_s: float = 0.0,
) -> FlightLog:
    """The programme open loop on the numpy plant (no MAVLink), sampled at ``period_s`` with
    the stub's noise model (its default standard deviations): a quick stand-in for
    :func:`fly_manoeuvre` in unit tests. ``model`` sets the programme's thrust levels and
    turns thrust into PWM and back, as the runtime would."""
    w = StubWorld()
    rng = np.random.default_rng(seed)
    prog = programme(kind, model)
    plant = Plant(
        truth, np.array([0.0, 0.0, math.radians(start_yaw_deg), 0, 0, 0]), np.array(current_enu_m_s)
    )
    t_pos, xy, vel, t_att, yaw, rr, t_cmd, cmd = [], [], [], [], [], [], [], []
    t = 0.0
    wire = np.zeros(2)
    pending: list[tuple[float, np.ndarray]] = []
    sub = 0.02
    n_sub = int(round(period_s / sub))
    while True:
        s = plant.state
        sd = (w.gps_position_std_m, w.gps_velocity_std_m_s, w.compass_std_rad, w.gyro_std_rad_s)
        if not noise:
            sd = (0.0, 0.0, 0.0, 0.0)
        ve, vn = np.asarray(ground_velocity_from_body(s[3], s[4], s[2], plant.current_enu_m_s))
        t_pos.append(t)
        xy.append((s[0] + rng.normal(0, sd[0] or 1e-12), s[1] + rng.normal(0, sd[0] or 1e-12)))
        vel.append((ve + rng.normal(0, sd[1] or 1e-12), vn + rng.normal(0, sd[1] or 1e-12)))
        t_att.append(t)
        yaw.append(s[2] + rng.normal(0, sd[2] or 1e-12))
        rr.append(s[5] + rng.normal(0, sd[3] or 1e-12))
        c = prog.command(t, yaw[-1])
        if c is None:
            break
        pwm = [model.pwm.pwm_us(model.curve.command(f)) for f in c]
        thrust = np.array([truth.curve.thrust_n(truth.pwm.command(p)) for p in pwm])
        t_cmd.append(t)
        cmd.append([model.curve.thrust_n(model.pwm.command(p)) for p in pwm])
        pending.append((t + command_delay_s, thrust))
        for _ in range(n_sub):
            while pending and pending[0][0] <= plant.time_s + 1e-9:
                wire = pending.pop(0)[1]
            plant.step(wire, sub)
        t = round(t + period_s, 9)
    return FlightLog(
        kind,
        "simulated",
        "simulated",
        "pwm_us",
        np.array(t_pos),
        np.array(xy),
        np.array(t_pos),
        np.array(vel),
        np.array(t_att),
        np.unwrap(np.array(yaw)),
        np.array(rr),
        np.array(t_cmd),
        np.array(cmd),
    )
