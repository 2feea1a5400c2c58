"""The runtime config (``seadrone run --config CONFIG.toml``): what the Pi's loop needs.

Validated once with :class:`~seadrone.firmware_bridge.vessel.settings.Table`: an unknown key, a
missing field or a bad value raises :class:`~seadrone.firmware_bridge.vessel.settings.SettingsError`
naming the file, the key and the reason (the CLI prints it and exits 2). Relative paths in the
file (profile, signing key, tlog, log) are relative to the config file's directory.

::

    name = "harbour-survey"          # optional, used in logs

    [link]                           # firmware_bridge.link.LinkSettings, same key names
    endpoint = "/dev/serial0"        # or "udpout:HOST:PORT" / "udpin:HOST:PORT"
    baud = 115200
    source_system = 255              # ours; the vehicle's SYSID_MYGCS
    vehicle_system = 1               # the autopilot's SYSID_THISMAV
    signing_key_path = "signing.key" # optional: 32 raw bytes
    tlog_path = "log/run.tlog"       # optional: every frame, pymavlink's .tlog format

    [vehicle]
    profile = "wamv"                 # profile name or TOML path
    mode = "MANUAL"                  # the only mode in which RC1/RC3 are thrust (skid steering)
    apply_recommended_params = false # true: set RC_OVERRIDE_TIME=0.5, RCn_DZ=0, FS_GCS_ENABLE=1
    [vehicle.override.rigid_body]    # optional: any profile field, as a scenario's vessel_override
    mass_kg = 190.0

    [origin]                         # the ENU frame's origin ...
    latitude_deg = 63.4389
    longitude_deg = 10.3995
    # first_fix = true               # ... or the first valid GPS fix (not both)

    [mission]                        # points in ENU metres about the origin (x east, y north),
    [mission.goal]                   # or latitude_deg/longitude_deg instead of x/y, per point
    x = 30.0
    y = 40.0
    yaw_deg = 270.0                  # optional (ENU), tolerances as in scenario files
    # [[mission.waypoints]] x, y (or latitude_deg, longitude_deg), speed: instead of [goal]
    # source = "local"               # the default: [mission.goal] / [[mission.waypoints]]
    # source = "vehicle"             # the control unit's mission (MAVLink mission protocol)
    # poll_period_s = 5.0            #   re-download this often; a changed mission restarts
    # skip_home = true               #   item 0 is ArduPilot's home, not a waypoint
    # acceptance_radius_m = 2.0      #   when a waypoint's param2 is 0
    # item_timeout_s = 1.0           #   per answer; retries = 3 resends
    # source = "plan"                # a QGroundControl .plan file (no home item):
    # plan_file = "survey.plan"      #   relative to this file

    [controller]                     # as in scenario files (runtime/control/controller.py)
    [safety]
    min_separation_m = 3.0           # hull-to-hull clearance from other vessels
    max_telemetry_age_s = 0.3        # older position/attitude -> neutral (see below)
    ais_max_age_s = 10.0             # forget an AIS contact not heard for this long
    [filter]                         # runtime/control/state_filter.py: GPS position smoothing
    position_gain = 0.15             # weight of each new fix (1.0 = raw GLOBAL_POSITION_INT)
    [current]                        # runtime/control/estimator.py: water current for the MPC
    estimate = true                  # on-line estimate (offset-free tracking); false: prior only
    prior_speed_m_s = 0.0            # a known current (tide, river) to start from ...
    prior_toward_deg = 0.0           # ... flowing toward this course (0 = north, clockwise)
    [solver]
    backend = "ipopt"                # or "sqp" / "rti" (fall back to Ipopt in the same step)
    [loop]
    deadline_s = 0.1                 # default: the control period; a step ending later is a miss
    align_to_telemetry = true        # slew the grid's phase to just after each position fix
    [log]
    path = "log/run.jsonl"           # optional JSON-lines file
    file_level = "debug"             # debug: one record per control step
    stderr_level = "info"            # events only (journald under systemd)

Why ``max_telemetry_age_s = 0.3``: the design asks for neutral within 0.5 s of telemetry
stopping. The worst case is the age limit + one control period (0.1 s) + the time to put the
override on the wire (~10 ms at 57600 baud): 0.3 + 0.1 + 0.01 < 0.5 s. At 10 Hz telemetry
0.3 s is three missed position messages, so a single lost frame does not stop the boat.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from seadrone.firmware_bridge.mavlink.codec import SigningKeyError, load_signing_key
from seadrone.firmware_bridge.mavlink.link import LinkSettings
from seadrone.firmware_bridge.mavlink.mission import MAV_CMD_NAV_WAYPOINT, MissionItem, load_plan
from seadrone.firmware_bridge.mavlink.transport import Endpoint
from seadrone.firmware_bridge.vessel.frames import (
    GeodeticOrigin,
    course_deg_to_yaw_rad,
    geodetic_to_enu_m,
)
from seadrone.firmware_bridge.vessel.profile import DEFAULT_PROFILE, VesselProfile, load_profile
from seadrone.firmware_bridge.vessel.settings import SettingsError, Table, load_toml
from seadrone.runtime.control.controller import ControllerConfig, parse_controller_config
from seadrone.runtime.control.route import (
    DEFAULT_HEADING_TOLERANCE_DEG,
    DEFAULT_MIN_SEPARATION_M,
    DEFAULT_POSITION_TOLERANCE_M,
    Pose,
    Route,
    StartState,
    Waypoint,
)
from seadrone.runtime.control.solver_types import BACKENDS
from seadrone.runtime.control.state_filter import PositionFilterConfig

#: Modes in which ArduPilot Rover passes RC1/RC3 straight to the thrusters (two paddles).
#: Every other mode steers by itself, so our thrust would not be thrust.
SUPPORTED_MODES: dict[str, int] = {"MANUAL": 0}
#: ``[mission] source``: the config's own points, the vehicle's mission, a .plan file.
MISSION_SOURCES = ("local", "vehicle", "plan")
LOG_LEVELS = ("debug", "info", "warning", "error")
#: A prior current faster than this is a typo, not a lake (the boat makes about 2 m/s).
MAX_PRIOR_CURRENT_M_S = 2.0


@dataclass(frozen=True)
class MissionPoint:
    """A waypoint or the goal, in ENU metres or geodetic degrees (resolved at the origin)."""

    x_m: float | None = None
    y_m: float | None = None
    latitude_deg: float | None = None
    longitude_deg: float | None = None
    speed_m_s: float | None = None

    def enu_m(self, origin: GeodeticOrigin) -> tuple[float, float]:
        if self.x_m is not None and self.y_m is not None:
            return self.x_m, self.y_m
        assert self.latitude_deg is not None and self.longitude_deg is not None
        east_m, north_m, _ = geodetic_to_enu_m(
            self.latitude_deg, self.longitude_deg, origin.altitude_m, origin
        )
        return east_m, north_m


@dataclass(frozen=True)
class Mission:
    """Where to go: a route whose last point is the goal, with an optional final heading."""

    points: tuple[MissionPoint, ...]
    goal_yaw_rad: float | None = None
    position_tolerance_m: float = DEFAULT_POSITION_TOLERANCE_M
    heading_tolerance_deg: float = DEFAULT_HEADING_TOLERANCE_DEG
    # source "vehicle" / "plan": the points come from mission items instead (``points`` empty)
    source: str = "local"
    plan_file: str | None = None
    plan_items: tuple[MissionItem, ...] = ()
    poll_period_s: float = 5.0
    skip_home: bool = True
    acceptance_radius_m: float = 2.0
    item_timeout_s: float = 1.0
    retries: int = 3


@dataclass(frozen=True)
class SafetyConfig:
    min_separation_m: float = DEFAULT_MIN_SEPARATION_M
    max_telemetry_age_s: float = 0.3
    ais_max_age_s: float = 10.0


@dataclass(frozen=True)
class CurrentConfig:
    """``[current]``: the water current given to the MPC. With ``estimate`` the loop runs
    :class:`~.estimator.CurrentEstimator` on the telemetry and uses its estimate once valid
    (the prior until then); without it the prior is used throughout."""

    estimate: bool = True
    prior_enu_m_s: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class SolverConfig:
    """``[solver]``: which generated MPC backend (``runtime/control/solver.py``); the fast ones fall
    back to Ipopt in the same step when they fail."""

    backend: str = "ipopt"


@dataclass(frozen=True)
class LoopConfig:
    """``[loop]``: deadline accounting and the grid's phase (runtime/service/loop.py)."""

    deadline_s: float | None = None  # None: the control period
    align_to_telemetry: bool = True
    phase_offset_ms: float = 5.0
    phase_slew_ms: float = 2.0
    phase_deadband_ms: float = 3.0


@dataclass(frozen=True)
class LogConfig:
    path: str | None = None
    file_level: str = "debug"
    stderr_level: str = "info"


@dataclass(frozen=True)
class VehicleConfig:
    profile: VesselProfile
    mode_name: str = "MANUAL"
    apply_recommended_params: bool = False

    @property
    def custom_mode(self) -> int:
        return SUPPORTED_MODES[self.mode_name]


@dataclass(frozen=True)
class RuntimeConfig:
    """Everything ``seadrone run`` needs, validated (see the module docstring)."""

    source: str
    name: str
    link: LinkSettings
    vehicle: VehicleConfig
    origin: GeodeticOrigin | None  # None: the first fix
    mission: Mission
    controller: ControllerConfig
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    filter: PositionFilterConfig = field(default_factory=PositionFilterConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    solver: SolverConfig = field(default_factory=SolverConfig)
    log: LogConfig = field(default_factory=LogConfig)
    current: CurrentConfig = field(default_factory=CurrentConfig)

    def mission_route(self, start_state: StartState, origin: GeodeticOrigin) -> Route:
        """The configured mission as the controller takes it: a route from where the boat is."""
        waypoints = []
        for p in self.mission.points:
            x_m, y_m = p.enu_m(origin)
            waypoints.append(Waypoint(x_m, y_m, p.speed_m_s))
        return self.route(start_state, waypoints)

    def route(self, start_state: StartState, waypoints: Sequence[Waypoint]) -> Route:
        """A route of ENU waypoints (the last is the goal) from where the boat is now."""
        if not waypoints:
            raise ValueError("a route needs at least one waypoint")
        goal = Pose(waypoints[-1].x_m, waypoints[-1].y_m, self.mission.goal_yaw_rad)
        return Route(
            start_state=start_state,
            goal=goal,
            waypoints=tuple(waypoints),
            min_separation_m=self.safety.min_separation_m,
            position_tolerance_m=self.mission.position_tolerance_m,
            heading_tolerance_deg=self.mission.heading_tolerance_deg,
        )


def _path(base: Path, text: str | None) -> str | None:
    if not text:
        return None
    p = Path(text).expanduser()
    return str(p if p.is_absolute() else base / p)


def _link(t: Table, base: Path) -> LinkSettings:
    endpoint = t.data.get("endpoint")
    if isinstance(endpoint, str):
        try:
            Endpoint.parse(endpoint)
        except ValueError as e:
            raise t.error("endpoint", str(e)) from None
    settings = LinkSettings.from_table(t)
    key_path = _path(base, settings.signing_key_path)
    if key_path is not None:
        try:
            load_signing_key(key_path)
        except SigningKeyError as e:
            raise t.error("signing_key_path", str(e)) from None
    tlog_path = _path(base, settings.tlog_path)
    if tlog_path is not None and not Path(tlog_path).parent.is_dir():
        raise t.error("tlog_path", f"directory {Path(tlog_path).parent} does not exist")
    return replace(settings, signing_key_path=key_path, tlog_path=tlog_path)


def _vehicle(t: Table, base: Path, source: Path) -> VehicleConfig:
    name = t.string("profile", DEFAULT_PROFILE)
    if name.endswith(".toml") or "/" in name:
        name = _path(base, name) or name
    override = t.raw("override")
    if override is not None and not isinstance(override, dict):
        raise t.error("override", "must be a table")
    try:
        profile = load_profile(name, override, override_source=source)
    except SettingsError as e:
        if e.source == str(source):
            raise
        raise t.error("profile", f"profile {name!r}: {e}") from None
    mode = t.string("mode", "MANUAL", choices=tuple(SUPPORTED_MODES))
    apply = t.boolean("apply_recommended_params", False)
    t.finish()
    return VehicleConfig(profile, mode, apply)


def _origin(t: Table) -> GeodeticOrigin | None:
    first_fix = t.boolean("first_fix", False)
    has_fixed = t.has("latitude_deg") or t.has("longitude_deg")
    if first_fix and has_fixed:
        raise t.error("first_fix", "give latitude_deg/longitude_deg or first_fix = true, not both")
    if first_fix:
        t.finish()
        return None
    if not has_fixed:
        raise t.error("latitude_deg", "missing (or give first_fix = true)")
    origin = GeodeticOrigin(
        t.number("latitude_deg", minimum=-90.0, maximum=90.0),
        t.number("longitude_deg", minimum=-180.0, maximum=180.0),
        t.number("altitude_m", 0.0),
    )
    t.finish()
    return origin


def _point(t: Table, geodetic_allowed: bool) -> MissionPoint:
    has_enu = t.has("x") or t.has("y")
    has_geo = t.has("latitude_deg") or t.has("longitude_deg")
    speed = t.optional_number("speed", positive=True)
    if has_enu and has_geo:
        raise t.error("x", "give x/y or latitude_deg/longitude_deg, not both")
    if has_geo:
        if not geodetic_allowed:
            raise t.error("latitude_deg", "needs an [origin] (fixed or first_fix)")
        return MissionPoint(
            latitude_deg=t.number("latitude_deg", minimum=-90.0, maximum=90.0),
            longitude_deg=t.number("longitude_deg", minimum=-180.0, maximum=180.0),
            speed_m_s=speed,
        )
    return MissionPoint(x_m=t.number("x"), y_m=t.number("y"), speed_m_s=speed)


def _mission_items(t: Table, base: Path, source: str) -> Mission:
    for key in ("goal", "waypoints"):
        if t.has(key):
            raise t.error(key, f"not used with source = {source!r} (the points come from it)")
    d = Mission(())
    acceptance = t.number("acceptance_radius_m", d.acceptance_radius_m, positive=True)
    tol_pos = t.number("position_tolerance_m", d.position_tolerance_m, positive=True)
    if source == "plan":
        plan_file = _path(base, t.string("plan_file"))
        assert plan_file is not None
        try:
            items = load_plan(plan_file)
        except SettingsError as e:
            raise t.error("plan_file", str(e)) from None
        if not any(it.command == MAV_CMD_NAV_WAYPOINT for it in items):
            raise t.error("plan_file", f"{plan_file}: no waypoint (MAV_CMD_NAV_WAYPOINT) in it")
        t.finish()
        return Mission(
            (),
            source=source,
            plan_file=plan_file,
            plan_items=tuple(items),
            skip_home=False,
            acceptance_radius_m=acceptance,
            position_tolerance_m=tol_pos,
        )
    mission = Mission(
        (),
        source=source,
        poll_period_s=t.number("poll_period_s", d.poll_period_s, minimum=0.5),
        skip_home=t.boolean("skip_home", d.skip_home),
        acceptance_radius_m=acceptance,
        item_timeout_s=t.number("item_timeout_s", d.item_timeout_s, positive=True, maximum=10.0),
        retries=t.integer("retries", d.retries, minimum=0, maximum=20),
        position_tolerance_m=tol_pos,
    )
    t.finish()
    return mission


def _mission(t: Table, base: Path) -> Mission:
    source = t.string("source", "local", choices=MISSION_SOURCES)
    if source != "local":
        return _mission_items(t, base, source)
    has_goal = t.has("goal")
    wps = t.tables("waypoints")
    if has_goal and wps:
        raise t.error("waypoints", "give [mission.goal] or [[mission.waypoints]], not both")
    if not has_goal and not wps:
        raise t.error("goal", "missing (or give [[mission.waypoints]])")
    if wps:
        points = []
        for w in wps:
            points.append(_point(w, True))
            w.finish()
        t.finish()
        return Mission(tuple(points))
    g = t.table("goal")
    point = _point(g, True)
    yaw = math.radians(g.number("yaw_deg")) if g.has("yaw_deg") else None
    g.raw("yaw_deg")
    tol_pos = g.number("position_tolerance_m", DEFAULT_POSITION_TOLERANCE_M, positive=True)
    tol_head = g.number("heading_tolerance_deg", DEFAULT_HEADING_TOLERANCE_DEG, positive=True)
    g.finish()
    t.finish()
    return Mission((point,), yaw, tol_pos, tol_head)


def _safety(t: Table) -> SafetyConfig:
    d = SafetyConfig()
    s = SafetyConfig(
        min_separation_m=t.number("min_separation_m", d.min_separation_m, minimum=0.0),
        max_telemetry_age_s=t.number(
            "max_telemetry_age_s", d.max_telemetry_age_s, positive=True, maximum=5.0
        ),
        ais_max_age_s=t.number("ais_max_age_s", d.ais_max_age_s, positive=True),
    )
    t.finish()
    return s


def _filter(t: Table) -> PositionFilterConfig:
    d = PositionFilterConfig()
    cfg = PositionFilterConfig(
        position_gain=t.number("position_gain", d.position_gain, positive=True, maximum=1.0),
        max_gap_s=t.number("max_gap_s", d.max_gap_s, positive=True),
        max_jump_m=t.number("max_jump_m", d.max_jump_m, positive=True),
    )
    t.finish()
    return cfg


def _loop(t: Table, period_s: float) -> LoopConfig:
    d = LoopConfig()
    deadline = t.optional_number("deadline_s", positive=True)
    if deadline is not None and deadline < period_s:
        raise t.error("deadline_s", f"must be >= the control period ({period_s:g} s)")
    cfg = LoopConfig(
        deadline_s=deadline,
        align_to_telemetry=t.boolean("align_to_telemetry", d.align_to_telemetry),
        phase_offset_ms=t.number("phase_offset_ms", d.phase_offset_ms, minimum=0.0),
        phase_slew_ms=t.number("phase_slew_ms", d.phase_slew_ms, positive=True),
        phase_deadband_ms=t.number("phase_deadband_ms", d.phase_deadband_ms, minimum=0.0),
    )
    t.finish()
    return cfg


def _current(t: Table) -> CurrentConfig:
    speed_m_s = t.number("prior_speed_m_s", 0.0, minimum=0.0, maximum=MAX_PRIOR_CURRENT_M_S)
    yaw_rad = course_deg_to_yaw_rad(t.number("prior_toward_deg", 0.0))
    cfg = CurrentConfig(
        estimate=t.boolean("estimate", CurrentConfig.estimate),
        prior_enu_m_s=(speed_m_s * math.cos(yaw_rad), speed_m_s * math.sin(yaw_rad)),
    )
    t.finish()
    return cfg


def _solver(t: Table) -> SolverConfig:
    cfg = SolverConfig(t.string("backend", SolverConfig.backend, choices=BACKENDS))
    t.finish()
    return cfg


def _log(t: Table, base: Path) -> LogConfig:
    path = _path(base, t.string("path", ""))
    if path is not None and not Path(path).parent.is_dir():
        raise t.error("path", f"directory {Path(path).parent} does not exist")
    cfg = LogConfig(
        path=path,
        file_level=t.string("file_level", "debug", choices=LOG_LEVELS),
        stderr_level=t.string("stderr_level", "info", choices=LOG_LEVELS),
    )
    t.finish()
    return cfg


def parse_runtime_config(data: dict[str, Any], source: str | Path) -> RuntimeConfig:
    p = Path(source)
    base = p.resolve().parent
    t = Table(data, p)
    name = t.string("name", p.stem)
    link = _link(t.table("link", required=True), base)
    vehicle = _vehicle(t.table("vehicle"), base, p)
    origin = _origin(t.table("origin", required=True))
    mission = _mission(t.table("mission", required=True), base)
    controller_data = t.raw("controller") or {}
    controller = parse_controller_config(controller_data, p)
    safety = _safety(t.table("safety"))
    position_filter = _filter(t.table("filter"))
    loop = _loop(t.table("loop"), controller.control_period_s)
    solver = _solver(t.table("solver"))
    log = _log(t.table("log"), base)
    current = _current(t.table("current"))
    t.finish()
    return RuntimeConfig(
        source=str(p),
        name=name,
        link=link,
        vehicle=vehicle,
        origin=origin,
        mission=mission,
        controller=controller,
        safety=safety,
        filter=position_filter,
        loop=loop,
        solver=solver,
        log=log,
        current=current,
    )


def load_runtime_config(path: str | Path) -> RuntimeConfig:
    """Read and validate a runtime config; raises SettingsError naming file, key, reason."""
    return parse_runtime_config(load_toml(path), path)
