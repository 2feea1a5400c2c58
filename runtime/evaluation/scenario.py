"""Scenario files (TOML): the contract that tests and users write (see the README).

A scenario names a vessel profile, the own ship's start, a goal pose or a list of waypoints,
zero or more constant-velocity obstacles, and optionally current, safety distance, goal
tolerances and controller overrides. :func:`load_scenario` validates everything once and
raises :class:`~seadrone.firmware_bridge.vessel.settings.SettingsError` naming file, key and reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from seadrone.firmware_bridge.sitl.perception import MESSAGES as PERCEPTION_MESSAGES
from seadrone.firmware_bridge.sitl.perception import PerceptionModel
from seadrone.firmware_bridge.sitl.traffic import Maneuver, TrafficMotion
from seadrone.firmware_bridge.vessel.frames import SIMULATION_ORIGIN, course_deg_to_yaw_rad
from seadrone.firmware_bridge.vessel.profile import DEFAULT_PROFILE, VesselProfile, load_profile
from seadrone.firmware_bridge.vessel.settings import (
    SettingsError,
    Table,
    check_path_text,
    load_toml,
)
from seadrone.runtime.control.detour import NoDetour, reroute
from seadrone.runtime.control.hazard_files import (
    DEFAULT_CLEARANCE_M,
    HazardFeature,
    hazard_map,
    scenario_features,
    start_conflict,
)
from seadrone.runtime.control.hazards import NO_HAZARDS, HazardMap
from seadrone.runtime.control.route import (
    DEFAULT_HEADING_TOLERANCE_DEG,
    DEFAULT_MIN_SEPARATION_M,
    DEFAULT_POSITION_TOLERANCE_M,
    Pose,
    Route,
    Waypoint,
    hazard_conflict,
)
from seadrone.runtime.service.world import load_hazard_file


@dataclass(frozen=True)
class ObstacleSpec:
    """A vessel or object moving at constant velocity from (x, y) at t = 0.

    With a ``maneuver`` the velocity is piecewise constant: the initial one until
    ``maneuver.at_s``, the new one after. ``velocity_enu_m_s`` is always the initial velocity
    (what the encounter is judged from); ``velocity_at(t)`` is the velocity at time t. The
    motion itself is :class:`~seadrone.firmware_bridge.sitl.traffic.TrafficMotion`, the one the SITL
    stub moves its AIS traffic with, so ``simulate`` and ``hil`` meet the same vessels.
    """

    x_m: float
    y_m: float
    radius_m: float
    speed_m_s: float
    yaw_rad: float  # direction of motion, ENU
    name: str = ""
    maneuver: Maneuver | None = None
    #: False: the vessel sends no AIS; only a ``[perception]`` model sees it (issue 15).
    ais: bool = True

    @property
    def motion(self) -> TrafficMotion:
        return TrafficMotion(self.x_m, self.y_m, self.speed_m_s, self.yaw_rad, self.maneuver)

    @property
    def velocity_enu_m_s(self) -> tuple[float, float]:
        return self.motion.initial_velocity_enu_m_s

    def velocity_at(self, t_s: float) -> tuple[float, float]:
        return self.motion.velocity_at(t_s)

    def position_at(self, t_s: float) -> tuple[float, float]:
        return self.motion.position_at(t_s)


@dataclass(frozen=True)
class Scenario:
    name: str
    source: str
    profile: VesselProfile
    duration_s: float
    start_state: tuple[float, float, float, float, float, float]
    goal: Pose
    waypoints: tuple[Waypoint, ...]  # the route; the last one is at the goal
    obstacles: tuple[ObstacleSpec, ...]
    current_enu_m_s: tuple[float, float]
    min_separation_m: float
    position_tolerance_m: float
    heading_tolerance_deg: float
    controller: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    vessel_override: dict[str, Any] = field(default_factory=dict)
    #: The perception computer's sensor (docs/perception.md); None: AIS only.
    perception: PerceptionModel | None = None
    #: Charted hazards and fences (``[world]``, ``[[hazards]]``), ENU about the simulation
    #: origin; ``hazard_features`` keep each one's name and kind for the truth checks.
    hazards: HazardMap = NO_HAZARDS
    hazard_features: tuple[HazardFeature, ...] = ()
    #: ``[world] hazards``, the map file (absolute): HIL gives it to the runtime's ``[world]``.
    hazards_file: str | None = None

    @property
    def route(self) -> Route:
        """What the controller flies of this scenario."""
        return Route(
            self.start_state,
            self.goal,
            self.waypoints,
            self.min_separation_m,
            self.position_tolerance_m,
            self.heading_tolerance_deg,
        )


def with_vessel(scenario: Scenario, vessel: str) -> Scenario:
    """The same scenario on another profile, keeping the scenario's ``vessel_override``."""
    profile = load_profile(vessel, scenario.vessel_override or None, scenario.source)
    return replace(scenario, profile=profile)


def _direction(t: Table, what: str) -> float:
    has_course, has_yaw = t.has("course_deg"), t.has("yaw_deg")
    if has_course and has_yaw:
        raise t.error("course_deg", "give course_deg or yaw_deg, not both")
    if has_course:
        return course_deg_to_yaw_rad(t.number("course_deg"))
    if has_yaw:
        return math.radians(t.number("yaw_deg"))
    t.raw("course_deg")
    t.raw("yaw_deg")
    if what == "required":
        raise t.error("course_deg", "missing (or give yaw_deg)")
    return 0.0


_MANEUVER_KEYS = ("maneuver_course_deg", "maneuver_yaw_deg", "maneuver_speed")


def _maneuver(t: Table) -> Maneuver | None:
    """The optional scripted velocity change of an obstacle (``maneuver_*`` keys)."""
    if not t.has("maneuver_at_s"):
        for k in _MANEUVER_KEYS:
            if t.has(k):
                raise t.error(k, "needs maneuver_at_s")
        t.raw("maneuver_at_s")
        return None
    at_s = t.number("maneuver_at_s", minimum=0.0)
    if t.has("maneuver_course_deg") and t.has("maneuver_yaw_deg"):
        raise t.error(
            "maneuver_course_deg", "give maneuver_course_deg or maneuver_yaw_deg, not both"
        )
    yaw: float | None = None
    if t.has("maneuver_course_deg"):
        yaw = course_deg_to_yaw_rad(t.number("maneuver_course_deg"))
    elif t.has("maneuver_yaw_deg"):
        yaw = math.radians(t.number("maneuver_yaw_deg"))
    t.raw("maneuver_course_deg")
    t.raw("maneuver_yaw_deg")
    speed = t.optional_number("maneuver_speed", minimum=0.0)
    if yaw is None and speed is None:
        raise t.error(
            "maneuver_at_s", "give maneuver_course_deg, maneuver_yaw_deg or maneuver_speed"
        )
    return Maneuver(at_s, yaw, speed)


def _world(
    t: Table, p: Path, hazard_tables: list[Table]
) -> tuple[HazardMap, list[HazardFeature], str | None]:
    """``[world]`` (a map file, the clearance) and ``[[hazards]]`` -> the scenario's map."""
    features: list[HazardFeature] = []
    map_file = t.string("hazards", "")
    path: str | None = None
    if map_file:
        check_path_text(p, t.key("hazards"), map_file)
        mp = Path(map_file)
        path = str((mp if mp.is_absolute() else p.parent / mp).resolve())
        features += load_hazard_file(path, SIMULATION_ORIGIN)
    clearance = t.number("clearance_m", DEFAULT_CLEARANCE_M, minimum=0.0, maximum=100.0)
    t.finish()
    features += scenario_features(hazard_tables)
    return hazard_map(features, clearance, p), features, path


def _perception(t: Table) -> PerceptionModel:
    """The ``[perception]`` table: the sensor model of the stub and of ``simulate``."""
    d = PerceptionModel()
    model = PerceptionModel(
        fov_deg=t.number("fov_deg", d.fov_deg, positive=True, maximum=360.0),
        range_m=t.number("range_m", d.range_m, positive=True),
        position_sigma_m=t.number("position_sigma_m", d.position_sigma_m, minimum=0.0),
        p_detect=t.number("p_detect", d.p_detect, minimum=0.0, maximum=1.0),
        false_alarm_per_min=t.number("false_alarm_per_min", d.false_alarm_per_min, minimum=0.0),
        rate_hz=t.number("rate_hz", d.rate_hz, positive=True, maximum=50.0),
        false_alarm_radius_m=t.number("false_alarm_radius_m", d.false_alarm_radius_m, minimum=0.0),
        seed=t.integer("seed", d.seed, minimum=0),
        message=t.string("message", d.message, choices=PERCEPTION_MESSAGES),
        sector_deg=t.number("sector_deg", d.sector_deg, minimum=5.0, maximum=90.0),
    )
    t.finish()
    return model


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file. Raises SettingsError on any contract breach."""
    p = Path(path)
    t = Table(load_toml(p), p)
    name = t.string("name", p.stem)
    description = t.string("description", "")
    vessel = t.string("vessel", DEFAULT_PROFILE)
    override = t.raw("vessel_override")
    if override is not None and not isinstance(override, dict):
        raise t.error("vessel_override", "must be a table")
    if vessel.endswith(".toml") or "/" in vessel:
        vp = Path(vessel)
        vessel = str(vp if vp.is_absolute() else p.parent / vp)
    try:
        profile = load_profile(vessel, override, override_source=p)
    except SettingsError as e:
        if e.source == str(p):
            raise
        raise SettingsError(p, "vessel", f"profile {vessel!r}: {e}") from None
    duration = t.number("duration_s", positive=True)

    st = t.table("start", required=True)
    start = (
        st.number("x"),
        st.number("y"),
        math.radians(st.number("yaw_deg")),
        st.number("u", 0.0),
        st.number("v", 0.0),
        math.radians(st.number("r_deg_s", 0.0)),
    )
    st.finish()

    has_goal = t.has("goal")
    wps_t = t.tables("waypoints")
    if has_goal and wps_t:
        raise t.error("waypoints", "give [goal] or [[waypoints]], not both")
    if not has_goal and not wps_t:
        raise t.error("goal", "missing (or give [[waypoints]])")
    waypoints: list[Waypoint] = []
    for w in wps_t:
        waypoints.append(
            Waypoint(w.number("x"), w.number("y"), w.optional_number("speed", positive=True))
        )
        w.finish()
    tol_pos, tol_head = DEFAULT_POSITION_TOLERANCE_M, DEFAULT_HEADING_TOLERANCE_DEG
    goal_t = t.table("goal")
    if has_goal:
        yaw = math.radians(goal_t.number("yaw_deg")) if goal_t.has("yaw_deg") else None
        goal_t.raw("yaw_deg")
        speed = goal_t.optional_number("speed", positive=True)
        goal = Pose(goal_t.number("x"), goal_t.number("y"), yaw)
        waypoints = [Waypoint(goal.x_m, goal.y_m, speed)]
        tol_pos = goal_t.number("position_tolerance_m", tol_pos, positive=True)
        tol_head = goal_t.number("heading_tolerance_deg", tol_head, positive=True)
        goal_t.finish()
    else:
        goal = Pose(waypoints[-1].x_m, waypoints[-1].y_m, None)

    obstacles = []
    for o in t.tables("obstacles"):
        obstacles.append(
            ObstacleSpec(
                x_m=o.number("x"),
                y_m=o.number("y"),
                radius_m=o.number("radius", minimum=0.0),
                speed_m_s=o.number("speed", 0.0, minimum=0.0),
                yaw_rad=_direction(o, "optional"),
                name=o.string("name", ""),
                maneuver=_maneuver(o),
                ais=o.boolean("ais", True),
            )
        )
        o.finish()
    perception = _perception(t.table("perception")) if t.has("perception") else None
    t.raw("perception")
    if perception is None and any(not o.ais for o in obstacles):
        raise t.error("perception", "missing: a vessel with ais = false is seen by nothing else")

    env = t.table("environment")
    cur_speed = env.number("current_speed", 0.0, minimum=0.0)
    cur_yaw = course_deg_to_yaw_rad(env.number("current_toward_deg", 0.0))
    env.finish()
    safety = t.table("safety")
    min_sep = safety.number("min_separation_m", DEFAULT_MIN_SEPARATION_M, minimum=0.0)
    safety.finish()
    controller = t.raw("controller") or {}
    if not isinstance(controller, dict):
        raise t.error("controller", "must be a table")
    hazards, features, hazards_file = _world(t.table("world"), p, t.tables("hazards"))
    t.finish()
    route = Route(start, goal, tuple(waypoints), min_sep, tol_pos, tol_head)
    why = start_conflict(hazards, start[0], start[1], features)
    if why is not None:
        raise SettingsError(p, "start", why)
    # A leg through a hazard is rerouted round it (detour.py); only a waypoint in a hazard's
    # margin, or no way round inside the fence, is refused.
    try:
        route = reroute(route, hazards, profile.hull_radius_m).route
    except NoDetour as e:
        raise SettingsError(p, "waypoints" if wps_t else "goal", str(e)) from None
    why = hazard_conflict(route, hazards, profile.hull_radius_m)
    if why is not None:  # not expected after the reroute: its legs keep more than the margin
        raise SettingsError(p, "waypoints" if wps_t else "goal", why)
    waypoints = list(route.waypoints)
    return Scenario(
        name=name,
        source=str(p),
        profile=profile,
        duration_s=duration,
        start_state=start,
        goal=goal,
        waypoints=tuple(waypoints),
        obstacles=tuple(obstacles),
        current_enu_m_s=(cur_speed * math.cos(cur_yaw), cur_speed * math.sin(cur_yaw)),
        min_separation_m=min_sep,
        position_tolerance_m=tol_pos,
        heading_tolerance_deg=tol_head,
        controller=dict(controller),
        description=description,
        vessel_override=dict(override or {}),
        perception=perception,
        hazards=hazards,
        hazard_features=tuple(features),
        hazards_file=hazards_file,
    )
