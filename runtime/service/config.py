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
    ais_max_age_s = 45.0             # forget an AIS report older than this (tslc-dated;
                                     # Rover re-sends each vessel every 30 s; at anchor 240 s)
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
    solve_margin_ms = 10.0           # Ipopt stops this long before the deadline (send, log)
    align_to_telemetry = true        # slew the grid's phase to just after each position fix
    [world]                          # charted hazards and the fence (docs/world.md)
    hazards = "harbour.geojson"      # optional: GeoJSON or a QGC .plan's geoFence, about [origin]
    clearance_m = 1.5                # hull-to-hazard clearance
    use_vehicle_fence = true         # download the vehicle's fence (MAV_MISSION_TYPE_FENCE)
    fence_required = false           # true: only neutral until the fence is downloaded
    fence_poll_period_s = 10.0       # re-read it this often (ArduPilot announces no change)
    [log]
    path = "log/run.jsonl"           # optional JSON-lines file
    file_level = "debug"             # debug: one record per control step
    stderr_level = "info"            # events only (journald under systemd)

Ranges (issue 13, item 5). Beyond "a number, finite, of the right sign", every value must be
physically and electrically meaningful; the bounds are module constants:

* ``[controller]`` (:data:`CONTROLLER_RANGES`): ``control_period_s`` in [0.02, 1] s (50 Hz is
  what a 57600 baud line carries with room for telemetry; slower than 1 Hz is not control);
  speeds <= 10 m/s, accelerations <= 5 m/s^2, lengths within 1 km, ``grid_m`` >= 0.01 m (a
  finer speed-profile grid is memory, not precision). Overrides per second must fit the link
  budget: ``(1 / control_period_s) x 65 B`` (a signed RC_CHANNELS_OVERRIDE) plus heartbeats
  may use at most half of a serial line's ``baud / 10`` bytes per second.
* ``[controller.weights]``: names must be weights of the generated OCP (the solver manifest,
  ``generated/manifest.json``), values in [0, 1e6] (1e308 turned every step neutral).
* ``[link]`` (:data:`LINK_RANGES`): ``heartbeat_period_s`` in [0.2, 2] s (ArduPilot's GCS
  failsafe needs ours; 1e-9 was a flood), ``vehicle_timeout_s`` in [1.5, 10] s and at least
  twice our heartbeat period (the vehicle's heartbeat is 1 Hz), ``reconnect_period_s`` and
  ``command_timeout_s`` in [0.05, 10] s, ``command_retries`` <= 10, serial ``baud`` in
  [9600, 4000000].
* ``[safety]``, ``[filter]``, ``[loop]``, ``[mission]``: see the ``_safety`` ... helpers.
* Paths: no NUL, <= 4096 bytes, components <= 255; files read (profile, plan, signing key)
  must be regular files (a plan or profile <= 1 MiB, a key exactly 32 bytes); log and tlog
  paths must be files (not a directory) in an existing, writable directory, and not under
  ``/proc``, ``/sys`` or ``/dev``.

Why ``max_telemetry_age_s = 0.3``: the design asks for neutral within 0.5 s of telemetry
stopping. The worst case is the age limit + one control period (0.1 s) + the time to put the
override on the wire (~10 ms at 57600 baud): 0.3 + 0.1 + 0.01 < 0.5 s. At 10 Hz telemetry
0.3 s is three missed position messages, so a single lost frame does not stop the boat.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from seadrone.firmware_bridge.mavlink.codec import SigningKeyError, load_signing_key
from seadrone.firmware_bridge.mavlink.link import LinkSettings
from seadrone.firmware_bridge.mavlink.mission import MAV_CMD_NAV_WAYPOINT, MissionItem, load_plan
from seadrone.firmware_bridge.mavlink.perception import PerceptionSettings
from seadrone.firmware_bridge.mavlink.transport import Endpoint
from seadrone.firmware_bridge.vessel.frames import (
    GeodeticOrigin,
    course_deg_to_yaw_rad,
    geodetic_to_enu_m,
)
from seadrone.firmware_bridge.vessel.profile import DEFAULT_PROFILE, VesselProfile, load_profile
from seadrone.firmware_bridge.vessel.settings import (
    MAX_MAP_BYTES,
    SettingsError,
    Table,
    check_path_text,
    decode_utf8,
    load_json,
    load_toml,
    read_settings_file,
)
from seadrone.runtime.control.controller import ControllerConfig, parse_controller_config
from seadrone.runtime.control.fusion import FusionConfig
from seadrone.runtime.control.guidance import GuidanceConfig
from seadrone.runtime.control.hazard_files import DEFAULT_CLEARANCE_M, HazardFeature
from seadrone.runtime.control.route import (
    DEFAULT_HEADING_TOLERANCE_DEG,
    DEFAULT_MIN_SEPARATION_M,
    DEFAULT_POSITION_TOLERANCE_M,
    Pose,
    Route,
    StartState,
    Waypoint,
)
from seadrone.runtime.control.solver_types import BACKENDS, MANIFEST, Manifest, SolverLoadError
from seadrone.runtime.control.state_filter import PositionFilterConfig
from seadrone.runtime.service.world import FENCE_POLL_PERIOD_S, load_hazard_file

#: Modes in which ArduPilot Rover passes RC1/RC3 straight to the thrusters (two paddles).
#: Every other mode steers by itself, so our thrust would not be thrust.
SUPPORTED_MODES: dict[str, int] = {"MANUAL": 0}
#: ``[mission] source``: the config's own points, the vehicle's mission, a .plan file.
MISSION_SOURCES = ("local", "vehicle", "plan")
LOG_LEVELS = ("debug", "info", "warning", "error")
#: A prior current faster than this is a typo, not a lake (the boat makes about 2 m/s).
MAX_PRIOR_CURRENT_M_S = 2.0
#: (minimum, maximum) of every [controller] number (module docstring); a key missing here is
#: bounded by ``_DEFAULT_RANGE``.
CONTROLLER_RANGES: dict[str, tuple[float, float]] = {
    "control_period_s": (0.02, 1.0),
    "planning_margin_m": (0.0, 50.0),
    "reference_margin_m": (0.0, 50.0),
    "rest_speed_m_s": (1e-3, 1.0),
    "rest_yaw_rate_deg_s": (1e-3, 30.0),
    "cruise_speed_m_s": (0.05, 10.0),
    "accel_m_s2": (1e-3, 5.0),
    "decel_m_s2": (1e-3, 5.0),
    "corner_radius_m": (0.0, 100.0),
    "lateral_accel_m_s2": (1e-3, 5.0),
    "curvature_window_m": (0.1, 100.0),
    "corner_speed_ratio_min": (0.01, 1.0),
    "arrival_radius_m": (0.1, 100.0),
    "grid_m": (0.01, 10.0),
    "arc_step_deg": (0.1, 45.0),
    "search_ahead_m": (1.0, 1000.0),
}
_DEFAULT_RANGE = (0.0, 1e3)
#: Mission points in ENU metres within this of the origin (a boat's working area; farther
#: belongs in latitude/longitude, where the geodetic conversion stays exact).
MAX_LOCAL_M = 100_000.0
MAX_WEIGHT = 1e6
LINK_RANGES: dict[str, tuple[float, float]] = {
    "heartbeat_period_s": (0.2, 2.0),
    "vehicle_timeout_s": (1.5, 10.0),
    "reconnect_period_s": (0.05, 10.0),
    "command_timeout_s": (0.05, 10.0),
}
MAX_COMMAND_RETRIES = 10
BAUD_RANGE = (9600, 4_000_000)
#: Bytes of one signed MAVLink 2 RC_CHANNELS_OVERRIDE / HEARTBEAT on the wire.
OVERRIDE_FRAME_BYTES = 65
HEARTBEAT_FRAME_BYTES = 34
#: Share of a serial line's bytes our own sends may take (the rest is telemetry, AIS).
UPLINK_SHARE = 0.5
_NO_LOGS_UNDER = ("/proc", "/sys", "/dev")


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
    ais_max_age_s: float = 45.0
    #: After the last solved plan, how long a decaying replay of it may be sent (solver
    #: fallback, overrunning step) before neutral (issue 13 item 2).
    fallback_horizon_s: float = 1.0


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
    #: Ipopt's solve is stopped this long before the step's deadline: what the step does after
    #: the solve (send the override, log) must fit in it.
    solve_margin_ms: float = 10.0
    align_to_telemetry: bool = True
    phase_offset_ms: float = 5.0
    phase_slew_ms: float = 2.0
    phase_deadband_ms: float = 3.0


@dataclass(frozen=True)
class WorldConfig:
    """``[world]``: the static hazards and the vehicle's fence (runtime/service/world.py)."""

    hazards_file: str | None = None
    clearance_m: float = DEFAULT_CLEARANCE_M
    use_vehicle_fence: bool = True
    fence_required: bool = False
    fence_poll_period_s: float = FENCE_POLL_PERIOD_S

    def static_features(self, origin: GeodeticOrigin) -> list[HazardFeature]:
        """The map file's features in ENU about ``origin`` (validated at load already)."""
        return load_hazard_file(self.hazards_file, origin) if self.hazards_file else []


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
    perception: PerceptionSettings = field(default_factory=PerceptionSettings)
    #: The fusion's knowledge of the sensor (its coverage) and its test of rest, from the
    #: same ``[perception]`` table (docs/perception.md).
    fusion: FusionConfig = field(default_factory=FusionConfig)
    world: WorldConfig = field(default_factory=WorldConfig)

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


def _path(base: Path, text: str | None, t: Table | None = None, key: str = "") -> str | None:
    if not text:
        return None
    if t is not None:
        check_path_text(t.source, t.key(key), text)
    p = Path(text).expanduser()
    out = str(p if p.is_absolute() else base / p)
    if t is not None:
        check_path_text(t.source, t.key(key), out)
    return out


def _check_writable_file(t: Table, key: str, path: str) -> None:
    """A log file we will append to: not a directory, not a device or /proc, in an existing
    directory we may write to."""
    p = Path(path)
    resolved = Path(os.path.realpath(p))
    if any(resolved == Path(d) or Path(d) in resolved.parents for d in _NO_LOGS_UNDER):
        raise t.error(key, f"{path}: not a place for a log file")
    try:
        if p.is_dir():
            raise t.error(key, f"{path} is a directory (give a file name)")
        if p.exists() and not p.is_file():
            raise t.error(key, f"{path} is not a regular file")
        if p.exists() and not os.access(p, os.W_OK):
            raise t.error(key, f"{path} is not writable")
        parent = p.parent
        if not parent.is_dir():
            raise t.error(key, f"directory {parent} does not exist")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise t.error(key, f"directory {parent} is not writable")
    except OSError as e:
        raise t.error(key, f"{path}: {e.strerror}") from None


def _check_ranges(
    t: Table, values: dict[str, float], ranges: dict[str, tuple[float, float]]
) -> None:
    for name, value in values.items():
        lo, hi = ranges.get(name, _DEFAULT_RANGE)
        if not lo <= value <= hi:
            raise t.error(name, f"must be in [{lo:g}, {hi:g}], got {value!r}")


def _link(t: Table, base: Path) -> LinkSettings:
    endpoint = t.data.get("endpoint")
    if isinstance(endpoint, str):
        try:
            Endpoint.parse(endpoint)
        except ValueError as e:
            raise t.error("endpoint", str(e)) from None
    settings = LinkSettings.from_table(t)
    _check_ranges(t, {k: getattr(settings, k) for k in LINK_RANGES}, LINK_RANGES)
    if settings.vehicle_timeout_s < 2.0 * settings.heartbeat_period_s:
        raise t.error("vehicle_timeout_s", "must be at least twice heartbeat_period_s")
    if settings.command_retries > MAX_COMMAND_RETRIES:
        raise t.error("command_retries", f"must be <= {MAX_COMMAND_RETRIES}")
    if isinstance(endpoint, str) and not endpoint.startswith("udp"):
        lo, hi = BAUD_RANGE
        if not lo <= settings.baud <= hi:
            raise t.error("baud", f"must be in [{lo}, {hi}], got {settings.baud}")
    key_path = _path(base, settings.signing_key_path, t, "signing_key_path")
    if key_path is not None:
        read_settings_file(key_path, t.source, t.key("signing_key_path"), max_bytes=1024)
        try:
            load_signing_key(key_path)
        except SigningKeyError as e:
            raise t.error("signing_key_path", str(e)) from None
    tlog_path = _path(base, settings.tlog_path, t, "tlog_path")
    if tlog_path is not None:
        _check_writable_file(t, "tlog_path", tlog_path)
    return replace(settings, signing_key_path=key_path, tlog_path=tlog_path)


def _check_link_budget(t: Table, link: LinkSettings, period_s: float) -> None:
    """Our own sends must fit ``UPLINK_SHARE`` of a serial line (module docstring)."""
    if link.endpoint.startswith("udp"):
        return
    need = OVERRIDE_FRAME_BYTES / period_s + HEARTBEAT_FRAME_BYTES / link.heartbeat_period_s
    have = UPLINK_SHARE * link.baud / 10.0
    if need > have:
        raise t.error(
            "controller.control_period_s",
            f"{1.0 / period_s:g} overrides/s need {need:.0f} B/s, more than "
            f"{UPLINK_SHARE:.0%} of {link.baud} baud ({have:.0f} B/s)",
        )


def _vehicle(t: Table, base: Path, source: Path) -> VehicleConfig:
    name = t.string("profile", DEFAULT_PROFILE)
    check_path_text(t.source, t.key("profile"), name)
    if name.endswith(".toml") or "/" in name:
        name = _path(base, name, t, "profile") or name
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
        t.number("altitude_m", 0.0, minimum=-500.0, maximum=9000.0),
    )
    t.finish()
    return origin


def _point(t: Table, geodetic_allowed: bool) -> MissionPoint:
    has_enu = t.has("x") or t.has("y")
    has_geo = t.has("latitude_deg") or t.has("longitude_deg")
    speed = t.optional_number("speed", positive=True, maximum=10.0)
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
    return MissionPoint(
        x_m=t.number("x", minimum=-MAX_LOCAL_M, maximum=MAX_LOCAL_M),
        y_m=t.number("y", minimum=-MAX_LOCAL_M, maximum=MAX_LOCAL_M),
        speed_m_s=speed,
    )


def _mission_items(t: Table, base: Path, source: str) -> Mission:
    for key in ("goal", "waypoints"):
        if t.has(key):
            raise t.error(key, f"not used with source = {source!r} (the points come from it)")
    d = Mission(())
    acceptance = t.number(
        "acceptance_radius_m", d.acceptance_radius_m, positive=True, maximum=1000.0
    )
    tol_pos = t.number("position_tolerance_m", d.position_tolerance_m, positive=True, maximum=1e3)
    if source == "plan":
        plan_file = _path(base, t.string("plan_file"), t, "plan_file")
        assert plan_file is not None
        decode_utf8(
            read_settings_file(plan_file, t.source, t.key("plan_file")),
            t.source,
            t.key("plan_file"),
        )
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
        poll_period_s=t.number("poll_period_s", d.poll_period_s, minimum=0.5, maximum=3600.0),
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
    tol_pos = g.number(
        "position_tolerance_m", DEFAULT_POSITION_TOLERANCE_M, positive=True, maximum=1e3
    )
    tol_head = g.number(
        "heading_tolerance_deg", DEFAULT_HEADING_TOLERANCE_DEG, positive=True, maximum=180.0
    )
    g.finish()
    t.finish()
    return Mission((point,), yaw, tol_pos, tol_head)


def _perception(t: Table) -> tuple[PerceptionSettings, FusionConfig]:
    """``[perception]``: the perception computer's detections and what the fusion knows of
    its sensor (docs/perception.md)."""
    d = PerceptionSettings()
    s = PerceptionSettings(
        component=t.integer("component", d.component, minimum=0, maximum=255),
        position_sigma_m=t.number(
            "position_sigma_m", d.position_sigma_m, positive=True, maximum=100.0
        ),
        heading_sigma_deg=t.number(
            "heading_sigma_deg", d.heading_sigma_deg, positive=True, maximum=30.0
        ),
        cluster_gap_m=t.number("cluster_gap_m", d.cluster_gap_m, positive=True, maximum=100.0),
        min_radius_m=t.number("min_radius_m", d.min_radius_m, positive=True, maximum=100.0),
    )
    f = FusionConfig()
    range_m = t.optional_number("range_m", positive=True, maximum=10_000.0)
    stationary = t.number(
        "stationary_confidence", f.stationary_confidence, positive=True, maximum=0.999999
    )
    fusion = FusionConfig(
        sensor_fov_deg=t.number("fov_deg", f.sensor_fov_deg, positive=True, maximum=360.0),
        sensor_range_m=math.inf if range_m is None else range_m,
        fov_margin_deg=t.number("fov_margin_deg", f.fov_margin_deg, minimum=0.0, maximum=90.0),
        stationary_confidence=stationary,
        moving_confidence=t.number(
            "moving_confidence", f.moving_confidence, minimum=stationary, maximum=0.999999
        ),
        stationary_test_max_speed_m_s=t.number(
            "stationary_test_max_speed_m_s",
            f.stationary_test_max_speed_m_s,
            positive=True,
            maximum=20.0,
        ),
    )
    t.finish()
    return s, fusion


def _safety(t: Table) -> SafetyConfig:
    d = SafetyConfig()
    s = SafetyConfig(
        min_separation_m=t.number(
            "min_separation_m", d.min_separation_m, minimum=0.0, maximum=500.0
        ),
        max_telemetry_age_s=t.number(
            "max_telemetry_age_s", d.max_telemetry_age_s, positive=True, maximum=5.0
        ),
        ais_max_age_s=t.number("ais_max_age_s", d.ais_max_age_s, positive=True, maximum=600.0),
        fallback_horizon_s=t.number(
            "fallback_horizon_s", d.fallback_horizon_s, positive=True, maximum=3.0
        ),
    )
    t.finish()
    return s


def _filter(t: Table) -> PositionFilterConfig:
    d = PositionFilterConfig()
    cfg = PositionFilterConfig(
        position_gain=t.number("position_gain", d.position_gain, positive=True, maximum=1.0),
        max_gap_s=t.number("max_gap_s", d.max_gap_s, positive=True, maximum=60.0),
        max_jump_m=t.number("max_jump_m", d.max_jump_m, positive=True, maximum=100.0),
        reacquire_fixes=t.integer("reacquire_fixes", d.reacquire_fixes, minimum=1, maximum=100),
        neutral_after=t.integer("neutral_after", d.neutral_after, minimum=1, maximum=100),
    )
    t.finish()
    return cfg


def _loop(t: Table, period_s: float) -> LoopConfig:
    d = LoopConfig()
    deadline = t.optional_number("deadline_s", positive=True, maximum=10.0 * period_s)
    if deadline is not None and deadline < period_s:
        raise t.error("deadline_s", f"must be >= the control period ({period_s:g} s)")
    period_ms = period_s * 1e3
    cfg = LoopConfig(
        deadline_s=deadline,
        solve_margin_ms=t.number(
            "solve_margin_ms", d.solve_margin_ms, minimum=0.0, maximum=0.9 * period_ms
        ),
        align_to_telemetry=t.boolean("align_to_telemetry", d.align_to_telemetry),
        phase_offset_ms=t.number(
            "phase_offset_ms", d.phase_offset_ms, minimum=0.0, maximum=period_ms
        ),
        phase_slew_ms=t.number("phase_slew_ms", d.phase_slew_ms, positive=True, maximum=period_ms),
        phase_deadband_ms=t.number(
            "phase_deadband_ms", d.phase_deadband_ms, minimum=0.0, maximum=period_ms
        ),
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


def _first_position(value: Any) -> tuple[float, float] | None:
    """The first ``[a, b, ...]`` pair of numbers in a parsed JSON document (depth first)."""
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, list):
            if len(v) in (2, 3) and all(
                isinstance(c, int | float) and not isinstance(c, bool) for c in v
            ):
                return float(v[0]), float(v[1])
            stack.extend(reversed(v))
        elif isinstance(v, dict):
            stack.extend(reversed(list(v.values())))
    return None


def _world(t: Table, base: Path, origin: GeodeticOrigin | None) -> WorldConfig:
    d = WorldConfig()
    hazards = _path(base, t.string("hazards", ""), t, "hazards")
    if hazards is not None:
        # Validated now, about the origin (or, with first_fix, about the map's own first
        # position: the same shapes within millimetres at harbour scale).
        read_settings_file(hazards, t.source, t.key("hazards"), MAX_MAP_BYTES)
        data = load_json(hazards)
        at = origin
        if at is None:
            first = _first_position(data)
            if first is not None:
                lat, lon = (first[1], first[0]) if not hazards.endswith(".plan") else first
                if -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0:
                    at = GeodeticOrigin(lat, lon)
        load_hazard_file(hazards, at or GeodeticOrigin(0.0, 0.0))
    use_fence = t.boolean("use_vehicle_fence", d.use_vehicle_fence)
    required = t.boolean("fence_required", d.fence_required)
    if required and not use_fence:
        raise t.error("fence_required", "needs use_vehicle_fence = true")
    world = WorldConfig(
        hazards_file=hazards,
        clearance_m=t.number("clearance_m", d.clearance_m, minimum=0.0, maximum=100.0),
        use_vehicle_fence=use_fence,
        fence_required=required,
        fence_poll_period_s=t.number(
            "fence_poll_period_s", d.fence_poll_period_s, minimum=1.0, maximum=3600.0
        ),
    )
    t.finish()
    return world


def _log(t: Table, base: Path) -> LogConfig:
    path = _path(base, t.string("path", ""), t, "path")
    if path is not None:
        _check_writable_file(t, "path", path)
    cfg = LogConfig(
        path=path,
        file_level=t.string("file_level", "debug", choices=LOG_LEVELS),
        stderr_level=t.string("stderr_level", "info", choices=LOG_LEVELS),
    )
    t.finish()
    return cfg


def _check_controller(t: Table, c: ControllerConfig) -> None:
    """Ranges of the [controller] numbers and the weights' names and values (module
    docstring); ``parse_controller_config`` has checked types, finiteness and signs."""
    values = {
        f.name: float(getattr(c, f.name))
        for f in fields(c)
        if f.name not in ("weights", "guidance_config")
    }
    values.update(
        {f.name: float(getattr(c.guidance_config, f.name)) for f in fields(GuidanceConfig)}
    )
    _check_ranges(t, values, CONTROLLER_RANGES)
    if not c.weights:
        return
    known = _ocp_weights()
    w = t.table("weights")
    for name, value in c.weights.items():
        if known is not None and name not in known:
            raise w.error(name, f"not a weight of the generated OCP (have: {', '.join(known)})")
        if not 0.0 <= value <= MAX_WEIGHT:
            raise w.error(name, f"must be in [0, {MAX_WEIGHT:g}], got {value!r}")


def _ocp_weights() -> tuple[str, ...] | None:
    """The OCP's weight names from the solver manifest (None: no manifest to check against;
    loading the solver then refuses the run with its own error)."""
    try:
        return tuple(Manifest.load(MANIFEST).weights)
    except (SolverLoadError, KeyError, TypeError, AttributeError):
        return None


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
    _check_controller(Table(controller_data, p, "controller"), controller)
    _check_link_budget(t, link, controller.control_period_s)
    safety = _safety(t.table("safety"))
    position_filter = _filter(t.table("filter"))
    loop = _loop(t.table("loop"), controller.control_period_s)
    solver = _solver(t.table("solver"))
    log = _log(t.table("log"), base)
    current = _current(t.table("current"))
    perception, fusion = _perception(t.table("perception"))
    world = _world(t.table("world"), base, origin)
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
        perception=perception,
        fusion=fusion,
        world=world,
    )


def load_runtime_config(path: str | Path) -> RuntimeConfig:
    """Read and validate a runtime config; raises SettingsError naming file, key, reason."""
    return parse_runtime_config(load_toml(path), path)
