"""The controller: guidance + obstacle slots + the generated MPC, one ``step`` per period.

``plan = controller.step(state, t_s, obstacles)`` is the whole loop body on the Pi and in
simulation alike. Obstacles arrive as :class:`Vessel` (centre, ENU velocity, radius); the
controller turns each into an OCP slot whose clearance is own radius + vessel radius +
required separation + a planning margin, so the soft constraint's small give never eats
into the separation the user declared. Charted hazards and the fence (a :class:`HazardMap`)
become the OCP's half-planes every step, chosen around the previous plan
(``safe_region.py``) with the map's clearance + own radius + the same planning margin.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from seadrone.firmware_bridge.vessel.frames import ground_velocity_from_body
from seadrone.firmware_bridge.vessel.profile import VesselProfile
from seadrone.firmware_bridge.vessel.settings import Table
from seadrone.runtime.control.colreg import ColregConfig, ColregPlanner
from seadrone.runtime.control.deflection import PlannerConfig
from seadrone.runtime.control.guidance import GuidanceConfig, RouteGuidance
from seadrone.runtime.control.hazards import NO_HAZARDS, HazardMap
from seadrone.runtime.control.route import Route
from seadrone.runtime.control.safe_region import SafeRegionConfig, halfplanes
from seadrone.runtime.control.solver import MpcSolver, Obstacle, Plan


@dataclass(frozen=True)
class ControllerConfig:
    """Run-time settings (``[controller]`` in a scenario or a runtime config).

    The route's guidance settings (:class:`GuidanceConfig`: speeds, corner fillets, arrival)
    are keys of the same flat ``[controller]`` table, kept in ``guidance_config`` so that
    there is one definition of each (the LOS baseline and the path metrics use the same).
    """

    control_period_s: float = 0.1
    planning_margin_m: float = 0.5
    reference_margin_m: float = 1.0
    rest_speed_m_s: float = 0.05
    rest_yaw_rate_deg_s: float = 1.0
    weights: dict[str, float] = field(default_factory=dict)
    guidance_config: GuidanceConfig = field(default_factory=GuidanceConfig)

    def guidance(self) -> GuidanceConfig:
        return self.guidance_config

    @property
    def arrival_radius_m(self) -> float:
        return self.guidance_config.arrival_radius_m


#: Keys that may be 0: no planning margin, no reference margin, sharp corners.
_MAY_BE_ZERO = frozenset({"planning_margin_m", "reference_margin_m", "corner_radius_m"})
_NOT_NUMBERS = frozenset({"weights", "guidance_config"})
_MAXIMA = {"corner_speed_ratio_min": 1.0, "arc_step_deg": 45.0}


def _numbers(t: Table, cls: type[Any], skip: frozenset[str]) -> dict[str, float]:
    """Every float field of a settings dataclass from the table (default: the field's)."""
    values: dict[str, float] = {}
    for f in fields(cls):
        if f.name in skip:
            continue
        default = getattr(cls, f.name)
        if f.name in _MAY_BE_ZERO:
            values[f.name] = t.number(f.name, default, minimum=0.0)
        else:
            values[f.name] = t.number(f.name, default, positive=True, maximum=_MAXIMA.get(f.name))
    return values


def parse_controller_config(
    data: Mapping[str, Any], source: str | Path, prefix: str = "controller"
) -> ControllerConfig:
    t = Table(data, source, prefix)
    values: dict[str, Any] = _numbers(t, ControllerConfig, _NOT_NUMBERS)
    values["guidance_config"] = GuidanceConfig(**_numbers(t, GuidanceConfig, frozenset()))
    wt = t.table("weights")
    values["weights"] = {k: wt.number(k, minimum=0.0) for k in wt.data}
    wt.finish()
    t.finish()
    return ControllerConfig(**values)


@dataclass(frozen=True)
class Vessel:
    """Another vessel or a fixed object, as the controller sees it now."""

    x_m: float
    y_m: float
    vx_m_s: float
    vy_m_s: float
    radius_m: float
    # A stable identity (MMSI, scenario index) when the source has one; without it the COLREG
    # planner associates vessels from step to step by position.
    id: Hashable | None = None
    # A fixed object (a buoy, a moored boat: ``Track.stationary``): no COLREG role, whatever
    # speed it is given; its velocity is 0 where the tracker marks it.
    stationary: bool = False


@dataclass
class Controller:
    """Guidance -> COLREG planner -> MPC. ``colreg`` is built from the profile if not given;
    ``hazards`` (none by default) are kept out of by the MPC's half-planes."""

    solver: MpcSolver
    guidance: RouteGuidance
    profile: VesselProfile
    config: ControllerConfig
    min_separation_m: float
    _thrust_prev: np.ndarray = field(default_factory=lambda: np.zeros(2))
    _last_t: float | None = None
    colreg: ColregPlanner | None = None
    hazards: HazardMap = NO_HAZARDS
    safe_region: SafeRegionConfig = field(default_factory=SafeRegionConfig)

    def __post_init__(self) -> None:
        if self.colreg is None:
            self.colreg = ColregPlanner(
                ColregConfig(),
                own_radius_m=self.profile.hull_radius_m,
                min_separation_m=self.min_separation_m,
                planner=PlannerConfig(self.config.reference_margin_m),
            )

    @classmethod
    def for_route(
        cls,
        route: Route,
        profile: VesselProfile,
        solver: MpcSolver,
        config: ControllerConfig,
        hazards: HazardMap = NO_HAZARDS,
    ) -> Controller:
        wps = [(w.x_m, w.y_m, w.speed_m_s) for w in route.waypoints]
        guidance = RouteGuidance.from_goal(
            (route.start_state[0], route.start_state[1]),
            wps,
            route.goal.yaw_rad,
            config.guidance(),
        )
        return cls(solver, guidance, profile, config, route.min_separation_m, hazards=hazards)

    def obstacle_slots(self, vessels: Sequence[Vessel]) -> list[Obstacle]:
        base = self.profile.hull_radius_m + self.min_separation_m + self.config.planning_margin_m
        return [Obstacle(v.x_m, v.y_m, v.vx_m_s, v.vy_m_s, base + v.radius_m) for v in vessels]

    def hazard_halfplanes(self, elapsed_s: float, reference: np.ndarray) -> np.ndarray | None:
        """This step's half-planes, around the previous plan shifted to now (the warm start),
        or around the reference before there is a plan; None without hazards."""
        if self.hazards.empty:
            return None
        path = self.solver.predicted_positions(elapsed_s)
        nodes = reference[:, :2] if path is None else path
        margin = self.hazards.clearance_m + self.profile.hull_radius_m
        margin += self.config.planning_margin_m
        return halfplanes(
            self.hazards, nodes, reference[:, :2], self.solver.halfplanes, margin, self.safe_region
        )

    def step(
        self,
        state: np.ndarray,
        t_s: float,
        vessels: Sequence[Vessel] = (),
        current_enu_m_s: Sequence[float] | np.ndarray = (0.0, 0.0),
    ) -> Plan:
        elapsed = 0.0 if self._last_t is None else max(0.0, t_s - self._last_t)
        self._last_t = t_s
        ref = self.guidance.reference(state, self.solver.steps, self.solver.step_s, current_enu_m_s)
        slots = self.obstacle_slots(vessels)
        assert self.colreg is not None  # set in __post_init__
        # The planner runs with no vessels too: after an avoidance it brings the boat back.
        out = self.colreg.decide(state, t_s, ref, self.guidance, vessels, slots, self.solver.step_s)
        ref = out.reference
        hp = self.hazard_halfplanes(elapsed, ref)
        plan = self.solver.solve(
            state, ref, slots, self._thrust_prev, current_enu_m_s, elapsed, halfplanes=hp
        )
        self._thrust_prev = plan.thrust_n.copy()
        return plan

    def restart(self) -> None:
        """Back after a pause: the solver starts cold and the previous thrust is forgotten
        (both describe a boat that has since drifted), while the route's progress and the
        COLREG planner's held roles and latched sides stay, which is what holding them is
        for."""
        self.solver.reset()
        self._thrust_prev = np.zeros(2)
        self._last_t = None

    def prepare(self) -> None:
        """After the command is out: let the solver prepare the next step (RTI only)."""
        self.solver.prepare_next(self.config.control_period_s)

    def at_rest(
        self, state: np.ndarray, current_enu_m_s: Sequence[float] | np.ndarray = (0.0, 0.0)
    ) -> bool:
        """Nearly still over ground (holding station in a current means moving through the
        water) and hardly turning."""
        ve, vn = ground_velocity_from_body(
            state[3], state[4], state[2], np.asarray(current_enu_m_s, dtype=float)
        )
        return (
            math.hypot(ve, vn) <= self.config.rest_speed_m_s
            and abs(math.degrees(state[5])) <= self.config.rest_yaw_rate_deg_s
        )
