"""The SITL stub: ArduPilot Rover (boat, skid steering) over MAVLink, with a simulated boat.

What a ground station or the runtime sees is the control-unit contract of DESIGN.md:

- HEARTBEAT at 1 Hz: ``MAV_TYPE_SURFACE_BOAT``, ``MAV_AUTOPILOT_ARDUPILOTMEGA``, Rover custom
  mode numbers (:class:`RoverMode`), ``base_mode`` with CUSTOM_MODE_ENABLED (+ SAFETY_ARMED);
- COMMAND_LONG (and COMMAND_INT) always answered with COMMAND_ACK: arm/disarm, DO_SET_MODE,
  SET/GET_MESSAGE_INTERVAL, REQUEST_MESSAGE (AUTOPILOT_VERSION and every streamed message);
  anything else is MAV_RESULT_UNSUPPORTED. SET_MODE is acknowledged as ArduPilot does
  (COMMAND_ACK with ``command`` = 11);
- the parameter protocol over a small set (:data:`DEFAULT_PARAMETERS`);
- RC_CHANNELS_OVERRIDE as ArduPilot takes it: only from SYSID_MYGCS and addressed to us;
  channels 1-8: 65535 ignore, 0 release; channels 9-18: 0/65535 ignore, 65534 release;
  an override expires after RC_OVERRIDE_TIME s (0 disables overrides, -1 never expires);
  expiry means neutral thrust and, with FS_GCS_ENABLE, a switch to HOLD (as does the loss
  of the GCS heartbeat for FS_GCS_TIMEOUT s);
- the thrusters move only when armed and in MANUAL (two paddles: RC1 port, RC3 starboard);
  every other mode gives neutral (this stub does not navigate);
- SERVO_OUTPUT_RAW (servo1 port, servo3 starboard), SYS_STATUS, GLOBAL_POSITION_INT,
  ATTITUDE, LOCAL_POSITION_NED at their message intervals, AIS_VESSEL for each obstacle
  (its course and speed at the time, after a scripted :class:`Maneuver` the new ones);
- with a signing key, unsigned frames are refused (except RADIO_STATUS, as ArduPilot);
- the fence (mission type 1) validated on upload as ArduPilot does and enforced as Rover does
  (FENCE_ENABLE, FENCE_TYPE, FENCE_ACTION, FENCE_RADIUS: :mod:`.fence`), FENCE_STATUS;
- the mission protocol (mission, fence and rally types): an
  upload (MISSION_COUNT -> MISSION_REQUEST_INT per item, re-requested after 1 s of silence,
  given up after 5 -> MISSION_ACK ACCEPTED) replaces the stored mission, downloads
  (MISSION_REQUEST_LIST, MISSION_REQUEST_INT / MISSION_REQUEST -> MISSION_ITEM_INT) answer
  from it, MISSION_CLEAR_ALL empties it. :attr:`SitlStub.mission_version` counts the
  changes. The stored items are kept as sent (ArduPilot would overwrite item 0 with home).
  MISSION_CURRENT / MISSION_ITEM_REACHED from the companion (which reports progress because
  it steers in MANUAL) are recorded in :attr:`SitlStub.mission_reports` and re-sent as the
  vehicle's own, so a ground station on another transport (:class:`FanoutTransport`) sees
  them.

Behind it is the truth the controller does not know exactly: :class:`~.plant.Plant` (quadratic
drag, thrust lag, RK4), fed with ``profile.curve.thrust_n(command from PWM)``, a water current,
and seeded GPS/compass/gyro noise, and the AIS traffic (:class:`StubObstacle`, moving by
:class:`~.traffic.TrafficMotion`). Physics runs on a fixed step; :meth:`SitlStub.run_for`,
:meth:`start` and :meth:`stop` pace it in real time; :meth:`SitlStub.hold` freezes the
world (plant and traffic) while MAVLink goes on.

Run it as a process with ``seadrone sitl SCENARIO --udp HOST:PORT | --pty [LINK] | --serial
PATH`` (seadrone/cli.py; the one stub command: it serves a scenario's world).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from seadrone.firmware_bridge.mavlink.ardupilot import RoverMode, gcs_sysid_param, this_sysid_param
from seadrone.firmware_bridge.mavlink.codec import Codec, Message, mavlink2
from seadrone.firmware_bridge.mavlink.fence import (
    MISSION_TYPE_FENCE,
    Fence,
    FenceError,
    fence_from_items,
    fence_items,
)
from seadrone.firmware_bridge.mavlink.mission import (
    MAV_CMD_NAV_WAYPOINT,
    MISSION_TYPE_MISSION,
    MissionItem,
)
from seadrone.firmware_bridge.mavlink.perception import DEFAULT_PERCEPTION_COMPONENT
from seadrone.firmware_bridge.mavlink.transport import (
    Transport,
    TransportLost,
)
from seadrone.firmware_bridge.sitl.ais import AisReceiver
from seadrone.firmware_bridge.sitl.fence import StubFence
from seadrone.firmware_bridge.sitl.params import (
    ParamSpec,
    coerce,
    load_parm,
    read_storage,
    rover_parameters,
    write_storage,
)
from seadrone.firmware_bridge.sitl.perception import (
    PerceptionModel,
    PerceptionSensor,
    SeenObject,
    scan_messages,
)
from seadrone.firmware_bridge.sitl.traffic import Maneuver, TrafficMotion
from seadrone.firmware_bridge.sitl.vehicle import RoverVehicle, VehicleControl, prearm_failures
from seadrone.firmware_bridge.vessel.frames import (
    SIMULATION_ORIGIN,
    GeodeticOrigin,
    course_rad_to_yaw_rad,
    enu_to_geodetic,
    geodetic_to_enu_m,
    ground_velocity_from_body,
    yaw_enu_to_ned_rad,
    yaw_rad_to_course_rad,
)
from seadrone.firmware_bridge.vessel.plant import Plant, vessel_derivatives
from seadrone.firmware_bridge.vessel.profile import VesselProfile, load_profile

log = logging.getLogger(__name__)


_F32 = mavlink2.MAV_PARAM_TYPE_REAL32
#: PARAM_VALUE.param_index of -1 (uint16 on the wire): "not from a list".
_PARAM_INDEX_NONE = 65535

#: Rover's parameters at their defaults (a boat, FRAME_CLASS 2; firmware 4.5/4.6 names):
#: :func:`~.params.rover_parameters`. ``ParamSpec`` stays importable from here.
DEFAULT_PARAMETERS: Mapping[str, ParamSpec] = rover_parameters("4.6")

_MSG = mavlink2
#: Modes Mode::allows_arming() lets arm (Rover/mode.h: not INITIALISING, RTL, SMART_RTL, ...).
_ARMABLE_MODES = frozenset(
    {
        RoverMode.MANUAL,
        RoverMode.HOLD,
        RoverMode.ACRO,
        RoverMode.STEERING,
        RoverMode.GUIDED,
        RoverMode.AUTO,
    }
)
#: The messages the stub can stream and the stream (SRn_* / MAVn_* rate parameter) each is
#: in, from Rover's stream tables (``Rover/GCS_Mavlink.cpp`` @00ba2787 for 4.5/4.6,
#: ``libraries/GCS_MAVLink/GCS_MAVLink_Parameters.cpp`` @07874551 for 4.7): MISSION_CURRENT
#: (MSG_CURRENT_WAYPOINT), SYS_STATUS, GPS_RAW_INT and FENCE_STATUS in EXT_STAT, ATTITUDE in EXTRA1,
#: GLOBAL_POSITION_INT and LOCAL_POSITION_NED in POSITION, SERVO_OUTPUT_RAW in RC_CHAN,
#: VFR_HUD in EXTRA2, AIS_VESSEL in ADSB. ``None``: no stream (HEARTBEAT is sent at 1 Hz by
#: the scheduler; HOME_POSITION only on request or with a message interval).
MESSAGE_STREAMS: Mapping[int, str | None] = {
    _MSG.MAVLINK_MSG_ID_HEARTBEAT: None,
    _MSG.MAVLINK_MSG_ID_SYS_STATUS: "EXT_STAT",
    _MSG.MAVLINK_MSG_ID_GPS_RAW_INT: "EXT_STAT",
    _MSG.MAVLINK_MSG_ID_MISSION_CURRENT: "EXT_STAT",
    # built only while FENCE_ENABLE is set and a fence is present
    _MSG.MAVLINK_MSG_ID_FENCE_STATUS: "EXT_STAT",
    _MSG.MAVLINK_MSG_ID_ATTITUDE: "EXTRA1",
    _MSG.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "POSITION",
    _MSG.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "POSITION",
    _MSG.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: "RC_CHAN",
    _MSG.MAVLINK_MSG_ID_VFR_HUD: "EXTRA2",
    _MSG.MAVLINK_MSG_ID_AIS_VESSEL: "ADSB",
    _MSG.MAVLINK_MSG_ID_HOME_POSITION: None,
}
#: Rates of the messages without a stream (Hz); the others follow their SRn_* parameter
#: (Rover: every stream 1 Hz, ADSB 0, in 4.5, 4.6 and 4.7).
_UNSTREAMED_RATES_HZ: Mapping[int, float] = {
    _MSG.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    _MSG.MAVLINK_MSG_ID_HOME_POSITION: 0.0,
}

# REQUEST_DATA_STREAM (MAVProxy sends it on connect): stream group -> messages.
_DATA_STREAMS: Mapping[int, tuple[int, ...]] = {
    _MSG.MAV_DATA_STREAM_EXTENDED_STATUS: (
        _MSG.MAVLINK_MSG_ID_SYS_STATUS,
        _MSG.MAVLINK_MSG_ID_GPS_RAW_INT,
        _MSG.MAVLINK_MSG_ID_FENCE_STATUS,
    ),
    _MSG.MAV_DATA_STREAM_EXTRA2: (_MSG.MAVLINK_MSG_ID_VFR_HUD,),
    _MSG.MAV_DATA_STREAM_RC_CHANNELS: (_MSG.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,),
    _MSG.MAV_DATA_STREAM_POSITION: (
        _MSG.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        _MSG.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    ),
    _MSG.MAV_DATA_STREAM_EXTRA1: (_MSG.MAVLINK_MSG_ID_ATTITUDE,),
}
#: ArduPilot's STREAM_ADSB has no MAV_DATA_STREAM number: only MAV_DATA_STREAM_ALL sets it
#: (GCS_MAVLINK::handle_request_data_stream loops over all streams but PARAMS).
_ADSB_STREAM: tuple[int, ...] = (_MSG.MAVLINK_MSG_ID_AIS_VESSEL,)

_FORCE_ARM_MAGIC = 21196
#: Mission protocol types the stub stores: mission, fence, rally.
_ITEM_TYPES = (
    MISSION_TYPE_MISSION,
    int(_MSG.MAV_MISSION_TYPE_FENCE),
    int(_MSG.MAV_MISSION_TYPE_RALLY),
)
_GLOBAL_FRAMES = frozenset(
    int(f)
    for f in (
        _MSG.MAV_FRAME_GLOBAL,
        _MSG.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        _MSG.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    )
)
#: Rover modes whose Mode::set_desired_speed accepts DO_CHANGE_SPEED (mode_auto.cpp,
#: mode_guided.cpp, mode_rtl.cpp, mode_smart_rtl.cpp, mode_loiter.cpp).
_SPEED_MODES = (
    RoverMode.AUTO,
    RoverMode.GUIDED,
    RoverMode.RTL,
    RoverMode.SMART_RTL,
    RoverMode.LOITER,
)
_FIRMWARE_VERSION = (4 << 24) | (5 << 16) | (7 << 8) | _MSG.FIRMWARE_VERSION_TYPE_OFFICIAL


@dataclass(frozen=True)
class StubObstacle:
    """A vessel of the stub's AIS traffic. ``course_rad`` is nautical (0 = north, clockwise)
    and is the initial course; with a ``maneuver`` (ENU, as in scenario files) the velocity
    changes at ``maneuver.at_s`` and AIS reports the new course and speed from then on."""

    x_m: float
    y_m: float
    radius_m: float
    speed_m_s: float = 0.0
    course_rad: float = 0.0
    mmsi: int = 0  # 0: assigned from the obstacle's index
    name: str = ""
    maneuver: Maneuver | None = None
    ais: bool = True  # False: no transponder; only the perception model sees it

    @property
    def motion(self) -> TrafficMotion:
        return TrafficMotion(
            self.x_m,
            self.y_m,
            self.speed_m_s,
            course_rad_to_yaw_rad(self.course_rad),
            self.maneuver,
        )

    def position_at(self, time_s: float) -> tuple[float, float]:
        """ENU position after ``time_s``."""
        return self.motion.position_at(time_s)

    def course_speed_at(self, time_s: float) -> tuple[float, float]:
        """Nautical course over ground (rad, [0, 2π)) and speed (m/s) at ``time_s``: what
        AIS reports."""
        if self.maneuver is None or time_s < self.maneuver.at_s:
            return self.course_rad % (2.0 * math.pi), self.speed_m_s
        speed, yaw = self.motion.speed_yaw_at(time_s)
        return yaw_rad_to_course_rad(yaw), speed


def _default_profile() -> VesselProfile:
    return load_profile("wamv")


def cruise_thrust_n(
    profile: VesselProfile, state: Sequence[float], current_enu_m_s: Sequence[float]
) -> tuple[float, float]:
    """Equal port and starboard thrust (N) that hold ``state``'s surge speed (no surge
    acceleration), within the thrust limits: what a boat under way is already delivering."""
    x = np.asarray(state, dtype=float)
    c = np.asarray(current_enu_m_s, dtype=float)
    # Surge acceleration is linear in the total thrust: two evaluations give the zero.
    a0 = vessel_derivatives(x, np.zeros(2), profile, c)[3]
    a1 = vessel_derivatives(x, np.ones(2), profile, c)[3]
    lo, hi = profile.thrust_limits_n
    each = float(np.clip(-a0 / (a1 - a0), lo, hi)) + 0.0  # + 0.0: no -0.0 at rest
    return each, each


@dataclass
class StubWorld:
    """Everything the stub simulates. Start state is ``[x, y, yaw, u, v, r]`` (ENU, FLU);
    ``start_thrust_n`` the thrusters' delivered thrust at the start ([port, starboard], N: the
    state of their lag), e.g. :func:`cruise_thrust_n` for a boat that starts under way."""

    profile: VesselProfile = field(default_factory=_default_profile)
    start_state: Sequence[float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    start_thrust_n: Sequence[float] = (0.0, 0.0)
    origin: GeodeticOrigin = SIMULATION_ORIGIN
    obstacles: list[StubObstacle] = field(default_factory=list)
    current_enu_m_s: tuple[float, float] = (0.0, 0.0)
    #: The fence the vehicle holds at power-up (as if the operator had uploaded it), and
    #: enforces: with one, FENCE_ENABLE defaults to 1 (a stored fence or a params file wins).
    fence: Fence | None = None
    gps_position_std_m: float = 0.2
    gps_velocity_std_m_s: float = 0.03
    compass_std_rad: float = 0.005
    gyro_std_rad_s: float = 0.002
    seed: int = 0
    #: The perception computer's sensor (``sitl/perception.py``); None: none on board.
    perception: PerceptionModel | None = None

    def __post_init__(self) -> None:
        if len(self.start_state) != 6 or not all(math.isfinite(x) for x in self.start_state):
            raise ValueError("start_state must be six finite numbers [x, y, yaw, u, v, r]")
        if len(self.start_thrust_n) != 2 or not all(math.isfinite(f) for f in self.start_thrust_n):
            raise ValueError("start_thrust_n must be two finite numbers [port, starboard]")
        for name in (
            "gps_position_std_m",
            "gps_velocity_std_m_s",
            "compass_std_rad",
            "gyro_std_rad_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be >= 0, got {value!r}")


@dataclass(frozen=True)
class StubSettings:
    """The stub's MAVLink identity and loop. ``params`` overrides defaults by name."""

    system_id: int = 1
    component_id: int = mavlink2.MAV_COMP_ID_AUTOPILOT1
    physics_step_s: float = 0.02
    initial_mode: RoverMode = RoverMode.MANUAL
    signing_key: bytes | None = None
    #: Message rates (Hz) over the streams' SRn_* parameters (the default: none, Rover's).
    message_rates_hz: Mapping[int, float] = field(default_factory=dict)
    params: Mapping[str, float] = field(default_factory=dict)
    #: Parameter names of this firmware line: "4.5", "4.6" (SYSID_*) or "4.7" (MAV_*SYSID).
    firmware: str = "4.6"
    #: A ``.parm`` file applied over Rover's defaults (like SITL's ``--defaults``), before
    #: ``params``.
    params_file: str | None = None
    #: Where parameters set over MAVLink and the mission are kept across a restart (JSON;
    #: Rover's EEPROM). None: forgotten at exit.
    storage_file: str | None = None
    #: An RC receiver's PWM per channel (1-based), read every loop; None: no receiver (an
    #: expired override then stays, as on a Rover that has never seen one).
    rc_receiver: Mapping[int, int] | None = None
    #: Every scenario vessel's AIS report interval (s); None: ITU-R M.1371's (2-10 s under
    #: way, 3 min at anchor; see :mod:`.ais`).
    ais_report_interval_s: float | None = None
    #: The outputs the port and starboard ESCs are wired to (SERVO_OUTPUT_RAW numbering).
    thruster_outputs: tuple[int, int] = (1, 3)

    def __post_init__(self) -> None:
        if not 0.001 <= self.physics_step_s <= 0.1:
            raise ValueError(f"physics_step_s must be in [0.001, 0.1], got {self.physics_step_s}")
        known = rover_parameters(self.firmware)  # raises for an unknown firmware
        unknown = sorted(set(self.params) - set(known))
        if unknown:
            raise ValueError(f"unknown stub parameter {unknown[0]!r} (firmware {self.firmware})")
        if (
            not all(1 <= o <= 16 for o in self.thruster_outputs)
            or len(set(self.thruster_outputs)) != 2
        ):
            raise ValueError(
                f"thruster_outputs must be two outputs 1-16, got {self.thruster_outputs}"
            )


@dataclass
class StubCounters:
    """What the stub refused or noticed (tests read these)."""

    frames_received: int = 0
    bad_frames: int = 0
    unsigned_rejected: int = 0
    foreign_refused: int = 0  # frames from another system refused by SYSID_ENFORCE
    commands: int = 0
    commands_unsupported: int = 0
    overrides_accepted: int = 0
    overrides_wrong_sysid: int = 0
    overrides_wrong_target: int = 0
    overrides_disabled: int = 0
    override_timeouts: int = 0
    gcs_failsafes: int = 0
    frames_sent: int = 0
    writes_dropped: int = 0


@dataclass(frozen=True)
class MissionReport:
    """A MISSION_CURRENT / MISSION_ITEM_REACHED the stub received (stub time)."""

    kind: str  # "current" or "reached"
    seq: int
    time_s: float
    source_system: int
    mission_version: int


@dataclass
class _MissionUpload:
    count: int
    requester: tuple[int, int]
    mission_type: int = MISSION_TYPE_MISSION
    items: list[MissionItem] = field(default_factory=list)
    requested_s: float = 0.0
    rerequests: int = 0


#: Stub seconds without the next item before it is requested again, and how often.
MISSION_REREQUEST_S = 1.0
MISSION_REREQUESTS = 5


class FanoutTransport:
    """Several transports as one: reads whatever arrives on any, writes to all of them.

    Lets a ground station (e.g. pymavlink on UDP) talk to the stub while the runtime owns
    the serial line, like a telemetry radio next to the companion's UART. The first
    transport is the primary (its read waits, the others are polled).
    """

    def __init__(self, transports: Sequence[Transport]) -> None:
        if not transports:
            raise ValueError("FanoutTransport needs at least one transport")
        self.transports = list(transports)

    @property
    def description(self) -> str:
        return "+".join(t.description for t in self.transports)

    @property
    def is_open(self) -> bool:
        return any(t.is_open for t in self.transports)

    def open(self) -> None:
        for t in self.transports:
            if not t.is_open:
                with contextlib.suppress(OSError):
                    t.open()

    def close(self) -> None:
        for t in self.transports:
            t.close()

    def read(self, timeout_s: float) -> bytes:
        chunks = []
        for t in self.transports[1:]:
            if t.is_open:
                with contextlib.suppress(TransportLost, OSError):
                    chunks.append(t.read(0.0))
        primary = self.transports[0]
        if primary.is_open:
            chunks.append(primary.read(0.0 if any(chunks) else timeout_s))
        else:
            time.sleep(min(timeout_s, 0.02))
        return b"".join(chunks)

    def write(self, data: bytes) -> bool:
        ok = False
        for t in self.transports:
            if t.is_open:
                with contextlib.suppress(TransportLost, OSError):
                    ok = t.write(data) or ok
        return ok


class _Control(VehicleControl):
    """What Rover's failsafe may do to the stub (called with the stub's lock held)."""

    def __init__(self, stub: SitlStub) -> None:
        self.stub = stub

    @property
    def mode(self) -> RoverMode:
        return self.stub._mode

    @property
    def armed(self) -> bool:
        return self.stub._armed

    def set_mode(self, mode: RoverMode) -> bool:
        return self.stub._set_mode(int(mode)) == int(_MSG.MAV_RESULT_ACCEPTED)

    def disarm(self) -> None:
        self.stub._armed = False


class SitlStub:
    """The simulated control unit. Serve it over any :mod:`.transport` transport.

    ``tick()`` runs one physics step and answers whatever has arrived (no waiting);
    ``run_for(s)`` runs ``s`` seconds in real time in the calling thread; ``start()`` /
    ``stop()`` do the same in a background thread. Properties are safe to read meanwhile.
    """

    def __init__(
        self, world: StubWorld, transport: Transport, settings: StubSettings | None = None
    ) -> None:
        self.world = world
        self.transport = transport
        self.settings = settings or StubSettings()
        s = self.settings
        self._specs = rover_parameters(s.firmware)
        self._params: dict[str, float] = {n: float(p.default) for n, p in self._specs.items()}
        self._sysid_name = this_sysid_param(s.firmware)
        self._gcs_sysid_name = gcs_sysid_param(s.firmware)
        self._params[self._sysid_name] = float(s.system_id)
        defaults: dict[str, float] = {}
        if s.params_file is not None:
            defaults.update(load_parm(s.params_file))
        defaults.update({k: float(v) for k, v in s.params.items()})
        for name, value in defaults.items():
            if name in self._specs:  # a .parm for another vehicle may name more: ignored
                self._params[name] = coerce(value, self._specs[name])
        stored = read_storage(s.storage_file) if s.storage_file else {}
        self._stored_params: dict[str, float] = {
            k: float(v) for k, v in stored.get("params", {}).items() if k in self._specs
        }
        self._params.update(self._stored_params)
        self.system_id = int(self._params[self._sysid_name])
        self.codec = Codec(
            self.system_id,
            s.component_id,
            s.signing_key,
            # GCS_Signing.cpp accept_unsigned_callback: RADIO_STATUS and RADIO (3DR radios
            # do not sign); channel 0 (USB) too, which this telemetry link is not.
            allow_unsigned=frozenset(
                {mavlink2.MAVLINK_MSG_ID_RADIO_STATUS, mavlink2.MAVLINK_MSG_ID_RADIO}
            ),
        )
        self.plant = Plant(
            world.profile,
            np.asarray(world.start_state, dtype=float),
            np.asarray(world.current_enu_m_s, dtype=float),
            thrust_n=np.asarray(world.start_thrust_n, dtype=float),
        )
        self._rng = np.random.default_rng(world.seed)
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.counters = StubCounters()
        self._time_s = 0.0
        # The world's clock (plant and traffic) stops while held; MAVLink runs on _time_s.
        self._world_time_s = 0.0
        self._held = False
        self._armed = False
        self._mode = s.initial_mode
        self.vehicle = RoverVehicle(self._params)
        self._control = _Control(self)
        self._failsafe_events_seen = 0
        self._outputs: dict[int, int] = {}
        self._servo_us = np.full(2, world.profile.pwm.neutral_us, dtype=int)
        self._motor_thrust_n = np.zeros(2)
        self._intervals_s: dict[int, float] = {}
        self._next_due_s: dict[int, float] = {}
        self._stream_prefix = "MAV1_" if s.firmware == "4.7" else "SR1_"
        self._reset_intervals()
        self.ais = AisReceiver(
            [o for o in world.obstacles if o.ais], world.origin, world.seed, s.ais_report_interval_s
        )
        # The perception computer: another component of this system on the same network
        # (docs/perception.md), scanning the world on the world's clock.
        self.perception = (
            PerceptionSensor(world.perception, world.seed) if world.perception is not None else None
        )
        self._perception_codec = Codec(self.system_id, DEFAULT_PERCEPTION_COMPONENT, s.signing_key)
        self._next_open_wall_s = 0.0
        self._next_tick_wall_s: float | None = None
        self._mission: list[MissionItem] = [MissionItem(**d) for d in stored.get("mission", [])]
        # Fence and rally points (mission_type 1, 2): MissionItemProtocol_Fence / _Rally,
        # stored as sent (the stub neither enforces a fence nor uses rally points).
        self._other_items: dict[int, list[MissionItem]] = {
            int(k): [MissionItem(**d) for d in v] for k, v in stored.get("items", {}).items()
        }
        # The fence Rover enforces (sitl/fence.py): the stored fence items, checked at 10 Hz.
        if world.fence is not None and MISSION_TYPE_FENCE not in self._other_items:
            self._other_items[MISSION_TYPE_FENCE] = fence_items(world.fence)
            if "FENCE_ENABLE" not in defaults and "FENCE_ENABLE" not in self._stored_params:
                self._params["FENCE_ENABLE"] = 1.0
        self.fence = StubFence(world.origin)
        self.fence.load(self._stored_fence())
        self._mission_current = 0  # AP_Mission's current command (MISSION_SET_CURRENT)
        self._desired_speed_m_s: float | None = None  # DO_CHANGE_SPEED
        # Home: where the boat was at power-up (AP_AHRS sets it at the first GPS fix); reset
        # to the current location at arming (AP_Arming_Rover::arm), moved by DO_SET_HOME.
        self._home: tuple[float, float, float] = self._here()
        self._mission_version = 0
        self._upload: _MissionUpload | None = None
        self._mission_reports: list[MissionReport] = []
        # The outputs at power-up (disarmed: trim on the motors, steering centred).
        self._set_outputs(self.vehicle.update(0.0, 0.0, self._control, s.rc_receiver))

    # --- read-only views ---------------------------------------------------------------

    @property
    def armed(self) -> bool:
        with self._lock:
            return self._armed

    @property
    def mode(self) -> RoverMode:
        with self._lock:
            return self._mode

    @property
    def time_s(self) -> float:
        with self._lock:
            return self._time_s

    @property
    def world_time_s(self) -> float:
        """Time of the simulated world (plant and traffic): :attr:`time_s` less the time the
        world was held (:meth:`hold`)."""
        with self._lock:
            return self._world_time_s

    @property
    def held(self) -> bool:
        with self._lock:
            return self._held

    @property
    def truth_state(self) -> np.ndarray:
        """The plant's true ``[x, y, yaw, u, v, r]`` (through the water)."""
        with self._lock:
            return self.plant.state.copy()

    @property
    def thrust_n(self) -> np.ndarray:
        """The thrust the lagged thrusters deliver now, [port, starboard]."""
        with self._lock:
            return self.plant.thrust_n.copy()

    @property
    def motor_thrust_n(self) -> np.ndarray:
        """The thrust the ESCs' PWM commands now, [port, starboard] (N): after Rover's
        whole output path (RC scaling, mixer, slew, SERVO ranges) and the profile's PWM map
        and curve, before the thrusters' lag (:attr:`thrust_n` is what they deliver)."""
        with self._lock:
            return self._motor_thrust_n.copy()

    @property
    def servo_pwm_us(self) -> tuple[int, int]:
        """The outputs the port and starboard ESCs are wired to (SERVO1 and SERVO3 unless
        ``thruster_outputs`` says otherwise), in microseconds (0: no pulses)."""
        with self._lock:
            return int(self._servo_us[0]), int(self._servo_us[1])

    @property
    def servo_outputs(self) -> dict[int, int]:
        """Every output's PWM (1-based), as SERVO_OUTPUT_RAW reports it."""
        with self._lock:
            return dict(self._outputs)

    @property
    def failsafe_events(self) -> list[tuple[float, str]]:
        """Rover's failsafe texts ("Radio Failsafe", "GCS Failsafe Cleared", ...) with the
        stub time they happened."""
        with self._lock:
            return list(self.vehicle.failsafe.events)

    @property
    def running(self) -> bool:
        """The background thread (``start()``) is alive."""
        return self._thread is not None and self._thread.is_alive()

    def param(self, name: str) -> float:
        with self._lock:
            return self._params[name]

    @property
    def mission(self) -> list[MissionItem]:
        """The stored mission (a copy)."""
        with self._lock:
            return list(self._mission)

    @property
    def mission_version(self) -> int:
        """Incremented by every completed upload and every clear."""
        with self._lock:
            return self._mission_version

    @property
    def mission_reports(self) -> list[MissionReport]:
        with self._lock:
            return list(self._mission_reports)

    def mission_reached(self, since_version: int = 0) -> list[int]:
        """Sequence numbers of MISSION_ITEM_REACHED received, in order."""
        return [
            r.seq
            for r in self.mission_reports
            if r.kind == "reached" and r.mission_version >= since_version
        ]

    def obstacle_positions(self) -> list[tuple[float, float]]:
        with self._lock:
            return [o.position_at(self._world_time_s) for o in self.world.obstacles]

    # --- running -----------------------------------------------------------------------

    def tick(self) -> None:
        """One fixed physics step: read what is there, step, publish what is due."""
        self._serve_input(0.0)
        with self._lock:
            self._step()

    def run_for(self, seconds: float) -> None:
        """Run ``seconds`` of simulated time, paced to the wall clock."""
        end_s = self.time_s + seconds - 0.5 * self.settings.physics_step_s
        while not self._stop.is_set() and self.time_s < end_s:
            self._tick_realtime()

    def start(self) -> SitlStub:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._loop, name="sitl-stub", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.transport.close()

    def __enter__(self) -> SitlStub:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def hold(self) -> None:
        """Freeze the world where it is: the plant is not stepped (its state, speed included,
        stays as it is) and the traffic does not move, while MAVLink is served as ever
        (heartbeats, telemetry of the frozen state, parameters, arming, overrides).

        For a scenario that starts under way: the boat would otherwise coast and the traffic
        close in while the companion connects, arms and engages, a hand-over that is no part
        of the encounter the scenario describes.
        """
        with self._lock:
            self._held = True

    def release(self) -> None:
        """Let the world run again from where it was held."""
        with self._lock:
            self._held = False

    def request_stop(self) -> None:
        """Ask a running ``run_for`` / thread to end after the current step (signal-safe)."""
        self._stop.set()

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._tick_realtime()

    def _tick_realtime(self) -> None:
        dt = self.settings.physics_step_s
        now = time.monotonic()
        if self._next_tick_wall_s is None or now - self._next_tick_wall_s > 0.25:
            # First tick, or starved for a quarter second (a loaded machine): resync rather
            # than run a burst of steps that would flood the link.
            self._next_tick_wall_s = now
        deadline = self._next_tick_wall_s + dt
        while True:
            remaining = deadline - time.monotonic()
            self._serve_input(max(0.0, remaining))
            if remaining <= 0.0 or self._stop.is_set():
                break
        with self._lock:
            self._step()
        self._next_tick_wall_s = deadline

    def _serve_input(self, timeout_s: float) -> None:
        if not self.transport.is_open:
            now = time.monotonic()
            if now >= self._next_open_wall_s:
                self._next_open_wall_s = now + 0.5
                with contextlib.suppress(OSError):
                    self.transport.open()
            if not self.transport.is_open:
                time.sleep(min(timeout_s, 0.05))
                return
        try:
            data = self.transport.read(timeout_s)
        except TransportLost as e:
            log.warning("stub transport lost: %s", e)
            return
        if data:
            with self._lock:
                for msg in self.codec.decode(data):
                    self._handle(msg)

    # --- output ------------------------------------------------------------------------

    def _send(self, msg: Message, codec: Codec | None = None) -> None:
        if not self.transport.is_open:
            return
        try:
            ok = self.transport.write((codec or self.codec).encode(msg))
        except TransportLost as e:
            log.warning("stub transport lost: %s", e)
            return
        if ok:
            self.counters.frames_sent += 1
        else:
            self.counters.writes_dropped += 1

    def _ack(self, command: int, result: int, requester: Message) -> None:
        self._send(
            mavlink2.MAVLink_command_ack_message(
                command, result, 0, 0, requester.get_srcSystem(), requester.get_srcComponent()
            )
        )

    # --- physics and publishing ------------------------------------------------------------

    def _step(self) -> None:
        dt = self.settings.physics_step_s
        self._time_s += dt
        if int(self._params["AIS_TYPE"]) != 0:
            self.ais.update(self._world_time_s, self._time_s, self._params["AIS_TIME_OUT"])
        outputs = self.vehicle.update(self._time_s, dt, self._control, self.settings.rc_receiver)
        self._set_outputs(outputs)
        self._fence_check()
        self.counters.override_timeouts = self.vehicle.override_expiries
        events = self.vehicle.failsafe.events
        for _, text in events[self._failsafe_events_seen :]:
            log.warning("stub: %s", text)
            if text == "GCS Failsafe":
                self.counters.gcs_failsafes += 1
        self._failsafe_events_seen = len(events)
        profile = self.world.profile
        # An ESC without pulses (0 us) stops its motor; otherwise the profile's PWM -> thrust.
        thrust = np.array(
            [
                profile.curve.thrust_n(profile.pwm.command(u)) if u > 0 else 0.0
                for u in self._servo_us
            ]
        )
        self._motor_thrust_n = thrust
        if not self._held:
            self.plant.step(thrust, dt)
            self._world_time_s += dt
        self._publish_due()
        self._sense()
        self._mission_upload_watch()

    def _sense(self) -> None:
        """The perception computer's scan when due, from its component: OBSTACLE_DISTANCE_3D or,
        in scan mode, one OBSTACLE_DISTANCE (the model's ``message``)."""
        sensor = self.perception
        if sensor is None or self._held or not sensor.due(self._world_time_s):
            return
        t = self._world_time_s
        x = self.plant.state
        seen = [SeenObject(*o.position_at(t), o.radius_m) for o in self.world.obstacles]
        sensed = sensor.scan(t, (float(x[0]), float(x[1])), float(x[2]), seen)
        for msg in scan_messages(sensed, self._time_boot_ms(), sensor.model):
            self._send(msg, self._perception_codec)

    def _set_outputs(self, outputs: dict[int, int]) -> None:
        self._outputs = outputs
        port, starboard = self.settings.thruster_outputs
        self._servo_us = np.array([outputs.get(port, 0), outputs.get(starboard, 0)], dtype=int)

    def reset_message_intervals(self) -> None:
        """What a reboot does to the streams: every message back to its stream's SRn_* rate
        (SET_MESSAGE_INTERVAL is not stored: GCS_MAVLINK keeps it in RAM)."""
        with self._lock:
            self._reset_intervals()

    def _reset_intervals(self) -> None:
        self._intervals_s.clear()
        self._next_due_s.clear()
        rates = {msg_id: self._default_rate_hz(msg_id) for msg_id in MESSAGE_STREAMS}
        rates.update(self.settings.message_rates_hz)
        for msg_id, rate_hz in rates.items():
            self._set_interval(msg_id, 1.0 / rate_hz if rate_hz > 0.0 else 0.0)

    def message_interval_s(self, msg_id: int) -> float | None:
        """The interval a message is sent at now (None: not sent)."""
        with self._lock:
            return self._intervals_s.get(msg_id)

    def _default_rate_hz(self, msg_id: int) -> float:
        """The rate a message has before (or after ``SET_MESSAGE_INTERVAL 0``) anyone asks:
        its stream's SRn_* parameter (read at boot, as Rover: @RebootRequired)."""
        stream = MESSAGE_STREAMS.get(msg_id)
        if stream is None:
            return float(_UNSTREAMED_RATES_HZ.get(msg_id, 0.0))
        return float(self._params.get(self._stream_prefix + stream, 0.0))

    def _set_interval(self, msg_id: int, interval_s: float) -> None:
        if interval_s <= 0.0:
            self._intervals_s.pop(msg_id, None)
            self._next_due_s.pop(msg_id, None)
            return
        self._intervals_s[msg_id] = max(interval_s, self.settings.physics_step_s)
        self._next_due_s[msg_id] = self._time_s

    def _publish_due(self) -> None:
        for msg_id, interval_s in list(self._intervals_s.items()):
            due = self._next_due_s.get(msg_id, self._time_s)
            if self._time_s + 1e-9 >= due:
                self._next_due_s[msg_id] = max(due + interval_s, self._time_s)
                for msg in self._build(msg_id):
                    self._send(msg)

    def messages_for(self, msg_id: int) -> list[Message]:
        """The message(s) the stub would send for ``msg_id`` now (empty if it has none)."""
        with self._lock:
            return self._build(msg_id)

    def _build(self, msg_id: int) -> list[Message]:
        """The message(s) for an id, from the current truth plus fresh noise."""
        builders: dict[int, Callable[[], list[Message]]] = {
            _MSG.MAVLINK_MSG_ID_HEARTBEAT: lambda: [self._heartbeat()],
            _MSG.MAVLINK_MSG_ID_SYS_STATUS: lambda: [self._sys_status()],
            _MSG.MAVLINK_MSG_ID_ATTITUDE: lambda: [self._attitude()],
            _MSG.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: lambda: [self._global_position()],
            _MSG.MAVLINK_MSG_ID_LOCAL_POSITION_NED: lambda: [self._local_position()],
            _MSG.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: lambda: [self._servo_output()],
            _MSG.MAVLINK_MSG_ID_AIS_VESSEL: self._ais_vessel,
            _MSG.MAVLINK_MSG_ID_AUTOPILOT_VERSION: lambda: [self._autopilot_version()],
            _MSG.MAVLINK_MSG_ID_GPS_RAW_INT: lambda: [self._gps_raw_int()],
            _MSG.MAVLINK_MSG_ID_VFR_HUD: lambda: [self._vfr_hud()],
            _MSG.MAVLINK_MSG_ID_HOME_POSITION: lambda: [self._home_position()],
            _MSG.MAVLINK_MSG_ID_MISSION_CURRENT: lambda: [self._own_mission_current()],
            _MSG.MAVLINK_MSG_ID_FENCE_STATUS: self._fence_status,
        }
        builder = builders.get(msg_id)
        return builder() if builder is not None else []

    def _time_boot_ms(self) -> int:
        return int(self._time_s * 1000.0) & 0xFFFFFFFF

    def _heartbeat(self) -> Message:
        base = _MSG.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | _MSG.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self._mode == RoverMode.GUIDED:
            base |= _MSG.MAV_MODE_FLAG_GUIDED_ENABLED
        if self._mode == RoverMode.AUTO:
            base |= _MSG.MAV_MODE_FLAG_AUTO_ENABLED | _MSG.MAV_MODE_FLAG_GUIDED_ENABLED
        if self._armed:
            base |= _MSG.MAV_MODE_FLAG_SAFETY_ARMED
        # GCS_Rover::vehicle_system_status
        if self.vehicle.failsafe.triggered:
            status = _MSG.MAV_STATE_CRITICAL
        elif self._mode == RoverMode.HOLD or not self._armed:
            status = _MSG.MAV_STATE_STANDBY
        else:
            status = _MSG.MAV_STATE_ACTIVE
        boat = int(self._params["FRAME_CLASS"]) == 2  # GCS_Rover::frame_type
        return _MSG.MAVLink_heartbeat_message(
            _MSG.MAV_TYPE_SURFACE_BOAT if boat else _MSG.MAV_TYPE_GROUND_ROVER,
            _MSG.MAV_AUTOPILOT_ARDUPILOTMEGA,
            base,
            int(self._mode),
            status,
            3,
        )

    def _sys_status(self) -> Message:
        sensors = (
            _MSG.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | _MSG.MAV_SYS_STATUS_SENSOR_3D_MAG
            | _MSG.MAV_SYS_STATUS_SENSOR_GPS
            | _MSG.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        )
        # ArduPilot reports the geofence as healthy while it is not breached, present or not
        # (AC_Fence::sys_status_failed).
        health = sensors | (0 if self.fence.breaches else _MSG.MAV_SYS_STATUS_GEOFENCE)
        return _MSG.MAVLink_sys_status_message(
            sensors, sensors, health, 100, 12600, -1, -1, 0, 0, 0, 0, 0, 0
        )

    def _noisy_pose(self) -> tuple[float, float, float]:
        w = self.world
        x, y, yaw = self.plant.state[:3]
        nx, ny = self._rng.normal(0.0, w.gps_position_std_m, 2) if w.gps_position_std_m else (0, 0)
        nyaw = self._rng.normal(0.0, w.compass_std_rad) if w.compass_std_rad else 0.0
        return float(x + nx), float(y + ny), float(yaw + nyaw)

    def _noisy_ground_velocity_enu(self) -> np.ndarray:
        _, _, yaw, u, v, _ = self.plant.state
        vel = ground_velocity_from_body(u, v, yaw, self.plant.current_enu_m_s)
        if self.world.gps_velocity_std_m_s:
            vel = vel + self._rng.normal(0.0, self.world.gps_velocity_std_m_s, 2)
        return vel

    def _attitude(self) -> Message:
        _, _, yaw_enu = self._noisy_pose()
        r = float(self.plant.state[5])
        if self.world.gyro_std_rad_s:
            r += float(self._rng.normal(0.0, self.world.gyro_std_rad_s))
        # FLU yaw rate r (up) is FRD yawspeed with the sign flipped (z down).
        return _MSG.MAVLink_attitude_message(
            self._time_boot_ms(), 0.0, 0.0, yaw_enu_to_ned_rad(yaw_enu), 0.0, 0.0, -r
        )

    def _global_position(self) -> Message:
        x, y, yaw_enu = self._noisy_pose()
        lat, lon, alt = enu_to_geodetic(x, y, 0.0, self.world.origin)
        ve, vn = self._noisy_ground_velocity_enu()
        hdg_cdeg = int(round(math.degrees(yaw_enu_to_ned_rad(yaw_enu)) * 100.0)) % 36000
        return _MSG.MAVLink_global_position_int_message(
            self._time_boot_ms(),
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round(alt * 1000.0)),
            0,
            _cm_s(vn),
            _cm_s(ve),
            0,
            hdg_cdeg,
        )

    def _local_position(self) -> Message:
        x, y, _ = self._noisy_pose()
        ve, vn = self._noisy_ground_velocity_enu()
        # NED about the world origin (the stub's EKF origin): x north, y east, z down.
        return _MSG.MAVLink_local_position_ned_message(
            self._time_boot_ms(), y, x, 0.0, float(vn), float(ve), 0.0
        )

    def _here(self) -> tuple[float, float, float]:
        """The boat's true position (lat, lon deg; alt m)."""
        x, y = float(self.plant.state[0]), float(self.plant.state[1])
        return enu_to_geodetic(x, y, 0.0, self.world.origin)

    def _gps_raw_int(self) -> Message:
        # AP_GPS::send_mavlink_gps_raw: fix type 3 (3D), cog in cdeg, vel in cm/s.
        x, y, _ = self._noisy_pose()
        lat, lon, alt = enu_to_geodetic(x, y, 0.0, self.world.origin)
        ve, vn = self._noisy_ground_velocity_enu()
        speed = math.hypot(ve, vn)
        cog = int(round(math.degrees(math.atan2(ve, vn)) * 100.0)) % 36000 if speed > 0.2 else 0
        return _MSG.MAVLink_gps_raw_int_message(
            int(self._time_s * 1e6),
            _MSG.GPS_FIX_TYPE_3D_FIX,
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round(alt * 1000.0)),
            80,
            120,
            int(min(65534, round(speed * 100.0))),
            cog,
            14,
        )

    def _vfr_hud(self) -> Message:
        # GCS_MAVLINK::send_vfr_hud (Rover: airspeed = groundspeed, throttle in %).
        ve, vn = self._noisy_ground_velocity_enu()
        speed = float(math.hypot(ve, vn))
        _, _, yaw_enu = self._noisy_pose()
        heading = int(round(math.degrees(yaw_enu_to_ned_rad(yaw_enu)))) % 360
        pwm = self.world.profile.pwm  # throttle %: the mean ESC command (0 us: no pulses)
        cmds = [pwm.command(us) if us > 0 else 0.0 for us in self._servo_us]
        # GCS_MAVLINK::send_vfr_hud sends abs(vfr_hud_throttle()): uint16, 0..100
        throttle = min(100, abs(int(round(50.0 * (cmds[0] + cmds[1])))))
        return _MSG.MAVLink_vfr_hud_message(speed, speed, heading, throttle, 0.0, 0.0)

    def _home_position(self) -> Message:
        # GCS_MAVLINK::send_home_position: lat/lon degE7, alt mm, local NED of home about the
        # EKF origin (the world origin here), q = (1, 0, 0, 0), approach vector 0.
        lat, lon, alt = self._home
        e, n, u = geodetic_to_enu_m(lat, lon, alt, self.world.origin)
        return _MSG.MAVLink_home_position_message(
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round(alt * 1000.0)),
            float(n),
            float(e),
            float(-u),
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int(self._time_s * 1e6),
        )

    def _own_mission_current(self) -> Message:
        """GCS_MAVLINK::send_mission_current (GCS_Common.cpp): the current command, the count
        less home, ``mission_state`` (GCS_MAVLINK::mission_state: NO_MISSION unless
        AP_Mission::present(); RUNNING in AUTO is ACTIVE, else STOPPED is NOT_STARTED; the
        stub never completes a mission: it does not navigate) and ``mission_mode`` (1 in a
        mode that needs the mission: AUTO)."""
        total = max(0, len(self._mission) - 1)
        if len(self._mission) <= 1:
            state = _MSG.MISSION_STATE_NO_MISSION
        elif self._mode == RoverMode.AUTO:
            state = _MSG.MISSION_STATE_ACTIVE
        else:
            state = _MSG.MISSION_STATE_NOT_STARTED
        mission_mode = 1 if self._mode == RoverMode.AUTO else 0
        return _MSG.MAVLink_mission_current_message(
            self._mission_current, total, int(state), mission_mode
        )

    def _servo_output(self) -> Message:
        servos = [int(self._outputs.get(n, 0)) for n in range(1, 17)]
        return _MSG.MAVLink_servo_output_raw_message(
            int(self._time_s * 1e6) & 0xFFFFFFFF, 0, *servos
        )

    def _ais_vessel(self) -> list[Message]:
        """AP_AIS::send: one vessel per call, only with AIS_TYPE set."""
        if int(self._params["AIS_TYPE"]) == 0:
            return []
        msg = self.ais.send(self._time_s)
        return [msg] if msg is not None else []

    def _autopilot_version(self) -> Message:
        # GCS_MAVLINK::capabilities + Rover's (GCS_MAVLink_Rover.cpp), as far as the stub
        # implements them: MISSION_INT (MAVSDK refuses missions without it), COMMAND_INT,
        # PARAM_FLOAT, MAVLINK2. Not claimed: MISSION_FLOAT (no legacy MISSION_ITEM
        # upload), FTP, fence/rally, SET_POSITION_TARGET_*, COMPASS_CALIBRATION.
        caps = (
            _MSG.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | _MSG.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | _MSG.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | _MSG.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | _MSG.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
            | _MSG.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
            | _MSG.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
        )
        return _MSG.MAVLink_autopilot_version_message(
            caps, _FIRMWARE_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.system_id
        )

    # --- input -------------------------------------------------------------------------

    def _accept_packet(self, msg: Message) -> bool:
        """GCS_MAVLINK::accept_packet (GCS_Common.cpp): our own system's components, RADIO /
        RADIO_STATUS and the GCS id always; anyone else only without SYSID_ENFORCE (4.5,
        4.6) / MAV_OPTIONS bit 0 (4.7). Both default off: by default Rover obeys a disarm
        or a mode change from any system (RC_CHANNELS_OVERRIDE has its own GCS-id check)."""
        src = msg.get_srcSystem()
        if src == self.system_id or msg.get_msgId() in (
            _MSG.MAVLINK_MSG_ID_RADIO,
            _MSG.MAVLINK_MSG_ID_RADIO_STATUS,
        ):
            return True
        gcs = int(self._params[self._gcs_sysid_name])
        gcs_hi = int(self._params.get("MAV_GCS_SYSID_HI", 0))
        if src == gcs or gcs <= src <= gcs_hi:
            return True
        if "MAV_OPTIONS" in self._params:
            return not int(self._params["MAV_OPTIONS"]) & 1
        return int(self._params.get("SYSID_ENFORCE", 0)) == 0

    def _for_us(self, target_system: int) -> bool:
        return target_system in (0, self.system_id)

    def _handle(self, msg: Message) -> None:
        msg_type = msg.get_type()
        if msg_type == "BAD_DATA":
            self.counters.bad_frames += 1
            if "signature" in str(getattr(msg, "reason", "")).lower():
                self.counters.unsigned_rejected += 1
            return
        self.counters.frames_received += 1
        if not self._accept_packet(msg):
            self.counters.foreign_refused += 1
            return
        handler = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "RC_CHANNELS_OVERRIDE": self._on_rc_override,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
            "MISSION_REQUEST_LIST": self._on_mission_request_list,
            "MISSION_COUNT": self._on_mission_count,
            "MISSION_ITEM_INT": self._on_mission_item_int,
            "MISSION_ITEM": self._on_mission_item_int,
            "MISSION_SET_CURRENT": self._on_mission_set_current,
            "MISSION_REQUEST_INT": self._on_mission_request,
            "MISSION_REQUEST": self._on_mission_request,
            "MISSION_CLEAR_ALL": self._on_mission_clear_all,
            "MISSION_CURRENT": self._on_mission_progress,
            "MISSION_ITEM_REACHED": self._on_mission_progress,
        }.get(msg_type)
        if handler is not None:
            handler(msg)

    def _on_heartbeat(self, msg: Message) -> None:
        # GCS_MAVLINK::handle_heartbeat: a heartbeat from the GCS id is GCS contact.
        if msg.get_srcSystem() == int(self._params[self._gcs_sysid_name]):
            self.vehicle.gcs_seen(self._time_s)

    def _on_command_long(self, msg: Message) -> None:
        if not self._for_us(msg.target_system):
            return
        params = (
            msg.param1,
            msg.param2,
            msg.param3,
            msg.param4,
            msg.param5,
            msg.param6,
            msg.param7,
        )
        self._ack(msg.command, self._command_result(msg.command, params, msg), msg)

    def _on_command_int(self, msg: Message) -> None:
        if not self._for_us(msg.target_system):
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._ack(msg.command, self._command_result(msg.command, params, msg), msg)

    def _command_result(self, command: int, p: tuple[float, ...], msg: Message) -> int:
        self.counters.commands += 1
        if command == _MSG.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm(p[0] >= 0.5, int(p[1]) == _FORCE_ARM_MAGIC)
        if command == _MSG.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & _MSG.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return int(_MSG.MAV_RESULT_DENIED)
            return self._set_mode(int(p[1]))
        if command == _MSG.MAV_CMD_SET_MESSAGE_INTERVAL:
            # GCS_MAVLINK::set_message_interval: unknown id or interval < -1 DENIED (since
            # 4.6.2), -1 stops, 0 back to the default, < 1 ms is 1 ms, > 60 s is 60 s.
            msg_id, interval_us = int(p[0]), p[1]
            if p[2] != 0 or msg_id not in MESSAGE_STREAMS or interval_us < -1:
                return int(_MSG.MAV_RESULT_DENIED)
            if interval_us == 0:
                rate_hz = self._default_rate_hz(msg_id)
                self._set_interval(msg_id, 1.0 / rate_hz if rate_hz > 0 else 0.0)
            elif interval_us == -1:
                self._set_interval(msg_id, 0.0)
            else:
                self._set_interval(msg_id, min(60.0, max(0.001, interval_us * 1e-6)))
            return int(_MSG.MAV_RESULT_ACCEPTED)
        if command == _MSG.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = int(p[0])
            interval = self._intervals_s.get(msg_id)
            self._send(
                _MSG.MAVLink_message_interval_message(
                    msg_id, int(round(interval * 1e6)) if interval else -1
                )
            )
            return int(_MSG.MAV_RESULT_ACCEPTED)
        if command == _MSG.MAV_CMD_GET_HOME_POSITION:
            self._send(self._home_position())
            return int(_MSG.MAV_RESULT_ACCEPTED)
        if command == _MSG.MAV_CMD_DO_SET_HOME:
            # GCS_MAVLINK::handle_command_do_set_home: param1 1 = here, else lat/lon/alt
            # (param5-7; COMMAND_INT: degE7); lat = lon = 0 is refused.
            if p[0] == 1:
                self._home = self._here()
            else:
                lat, lon = p[4], p[5]
                if msg.get_type() == "COMMAND_INT":
                    lat, lon = lat * 1e-7, lon * 1e-7
                if (lat == 0 and lon == 0) or not (-90 <= lat <= 90 and -180 <= lon <= 180):
                    return int(_MSG.MAV_RESULT_FAILED)
                self._home = (float(lat), float(lon), float(p[6]))
            self._send(self._home_position())
            return int(_MSG.MAV_RESULT_ACCEPTED)
        if command == _MSG.MAV_CMD_DO_CHANGE_SPEED:
            # GCS_MAVLINK_Rover::handle_command_int_packet: climb/descent speed types DENIED;
            # then Mode::set_desired_speed, which only the navigating modes accept: FAILED.
            if int(p[0]) not in (_MSG.SPEED_TYPE_AIRSPEED, _MSG.SPEED_TYPE_GROUNDSPEED):
                return int(_MSG.MAV_RESULT_DENIED)
            if self._mode not in _SPEED_MODES:
                return int(_MSG.MAV_RESULT_FAILED)
            self._desired_speed_m_s = float(p[1])
            return int(_MSG.MAV_RESULT_ACCEPTED)
        if command == _MSG.MAV_CMD_MISSION_START:
            # GCS_MAVLINK_Rover: first/last item (param1/2) not supported: DENIED; then
            # set_mode(AUTO), FAILED if that is refused (no mission).
            if p[0] != 0 or p[1] != 0:
                return int(_MSG.MAV_RESULT_DENIED)
            if self._set_mode(int(RoverMode.AUTO)) != int(_MSG.MAV_RESULT_ACCEPTED):
                return int(_MSG.MAV_RESULT_FAILED)
            return int(_MSG.MAV_RESULT_ACCEPTED)
        if command == _MSG.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            if self._set_mode(int(RoverMode.RTL)) != int(_MSG.MAV_RESULT_ACCEPTED):
                return int(_MSG.MAV_RESULT_FAILED)
            return int(_MSG.MAV_RESULT_ACCEPTED)
        if command == _MSG.MAV_CMD_DO_SET_MISSION_CURRENT:
            if not self._set_mission_current(int(p[0])):
                return int(_MSG.MAV_RESULT_FAILED)
            return int(_MSG.MAV_RESULT_ACCEPTED)
        if command in (_MSG.MAV_CMD_REQUEST_MESSAGE, _MSG.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msg_id = (
                int(p[0])
                if command == _MSG.MAV_CMD_REQUEST_MESSAGE
                else _MSG.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            )
            out = self._build(msg_id)
            if not out:
                return int(_MSG.MAV_RESULT_DENIED)
            for m in out:
                self._send(m)
            return int(_MSG.MAV_RESULT_ACCEPTED)
        self.counters.commands_unsupported += 1
        log.debug("stub: unsupported command %d from %d", command, msg.get_srcSystem())
        return int(_MSG.MAV_RESULT_UNSUPPORTED)

    def _arm(self, arm: bool, force: bool) -> int:
        """GCS_MAVLINK::handle_command_component_arm_disarm: FAILED when AP_Arming refuses;
        the force magic (21196) skips the checks. Each pre-arm failure is a STATUSTEXT
        "PreArm: ..." (MAV_SEVERITY_CRITICAL, AP_Arming::check_failed)."""
        if arm and not self._armed and not force:
            overridden = {
                i + 1
                for i in range(len(self.vehicle.rc))
                if self.vehicle.has_override(i, self._time_s)
            }
            failures = prearm_failures(
                self._params,
                self._mode in _ARMABLE_MODES,
                self.vehicle.radio_failsafe_flag,
                overridden,
            )
            if failures:
                for text in failures:
                    log.info("stub: PreArm: %s", text)
                    self._statustext(int(_MSG.MAV_SEVERITY_CRITICAL), f"PreArm: {text}")
                return int(_MSG.MAV_RESULT_FAILED)
        if arm != self._armed:
            log.info("stub: %s", "armed" if arm else "disarmed")
            if arm:  # AP_Arming_Rover::arm: home to the current location
                self._home = self._here()
        self._armed = arm
        return int(_MSG.MAV_RESULT_ACCEPTED)

    def _set_mode(self, custom_mode: int) -> int:
        try:
            mode = RoverMode(custom_mode)
        except ValueError:
            return int(_MSG.MAV_RESULT_FAILED)
        if mode == RoverMode.INITIALISING:
            return int(_MSG.MAV_RESULT_FAILED)
        if mode == RoverMode.AUTO and mode != self._mode and len(self._mission) <= 1:
            # ModeAuto::_enter: "No Mission. Can't set AUTO." unless AP_Mission::present()
            # (more than one command: item 0 is home).
            log.info("stub: No Mission. Can't set AUTO.")
            return int(_MSG.MAV_RESULT_FAILED)
        if mode != self._mode:
            log.info("stub: mode %s", mode.name)
        self._mode = mode
        return int(_MSG.MAV_RESULT_ACCEPTED)

    def _on_set_mode(self, msg: Message) -> None:
        if not self._for_us(msg.target_system):
            return
        if msg.base_mode & _MSG.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = self._set_mode(int(msg.custom_mode))
        else:
            result = int(_MSG.MAV_RESULT_DENIED)
        self._ack(_MSG.MAVLINK_MSG_ID_SET_MODE, result, msg)

    def _param_value(self, name: str, index: int | None = None) -> Message:
        """PARAM_VALUE for ``name``; ``index`` None is its place in the list (a list download
        or a read by index), else the index to send: GCS_MAVLINK::send_parameter_value and a
        read by name answer -1, i.e. 65535 on the wire (GCS_Param.cpp)."""
        names = list(self._params)
        return _MSG.MAVLink_param_value_message(
            name.encode("ascii"),
            self._params[name],
            self._specs[name].param_type,
            len(names),
            names.index(name) if index is None else index,
        )

    def _on_param_request_list(self, msg: Message) -> None:
        if self._for_us(msg.target_system):
            for name in self._params:
                self._send(self._param_value(name))

    def _on_param_request_read(self, msg: Message) -> None:
        if not self._for_us(msg.target_system):
            return
        names = list(self._params)
        if msg.param_index >= 0:
            if msg.param_index < len(names):
                self._send(self._param_value(names[msg.param_index]))
        elif msg.param_id in self._params:
            self._send(self._param_value(msg.param_id, _PARAM_INDEX_NONE))

    def _on_param_set(self, msg: Message) -> None:
        name = msg.param_id
        if not self._for_us(msg.target_system) or name not in self._params:
            return  # ArduPilot does not answer for unknown parameters
        value = float(msg.param_value)
        if not math.isfinite(value):
            return  # GCS_MAVLINK::handle_param_set ignores NaN / Inf
        value = coerce(value, self._specs[name])
        self._params[name] = value
        self._stored_params[name] = value
        self._save_storage()
        # AP_Param::save notifies every active link (GCS::send_parameter_value, index -1).
        self._send(self._param_value(name, _PARAM_INDEX_NONE))

    def _save_storage(self) -> None:
        if self.settings.storage_file is None:
            return
        write_storage(
            self.settings.storage_file,
            {
                "params": self._stored_params,
                "mission": [dataclasses.asdict(m) for m in self._mission],
                "items": {
                    str(t): [dataclasses.asdict(m) for m in items]
                    for t, items in self._other_items.items()
                },
            },
        )

    def _on_rc_override(self, msg: Message) -> None:
        """GCS_MAVLINK::handle_rc_channels_override: only from the GCS id; channels 1-8:
        65535 ignore, 0 release; 9-16: 0 and 65535 ignore, 65534 release; 17-18 unused. An
        accepted override is GCS contact."""
        if msg.get_srcSystem() != int(self._params[self._gcs_sysid_name]):
            self.counters.overrides_wrong_sysid += 1
            return
        if msg.target_system != self.system_id:
            self.counters.overrides_wrong_target += 1
            return
        if self._params["RC_OVERRIDE_TIME"] == 0.0:
            self.counters.overrides_disabled += 1
        self.counters.overrides_accepted += 1
        for i in range(16):
            value = int(getattr(msg, f"chan{i + 1}_raw"))
            if i < 8:
                if value == 65535:
                    continue
            else:
                if value in (0, 65535):
                    continue
                if value == 65534:
                    value = 0
            self.vehicle.set_override(i, value, self._time_s)
        self.vehicle.gcs_seen(self._time_s)

    def _on_request_data_stream(self, msg: Message) -> None:
        if not self._for_us(msg.target_system):
            return
        all_streams = msg.req_stream_id == _MSG.MAV_DATA_STREAM_ALL
        streams = list(_DATA_STREAMS) if all_streams else [msg.req_stream_id]
        ids = [i for stream in streams for i in _DATA_STREAMS.get(stream, ())]
        if all_streams:
            ids += _ADSB_STREAM
        on = msg.start_stop and msg.req_message_rate > 0
        for msg_id in ids:
            self._set_interval(msg_id, 1.0 / msg.req_message_rate if on else 0.0)

    def _items(self, mission_type: int) -> list[MissionItem]:
        if mission_type == MISSION_TYPE_MISSION:
            return self._mission
        return self._other_items.get(mission_type, [])

    def _store(self, mission_type: int, items: list[MissionItem]) -> None:
        if mission_type == MISSION_TYPE_MISSION:
            self._mission = items
            self._mission_current = 0
            self._mission_version += 1
        else:
            self._other_items[mission_type] = items
            if mission_type == MISSION_TYPE_FENCE:
                self.fence.load(self._stored_fence())
        self._save_storage()

    def _on_mission_set_current(self, msg: Message) -> None:
        # GCS_MAVLINK::handle_mission_set_current: AP_Mission::set_current_cmd, then
        # MISSION_CURRENT (no MISSION_ACK).
        if self._for_us(msg.target_system) and self._set_mission_current(int(msg.seq)):
            self._send(self._own_mission_current())

    def _set_mission_current(self, seq: int) -> bool:
        # AP_Mission::set_current_cmd: refused beyond the last command or with home alone;
        # 0 (home) restarts the mission at its first real command, 1.
        if not 0 <= seq < len(self._mission) or len(self._mission) == 1:
            return False
        self._mission_current = max(seq, 1)
        return True

    def home_item(self) -> MissionItem:
        """What a download gets as item 0 now (home)."""
        with self._lock:
            return self._home_item()

    def _home_item(self) -> MissionItem:
        """Item 0 as AP_Mission::read_cmd_from_storage answers it: always home (whatever
        was uploaded there), MAV_CMD_NAV_WAYPOINT at home's absolute altitude
        (mission_cmd_to_mavlink_int: MAV_FRAME_GLOBAL, z in metres)."""
        lat, lon, alt = self._home
        return MissionItem(
            0,
            MAV_CMD_NAV_WAYPOINT,
            frame=int(_MSG.MAV_FRAME_GLOBAL),
            x=round(lat * 1e7),
            y=round(lon * 1e7),
            z=round(alt * 100.0) / 100.0,  # Location.alt: integer centimetres
        )

    def on_item_types(self) -> dict[int, list[MissionItem]]:
        """Fence (1) and rally (2) items as uploaded (for tests)."""
        with self._lock:
            return {k: list(v) for k, v in self._other_items.items()}

    def _on_mission_request_list(self, msg: Message) -> None:
        if self._for_us(msg.target_system):
            count = len(self._items(msg.mission_type)) if msg.mission_type in _ITEM_TYPES else 0
            self._send(
                _MSG.MAVLink_mission_count_message(
                    msg.get_srcSystem(), msg.get_srcComponent(), count, msg.mission_type
                )
            )

    def _mission_ack(self, target: tuple[int, int], result: int, mission_type: int) -> None:
        self._send(_MSG.MAVLink_mission_ack_message(target[0], target[1], result, mission_type))

    def _request_item(self, up: _MissionUpload) -> None:
        up.requested_s = self._time_s
        self._send(
            _MSG.MAVLink_mission_request_int_message(
                up.requester[0], up.requester[1], len(up.items), up.mission_type
            )
        )

    def _on_mission_count(self, msg: Message) -> None:
        if not self._for_us(msg.target_system):
            return
        requester = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.mission_type not in _ITEM_TYPES:
            self._mission_ack(requester, int(_MSG.MAV_MISSION_UNSUPPORTED), msg.mission_type)
            return
        if msg.count == 0:
            self._upload = None
            self._store(int(msg.mission_type), [])
            self._mission_ack(requester, int(_MSG.MAV_MISSION_ACCEPTED), msg.mission_type)
            return
        # a new count restarts
        self._upload = _MissionUpload(int(msg.count), requester, int(msg.mission_type))
        self._request_item(self._upload)

    def _on_mission_item_int(self, msg: Message) -> None:
        up = self._upload
        if up is None or not self._for_us(msg.target_system):
            return
        if (msg.get_srcSystem(), msg.get_srcComponent()) != up.requester:
            return
        if msg.seq != len(up.items) or int(msg.mission_type) != up.mission_type:
            return  # a duplicate or out of order: the re-request asks again
        if msg.get_type() == "MISSION_ITEM":
            # Legacy float item (MissionItemProtocol::handle_mission_item: converted to INT;
            # lat/lon as degrees in x/y for the global frames).
            item = MissionItem.from_message(msg)
            if item.frame in _GLOBAL_FRAMES:
                item = dataclasses.replace(
                    item, x=int(round(float(msg.x) * 1e7)), y=int(round(float(msg.y) * 1e7))
                )
        else:
            item = MissionItem.from_message(msg)
        up.items.append(item)
        up.rerequests = 0
        if len(up.items) < up.count:
            self._request_item(up)
            return
        self._upload = None
        if up.mission_type == MISSION_TYPE_FENCE:
            # MissionItemProtocol_Fence::complete -> AC_PolyFence_loader::write_fence, which
            # validates first and answers MAV_MISSION_ERROR, the stored fence unchanged.
            try:
                fence_from_items(up.items)
            except FenceError as e:
                log.warning("stub: fence refused: %s", e)
                self._statustext(int(_MSG.MAV_SEVERITY_WARNING), "Fence validation failed")
                self._mission_ack(up.requester, int(_MSG.MAV_MISSION_ERROR), up.mission_type)
                return
        self._store(up.mission_type, up.items)
        log.info("stub: %d items of type %d stored", up.count, up.mission_type)
        self._mission_ack(up.requester, int(_MSG.MAV_MISSION_ACCEPTED), up.mission_type)

    def _stored_fence(self) -> Fence | None:
        try:
            return fence_from_items(self._other_items.get(MISSION_TYPE_FENCE, []))
        except FenceError as e:  # a storage file written by hand
            log.warning("stub: stored fence not used: %s", e)
            return None

    def _fence_check(self) -> None:
        """Rover::fence_check at 10 Hz (sitl/fence.py): FENCE_STATUS and a STATUSTEXT at a
        new breach, the FENCE_ACTION mode change while armed."""
        if not self._params.get("FENCE_ENABLE", 0):
            self.fence.breaches = 0  # AC_Fence::enable(false) clears the breaches
            return
        if not self.fence.due(self._time_s):
            return  # the geodesy below only at the 10 Hz checks
        x, y = float(self.plant.state[0]), float(self.plant.state[1])
        home_lat, home_lon, _ = self._home
        hx, hy, _ = geodetic_to_enu_m(home_lat, home_lon, 0.0, self.world.origin)
        control = self._control
        send, text = self.fence.update(
            self._time_s, (x, y), (hx, hy), self._params, self._armed, control.set_mode,
            control.disarm,
        )  # fmt: skip
        if text is not None:
            log.warning("stub: %s", text)
            self._statustext(int(_MSG.MAV_SEVERITY_NOTICE), text)
        if send:
            for msg in self._fence_status():
                self._send(msg)

    def _fence_status(self) -> list[Message]:
        # GCS_MAVLINK::send_fence_status: nothing while the fence is disabled.
        f = self.fence
        if not self._params.get("FENCE_ENABLE", 0):
            return []
        breach_type = _MSG.FENCE_BREACH_BOUNDARY if f.breaches else _MSG.FENCE_BREACH_NONE
        return [
            _MSG.MAVLink_fence_status_message(
                1 if f.breaches else 0,
                f.breach_count,
                breach_type,
                int(f.breach_time_s * 1000.0) & 0xFFFFFFFF,
                _MSG.FENCE_MITIGATE_NONE,
            )
        ]

    def _statustext(self, severity: int, text: str) -> None:
        self._send(_MSG.MAVLink_statustext_message(severity, text.encode()[:50]))

    def _mission_upload_watch(self) -> None:
        up = self._upload
        if up is None or self._time_s - up.requested_s < MISSION_REREQUEST_S:
            return
        if up.rerequests >= MISSION_REREQUESTS:
            log.warning("stub: mission upload abandoned at item %d", len(up.items))
            self._mission_ack(
                up.requester, int(_MSG.MAV_MISSION_OPERATION_CANCELLED), up.mission_type
            )
            self._upload = None
            return
        up.rerequests += 1
        self._request_item(up)

    def _on_mission_request(self, msg: Message) -> None:
        if not self._for_us(msg.target_system):
            return
        requester = (msg.get_srcSystem(), msg.get_srcComponent())
        items = self._items(msg.mission_type) if msg.mission_type in _ITEM_TYPES else []
        if msg.mission_type == MISSION_TYPE_MISSION:
            # MissionItemProtocol_Waypoints::get_item: item 0 (home) can always be read, even
            # with no mission; beyond the end: the real count ("to educate the GCS"), then
            # MAV_MISSION_ERROR.
            if msg.seq != 0 and msg.seq >= len(items):
                self._send(
                    _MSG.MAVLink_mission_count_message(
                        requester[0], requester[1], len(items), msg.mission_type
                    )
                )
                self._mission_ack(requester, int(_MSG.MAV_MISSION_ERROR), msg.mission_type)
                return
            item = self._home_item() if msg.seq == 0 else items[msg.seq]
        elif not 0 <= msg.seq < len(items):
            self._mission_ack(requester, int(_MSG.MAV_MISSION_INVALID_SEQUENCE), msg.mission_type)
            return
        else:
            item = items[msg.seq]
        if msg.get_type() == "MISSION_REQUEST":
            # MissionItemProtocol::handle_mission_request: a legacy request gets a float
            # MISSION_ITEM (degrees in x/y).
            scale = 1e-7 if item.frame in _GLOBAL_FRAMES else 1.0
            self._send(
                _MSG.MAVLink_mission_item_message(
                    requester[0], requester[1], item.seq, item.frame, item.command,
                    item.current, item.autocontinue, item.param1, item.param2, item.param3,
                    item.param4, item.x * scale, item.y * scale, item.z, msg.mission_type,
                )
            )  # fmt: skip
            return
        self._send(item.to_message(*requester, mission_type=msg.mission_type))

    def _on_mission_clear_all(self, msg: Message) -> None:
        if not self._for_us(msg.target_system):
            return
        requester = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.mission_type in _ITEM_TYPES:
            self._upload = None
            self._store(int(msg.mission_type), [])
        elif msg.mission_type == _MSG.MAV_MISSION_TYPE_ALL:
            self._upload = None
            for t in _ITEM_TYPES:
                self._store(t, [])
        self._mission_ack(requester, int(_MSG.MAV_MISSION_ACCEPTED), msg.mission_type)

    def _on_mission_progress(self, msg: Message) -> None:
        if msg.get_srcSystem() == self.system_id:
            return
        kind = "current" if msg.get_type() == "MISSION_CURRENT" else "reached"
        self._mission_reports.append(
            MissionReport(
                kind, int(msg.seq), self._time_s, msg.get_srcSystem(), self._mission_version
            )
        )
        if kind == "current":
            self._send(
                _MSG.MAVLink_mission_current_message(
                    msg.seq, msg.total, msg.mission_state, msg.mission_mode
                )
            )
        else:
            self._send(_MSG.MAVLink_mission_item_reached_message(msg.seq))


def _cm_s(velocity_m_s: float) -> int:
    return int(max(-32767, min(32767, round(velocity_m_s * 100.0))))
