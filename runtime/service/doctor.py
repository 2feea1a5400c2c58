"""``seadrone doctor``: is this machine, this config and this vehicle ready for ``seadrone run``?

Each check prints one line, ``PASS``/``WARN``/``FAIL``, what was found and what to do about
it; ``--json OUT`` writes the same as JSON. Exit code 0 when nothing failed (warnings are
allowed), 1 when a check failed, 2 on a bad config (file, key, reason)::

    serial device     the [link] device exists, is a tty, and this user may read and write it
                      (dialout hint); no other process has it open
    heartbeat         the vehicle's HEARTBEAT within --timeout; otherwise a hint from what the
                      line did carry (nothing, bytes without frames, unsigned or foreign frames)
    vehicle type      MAV_TYPE_SURFACE_BOAT or MAV_TYPE_GROUND_ROVER, autopilot ArduPilot
    <PARAMETER>       one line per vehicle parameter the runtime relies on (read only, never
                      set), from the vehicle check (firmware_bridge/mavlink/vehicle_check.py):
                      the thrust path (PILOT_STEER_TYPE, ThrottleLeft/Right on some
                      SERVOn_FUNCTION and those outputs' ranges, MOT_SLEWRATE, MOT_THR_*,
                      RC1/RC3 calibration against the profile's PWM map), the failsafes
                      (RC_OVERRIDE_TIME, FS_THR_ENABLE, FS_ACTION, FS_TIMEOUT, FS_GCS_*:
                      neutral within 1.5 s of the runtime dying, with or without a receiver)
                      and the GCS id (SYSID_MYGCS, 4.7: MAV_GCS_SYSID)
    AIS               AIS_TYPE set, and an AIS_VESSEL within 3 s of requesting it (as the
                      runtime does): a WARN otherwise, the runtime would see no traffic
    solver            the generated library loads and solves the reference problem; the steps
                      that follow must fit the control period
    fast solver       (backend sqp/rti) the fast library loads and answers those steps
    clock             wall clock not before the solver's build (nor 2024), monotonic clock runs
    disk              >= 100 MB free and writable where the runtime's logs go

The doctor opens the link exactly as the runtime does (same system ids, signing key; no
``.tlog``), but only listens, reads parameters and requests AIS_VESSEL's rate: it never
arms, changes mode, sets a parameter or sends an RC override. It refuses to share the serial
device with a process that already has it open (a running ``seadrone run`` would lose frames to it).
"""

from __future__ import annotations

import contextlib
import enum
import grp
import math
import os
import pwd
import shutil
import stat
import statistics
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from seadrone.exit_codes import ExitCode
from seadrone.firmware_bridge.mavlink.ardupilot import (
    RECOMMENDED_ARDUPILOT_PARAMS,
    VEHICLE_TYPES,
    RoverMode,
)
from seadrone.firmware_bridge.mavlink.codec import mavlink2
from seadrone.firmware_bridge.mavlink.link import Link, LinkError, MessageTimeout, VehicleTimeout
from seadrone.firmware_bridge.mavlink.telemetry import DEFAULT_MESSAGE_RATES_HZ
from seadrone.firmware_bridge.mavlink.transport import Endpoint
from seadrone.firmware_bridge.mavlink.vehicle_check import VehicleCheck, check_over_link
from seadrone.runtime.control.reference_problem import reference_problem
from seadrone.runtime.control.solver import (
    DEFAULT_FAST_LIBRARY,
    DEFAULT_LIBRARY,
    FAST_LIBRARY_ENV,
    LIBRARY_ENV,
    MpcSolver,
)
from seadrone.runtime.control.solver_types import MANIFEST, SolverLoadError
from seadrone.runtime.service.log import jsonable

if TYPE_CHECKING:
    from seadrone.firmware_bridge.mavlink.link import Link, LinkStats, VehicleStatus
    from seadrone.runtime.control.solver import MpcSolver, Plan
    from seadrone.runtime.service.config import RuntimeConfig

# The heavy modules (numpy, cffi, pymavlink) are imported where they are used, so that the
# ``seadrone`` command can build its parser with ``add_parser`` at no cost.

DEFAULT_TIMEOUT_S = 5.0  # ArduPilot's heartbeat is 1 Hz: five chances
MIN_FREE_BYTES = 100 * 1024 * 1024
#: No machine that runs this software can honestly be earlier than this (a Pi without an RTC
#: boots at its last shutdown or at 1970 until NTP answers).
EARLIEST_SANE_TIME = datetime(2024, 1, 1, tzinfo=UTC)
#: Follow-on steps after the cold reference solve; their median must fit the control period.
FOLLOW_ON_STEPS = 5


class Status(enum.Enum):
    PASS = "PASS"
    WARN = "WARN"
    FAIL = "FAIL"


@dataclass(frozen=True)
class Check:
    """One line of the report."""

    name: str
    status: Status
    detail: str
    action: str = ""  # what to do about it (empty for a plain PASS)
    data: Mapping[str, Any] = field(default_factory=dict)
    elapsed_s: float = 0.0

    def line(self, width: int = 18) -> str:
        text = f"{self.status.value}  {self.name:<{width}} {self.detail}"
        return f"{text} -> {self.action}" if self.action else text

    def as_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "status": self.status.value,
            "detail": self.detail,
            "action": self.action,
            "elapsed_s": round(self.elapsed_s, 3),
            "data": jsonable(dict(self.data)),
        }


@dataclass(frozen=True)
class DoctorOptions:
    timeout_s: float = DEFAULT_TIMEOUT_S  # wait for the vehicle's heartbeat


@dataclass(frozen=True)
class DoctorReport:
    config: str
    checks: tuple[Check, ...]

    def count(self, status: Status) -> int:
        return sum(1 for c in self.checks if c.status is status)

    @property
    def ok(self) -> bool:
        return self.count(Status.FAIL) == 0

    @property
    def exit_code(self) -> int:
        return ExitCode.OK if self.ok else ExitCode.FAILED

    def check(self, name: str) -> Check:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    def summary(self) -> str:
        counts = ", ".join(f"{self.count(s)} {s.value}" for s in Status)
        verdict = "ready" if self.ok else "NOT ready"
        return f"{verdict} for `seadrone run`: {counts}"

    def text(self) -> str:
        width = max((len(c.name) for c in self.checks), default=10)
        lines = [f"seadrone doctor: {self.config}"]
        lines += [c.line(width) for c in self.checks]
        lines.append(self.summary())
        return "\n".join(lines)

    def as_json(self) -> dict[str, Any]:
        return {
            "config": self.config,
            "ok": self.ok,
            "exit_code": self.exit_code,
            "counts": {s.value.lower(): self.count(s) for s in Status},
            "checks": [c.as_json() for c in self.checks],
        }


def _timed(fn: Callable[[], Check]) -> Check:
    t0 = time.monotonic()
    c = fn()
    return replace(c, elapsed_s=time.monotonic() - t0)


def _user() -> str:
    try:
        return pwd.getpwuid(os.geteuid()).pw_name
    except KeyError:
        return f"uid {os.geteuid()}"


# --- the serial device -------------------------------------------------------------------


def _pty_index(real_path: str) -> int | None:
    """N for a pty slave /dev/pts/N, else None."""
    head, _, tail = real_path.rpartition("/")
    return int(tail) if head == "/dev/pts" and tail.isdigit() else None


def _holds_master(pid: int, fds: Sequence[str], index: int) -> bool:
    """Whether ``pid`` has the master side of pty ``index`` open (it is the line's far end,
    as the SITL stub, which also keeps the slave open so that the master never reads EIO)."""
    for fd in fds:
        try:
            if not os.readlink(f"/proc/{pid}/fd/{fd}").endswith("ptmx"):
                continue
            info = Path(f"/proc/{pid}/fdinfo/{fd}").read_text()
        except OSError:
            continue
        for line in info.splitlines():
            key, _, value = line.partition(":")
            if key == "tty-index" and value.strip() == str(index):
                return True
    return False


def _device_holders(real_path: str) -> list[tuple[int, str]]:
    """Other processes with ``real_path`` open (those whose /proc/PID/fd we may read), not
    counting this process or, for a pty, the process at its master end."""
    holders: list[tuple[int, str]] = []
    own = os.getpid()
    index = _pty_index(real_path)
    with contextlib.suppress(OSError):
        pids = [int(p) for p in os.listdir("/proc") if p.isdigit()]
        for pid in pids:
            if pid == own:
                continue
            try:
                fds = os.listdir(f"/proc/{pid}/fd")
            except OSError:
                continue
            for fd in fds:
                try:
                    target = os.readlink(f"/proc/{pid}/fd/{fd}")
                except OSError:
                    continue
                if target != real_path:
                    continue
                if index is not None and _holds_master(pid, fds, index):
                    break
                try:
                    cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
                    name = cmd.replace(b"\0", b" ").decode(errors="replace").strip()
                except OSError:
                    name = "?"
                holders.append((pid, name[:80]))
                break
    return holders


def check_serial_device(config: RuntimeConfig) -> Check:
    """The [link] endpoint's device: present, a tty, readable and writable, not in use."""

    endpoint = Endpoint.parse(config.link.endpoint)
    name = "serial device"
    if endpoint.kind != "serial":
        return Check(
            name,
            Status.PASS,
            f"{config.link.endpoint}: a UDP endpoint, no serial device to check",
            data={"endpoint": config.link.endpoint},
        )
    path = endpoint.path
    data: dict[str, Any] = {"path": path}
    if not os.path.exists(path):
        broken = os.path.islink(path)
        detail = f"{path} does not exist" + (
            f" (a symlink to the missing {os.readlink(path)})" if broken else ""
        )
        return Check(
            name,
            Status.FAIL,
            detail,
            "check the cable/adapter; on a Pi enable the UART (raspi-config: serial port on, "
            "login shell off) so that /dev/serial0 appears, or fix [link] endpoint",
            data,
        )
    real = os.path.realpath(path)
    data["real_path"] = real
    shown = path if real == path else f"{path} -> {real}"
    st = os.stat(real)
    if not stat.S_ISCHR(st.st_mode):
        return Check(
            name,
            Status.FAIL,
            f"{shown} is not a character device (a tty)",
            "point [link] endpoint at the serial device (e.g. /dev/serial0, /dev/ttyUSB0)",
            data,
        )
    try:
        group = grp.getgrgid(st.st_gid).gr_name
    except KeyError:
        group = str(st.st_gid)
    data.update(group=group, mode=oct(stat.S_IMODE(st.st_mode)), user=_user())
    if not os.access(real, os.R_OK | os.W_OK):
        member = st.st_gid in os.getgroups()
        try:
            listed = _user() in grp.getgrgid(st.st_gid).gr_mem
        except KeyError:
            listed = False
        if member:
            action = f"the mode {oct(stat.S_IMODE(st.st_mode))} does not let the group write"
        elif listed:
            action = f"you were added to '{group}' since you logged in: log out and in again"
        else:
            action = (
                f"sudo usermod -aG {group} {_user()}, then log in again "
                f"(the service runs with SupplementaryGroups={group})"
            )
        return Check(
            name,
            Status.FAIL,
            f"{shown} is not readable and writable by {_user()} "
            f"(group {group}, mode {oct(stat.S_IMODE(st.st_mode))})",
            action,
            data,
        )
    holders = _device_holders(real)
    if holders:
        data["holders"] = [{"pid": p, "cmdline": c} for p, c in holders]
        who = "; ".join(f"pid {p}: {c}" for p, c in holders)
        return Check(
            name,
            Status.FAIL,
            f"{shown} is in use by {who}",
            "stop it first (sudo systemctl stop seadrone): two readers would split the "
            "vehicle's frames between them",
            data,
        )
    try:
        fd = os.open(real, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError as e:
        return Check(
            name,
            Status.FAIL,
            f"{shown} cannot be opened ({e.strerror})",
            "check that the device is not held by another program and the adapter works",
            data,
        )
    os.close(fd)
    return Check(
        name, Status.PASS, f"{shown}: a tty, readable and writable by {_user()}", data=data
    )


# --- the vehicle -------------------------------------------------------------------------


def _enum_name(enum_name: str, value: int) -> str:

    entry = mavlink2.enums.get(enum_name, {}).get(value)
    return entry.name if entry is not None else str(value)


def _silence_hint(stats: LinkStats, config: RuntimeConfig) -> str:
    """What the line carried instead of a heartbeat, and the likely fix."""
    s = config.link
    if stats.transport_opens == 0:
        return f"the link could not be opened ({stats.last_error or 'unknown error'})"
    if stats.bytes_received == 0:
        return (
            "nothing was received: check the wiring (Pi TX to the autopilot's RX and back, "
            "common ground), that the autopilot is powered and that its port speaks MAVLink "
            "(SERIALn_PROTOCOL = 2)"
        )
    if stats.unsigned_rejected:
        return (
            f"{stats.unsigned_rejected} frames refused as unsigned or wrongly signed: the "
            "vehicle's signing key must be the one in [link] signing_key_path (or none)"
        )
    if stats.frames_received == 0:
        return (
            f"{stats.bytes_received} bytes but no MAVLink 2 frame: the baud rate must match "
            f"the autopilot's SERIALn_BAUD ([link] baud = {s.baud}) and the port must speak "
            "MAVLink 2 (SERIALn_PROTOCOL = 2)"
        )
    if stats.foreign_frames == stats.frames_received:
        return (
            f"{stats.frames_received} frames, all from other system ids: set [link] "
            f"vehicle_system (now {s.vehicle_system}) to the autopilot's SYSID_THISMAV"
        )
    return (
        f"frames from system {s.vehicle_system} but no HEARTBEAT from its component "
        f"{s.vehicle_component}: check [link] vehicle_component"
    )


def check_heartbeat(link: Link, config: RuntimeConfig, timeout_s: float) -> Check:

    name = "heartbeat"
    try:
        status = link.wait_vehicle(timeout_s)
    except VehicleTimeout:
        stats = link.stats()
        return Check(
            name,
            Status.FAIL,
            f"no heartbeat from system {config.link.vehicle_system} within {timeout_s:g} s on "
            f"{link.transport.description} (vehicle type and parameters not checked)",
            _silence_hint(stats, config),
            {
                "bytes_received": stats.bytes_received,
                "frames_received": stats.frames_received,
                "foreign_frames": stats.foreign_frames,
                "bad_frames": stats.bad_frames,
                "unsigned_rejected": stats.unsigned_rejected,
                "last_error": stats.last_error,
            },
        )
    return Check(
        name,
        Status.PASS,
        f"system {config.link.vehicle_system} on {link.transport.description}, "
        f"{'armed' if status.armed else 'disarmed'}, mode {_mode_name(status.custom_mode)}",
        data={"armed": status.armed, "custom_mode": status.custom_mode},
    )


def _mode_name(custom_mode: int) -> str:

    try:
        return RoverMode(custom_mode).name
    except ValueError:
        return str(custom_mode)


def check_vehicle_type(status: VehicleStatus) -> Check:

    name = "vehicle type"
    types = VEHICLE_TYPES
    type_name = _enum_name("MAV_TYPE", status.mav_type)
    autopilot = _enum_name("MAV_AUTOPILOT", status.autopilot)
    data = {"mav_type": type_name, "autopilot": autopilot}
    problems: list[str] = []
    if status.mav_type not in types:
        problems.append(f"a {type_name}, not a boat or rover")
    if status.autopilot != mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA:
        problems.append(f"autopilot {autopilot}, not ArduPilot")
    if problems:
        return Check(
            name,
            Status.FAIL,
            "; ".join(problems),
            "flash ArduPilot Rover and set FRAME_CLASS = 2 (boat); the runtime drives only "
            "Rover's skid steering in MANUAL",
            data,
        )
    note = (
        "" if status.mav_type == mavlink2.MAV_TYPE_SURFACE_BOAT else " (FRAME_CLASS = 2 says boat)"
    )
    return Check(name, Status.PASS, f"ArduPilot {types[status.mav_type]}{note}", data=data)


@dataclass(frozen=True)
class Verdict:
    status: Status
    detail: str
    action: str = ""


def _fmt(v: float) -> str:
    return f"{v:g}"


def judge_override_time(value: float, recommended: float) -> Verdict:
    """RC_OVERRIDE_TIME: how long an override lasts after the last one (the failsafe when the
    runtime dies). 0 disables overrides, -1 never expires them."""
    fix = f"set RC_OVERRIDE_TIME = {_fmt(recommended)}"
    if value == 0.0:
        return Verdict(Status.FAIL, "is 0: the vehicle ignores every RC override", fix)
    if value < 0.0:
        return Verdict(
            Status.FAIL,
            f"is {_fmt(value)}: overrides never expire, the last thrust stays on if the "
            "runtime stops",
            fix,
        )
    if value > 3.0:
        return Verdict(
            Status.FAIL,
            f"is {_fmt(value)} s: after a runtime crash the boat keeps its last thrust that long",
            fix,
        )
    if value > 1.0:
        return Verdict(
            Status.WARN,
            f"is {_fmt(value)} s: the last thrust outlives a crashed runtime by that long "
            f"({_fmt(recommended)} s recommended)",
            fix,
        )
    return Verdict(Status.PASS, f"{_fmt(value)} s (recommended {_fmt(recommended)} s)")


def vehicle_check_checks(
    result: VehicleCheck, config: RuntimeConfig, read_errors: Mapping[str, str] | None = None
) -> list[Check]:
    """One doctor line per verdict of the vehicle check (``vehicle_check.py``): the value
    found, the value needed and why. A failing parameter that the runtime sets itself
    (``[vehicle] apply_recommended_params = true``) is a warning."""
    rec = RECOMMENDED_ARDUPILOT_PARAMS
    checks: list[Check] = []
    for v in result.verdicts:
        if v.name == "AIS_TYPE":
            continue  # the AIS line (check_ais) says it, with whether AIS_VESSEL arrives
        status = Status(v.severity.value)
        found = "not answered" if v.found is None else f"is {_fmt(v.found)}"
        if status is Status.PASS:
            detail = f"{_fmt(v.found or 0.0)}: {v.why}"
            checks.append(Check(v.name, status, detail, data={"value": v.found}))
            continue
        detail = f"{found}: {v.why}"
        action = f"set {v.name} = {v.needed}"
        if v.found is None and read_errors:
            action = read_errors.get(v.name, action)
        if status is Status.FAIL and v.name in rec and config.vehicle.apply_recommended_params:
            status = Status.WARN
            action = (
                f"the runtime sets it to {_fmt(rec[v.name])} at each connection "
                "([vehicle] apply_recommended_params = true)"
            )
        checks.append(Check(v.name, status, detail, action, {"value": v.found}))
    return checks


def check_parameters(link: Link, config: RuntimeConfig) -> list[Check]:
    """Read every parameter the vehicle check needs and judge them (one line each)."""
    result = check_over_link(
        link, config.vehicle.profile.pwm, config.link.source_system, timeout_s=None
    )
    return vehicle_check_checks(result, config)


#: How long the doctor listens for an AIS_VESSEL after requesting it (Rover sends one
#: vessel per message; an unchanged vessel every 30 s).
AIS_LISTEN_S = 3.0


def check_ais(link: Link, listen_s: float = AIS_LISTEN_S) -> Check:
    """AIS_TYPE set, and AIS_VESSEL arriving once requested (as the runtime requests it):
    without either the COLREG layer sees no traffic."""
    try:
        ais_type = link.param_get("AIS_TYPE")
    except MessageTimeout:
        return Check(
            "AIS",
            Status.WARN,
            "AIS_TYPE not answered: this vehicle has no AIS support (the runtime sees no traffic)",
            "use ArduPilot with AP_AIS and an AIS receiver, or navigate without traffic",
        )
    if ais_type == 0:
        return Check(
            "AIS",
            Status.WARN,
            "AIS_TYPE is 0: no AIS receiver configured, the runtime will see no traffic and "
            "the COLREG layer has nothing to avoid",
            "connect an AIS receiver and set AIS_TYPE = 1 (NMEA) with its SERIALn_PROTOCOL 40",
            {"AIS_TYPE": ais_type},
        )
    rate = DEFAULT_MESSAGE_RATES_HZ[mavlink2.MAVLINK_MSG_ID_AIS_VESSEL]
    with contextlib.suppress(LinkError):
        link.set_message_interval(mavlink2.MAVLINK_MSG_ID_AIS_VESSEL, rate)
    deadline = time.monotonic() + listen_s
    while time.monotonic() < deadline:
        got = link.latest("AIS_VESSEL")
        if got is not None:
            return Check(
                "AIS",
                Status.PASS,
                f"AIS_TYPE {_fmt(ais_type)}, AIS_VESSEL received (MMSI {int(got[0].MMSI)})",
                data={"AIS_TYPE": ais_type},
            )
        time.sleep(0.05)
    return Check(
        "AIS",
        Status.WARN,
        f"AIS_TYPE {_fmt(ais_type)} but no AIS_VESSEL within {listen_s:g} s of requesting it "
        "(no vessel in range, or the receiver sends nothing)",
        "check the AIS receiver's serial port (SERIALn_PROTOCOL 40) and antenna",
        {"AIS_TYPE": ais_type},
    )


def check_vehicle(config: RuntimeConfig, timeout_s: float) -> list[Check]:
    """Heartbeat, vehicle type and the parameters, over one link opened as the runtime's."""

    t0 = time.monotonic()
    # The runtime's own .tlog is not the doctor's to write.
    link = Link(replace(config.link, tlog_path=None))
    checks: list[Check] = []
    try:
        link.open()
        hb = check_heartbeat(link, config, timeout_s)
        checks.append(replace(hb, elapsed_s=time.monotonic() - t0))
        if hb.status is not Status.PASS:
            return checks
        checks.append(check_vehicle_type(link.vehicle()))
        t1 = time.monotonic()
        params = check_parameters(link, config)
        if params:  # the reads' time on the first parameter line
            params[0] = replace(params[0], elapsed_s=time.monotonic() - t1)
        checks += params
        checks.append(_timed(lambda: check_ais(link)))
    finally:
        link.close()
    return checks


# --- the solver ----------------------------------------------------------------------------


@dataclass(frozen=True)
class ReferenceRun:
    cold: Plan
    steps: tuple[Plan, ...]

    @property
    def step_ms(self) -> list[float]:
        return [p.solve_ms for p in self.steps]


def run_reference(solver: MpcSolver, period_s: float, steps: int = FOLLOW_ON_STEPS) -> ReferenceRun:
    """A cold solve of the reference problem, then ``steps`` control steps as the loop makes
    them: the boat moved along the plan by one period, the warm start shifted, and for RTI the
    preparation done between steps (off the timed path, as in the loop)."""
    solver.reset()
    state, guidance, obstacles = reference_problem()
    ref = guidance.reference(state, solver.steps, solver.step_s)
    cold = solver.solve(state, ref, obstacles, previous_thrust=(80.0, 90.0))
    plans: list[Plan] = []
    plan = cold
    x = state
    for _ in range(steps):
        if plan.trajectory.shape[0] >= 2:
            a = min(1.0, period_s / solver.step_s)
            x = plan.trajectory[0] + a * (plan.trajectory[1] - plan.trajectory[0])
        solver.prepare_next(period_s)
        ref = guidance.reference(x, solver.steps, solver.step_s)
        plan = solver.solve(x, ref, obstacles, previous_thrust=plan.thrust_n, elapsed_s=period_s)
        plans.append(plan)
    solver.reset()
    return ReferenceRun(cold, tuple(plans))


def _lib_path(env: str, default: Path) -> Path:
    return Path(os.environ.get(env) or default)


def _load_solver(config: RuntimeConfig, backend: str) -> MpcSolver:

    return MpcSolver.load(
        config.vehicle.profile, weights=config.controller.weights or None, backend=backend
    )


def check_solver(config: RuntimeConfig) -> list[Check]:
    """The configured backend's libraries load; the reference problem solves in time."""

    backend = config.solver.backend
    budget_s = config.controller.control_period_s
    budget_ms = budget_s * 1e3
    lib = _lib_path(LIBRARY_ENV, DEFAULT_LIBRARY)
    fast_lib = _lib_path(FAST_LIBRARY_ENV, DEFAULT_FAST_LIBRARY)
    build_fix = f"run `make build` (or point ${LIBRARY_ENV} at the library)"
    checks: list[Check] = []
    t0 = time.monotonic()
    solver: MpcSolver | None = None
    fast_error: str | None = None
    try:
        solver = _load_solver(config, backend)
    except (SolverLoadError, ValueError) as e:
        if backend == "ipopt":
            return [Check("solver", Status.FAIL, str(e), build_fix, {"library": str(lib)})]
        fast_error = str(e)
        try:
            solver = _load_solver(config, "ipopt")
        except (SolverLoadError, ValueError) as e2:
            return [
                Check("solver", Status.FAIL, str(e2), build_fix, {"library": str(lib)}),
                Check(
                    "fast solver",
                    Status.FAIL,
                    f"{backend}: not tried, the Ipopt solver does not load",
                    build_fix,
                ),
            ]
    run = run_reference(solver, budget_s)
    steps_ms = run.step_ms
    median_ms = float(statistics.median(steps_ms)) if steps_ms else math.nan
    max_ms = max(steps_ms) if steps_ms else math.nan
    data: dict[str, Any] = {
        "library": str(lib),
        "backend": backend,
        "profile": config.vehicle.profile.name,
        "budget_ms": budget_ms,
        "cold_ms": run.cold.solve_ms,
        "cold_iterations": run.cold.iterations,
        "cold_status": run.cold.status,
        "steps_ms": steps_ms,
        "steps_median_ms": median_ms,
        "steps_max_ms": max_ms,
    }
    cold = run.cold
    cold_text = f"cold {cold.solve_ms:.1f} ms ({cold.iterations} it)"
    elapsed = time.monotonic() - t0
    if not cold.ok:
        checks.append(
            Check(
                "solver",
                Status.FAIL,
                f"the reference problem did not solve: {cold.status} ({cold.reason})",
                "rebuild (`make build`); if it persists the library does not match this "
                "machine's Ipopt",
                data,
                elapsed,
            )
        )
    elif backend == "ipopt":
        c = _timing_check("solver", cold_text, run.steps, budget_ms, data, elapsed)
        if c.status is Status.PASS and cold.solve_ms > budget_ms:
            c = replace(
                c,
                status=Status.WARN,
                action="the cold solve (when control engages) overran the period once",
            )
        checks.append(c)
    else:
        status = Status.PASS if cold.solve_ms <= budget_ms else Status.WARN
        action = (
            ""
            if status is Status.PASS
            else "cold solves (engaging, after a failure) overrun the period"
        )
        checks.append(
            Check(
                "solver",
                status,
                f"Ipopt (the fallback) {cold_text}, budget {budget_ms:.0f} ms",
                action,
                data,
                elapsed,
            )
        )
    if backend == "ipopt":
        return checks
    fast_data: dict[str, Any] = {
        "library": str(fast_lib),
        "backend": backend,
        "budget_ms": budget_ms,
    }
    if fast_error is not None:
        checks.append(Check("fast solver", Status.FAIL, fast_error, build_fix, fast_data))
        return checks
    if not cold.ok:
        checks.append(
            Check("fast solver", Status.FAIL, "not tried: the cold solve failed", "", fast_data)
        )
        return checks
    fast = [p for p in run.steps if p.backend == backend and not p.fallback_to_ipopt]
    reasons = sorted({p.reason for p in run.steps if p.fallback_to_ipopt})
    fast_data.update(steps=len(run.steps), fast_steps=len(fast), reasons=reasons)
    if not fast:
        checks.append(
            Check(
                "fast solver",
                Status.FAIL,
                f"{backend} answered none of {len(run.steps)} steps (Ipopt did): "
                + "; ".join(reasons),
                'rebuild (`make build`) or use [solver] backend = "ipopt"',
                fast_data,
            )
        )
        return checks
    share = f"{backend} answered {len(fast)} of {len(run.steps)} steps"
    c = _timing_check("fast solver", share, run.steps, budget_ms, fast_data, 0.0)
    if c.status is Status.PASS and 2 * len(fast) < len(run.steps):
        c = replace(
            c,
            status=Status.WARN,
            action="most steps fell back to Ipopt: the fast backend buys little here",
        )
    checks.append(c)
    return checks


def _timing_check(
    name: str,
    head: str,
    steps: Sequence[Plan],
    budget_ms: float,
    data: Mapping[str, Any],
    elapsed_s: float,
) -> Check:
    failed = [p for p in steps if not p.ok]
    ms = [p.solve_ms for p in steps]
    median_ms, max_ms = float(statistics.median(ms)), max(ms)
    text = (
        f"{head}, then {len(ms)} steps median {median_ms:.1f} ms, max {max_ms:.1f} ms "
        f"(budget {budget_ms:.0f} ms = the control period)"
    )
    if failed:
        return Check(
            name,
            Status.FAIL,
            f"{text}; {len(failed)} steps not solved ({failed[0].reason})",
            "rebuild (`make build`); compare with deploy/reference_solve.py",
            data,
            elapsed_s,
        )
    if median_ms > budget_ms:
        return Check(
            name,
            Status.FAIL,
            text,
            "the solver is too slow for this machine: lengthen [controller] "
            'control_period_s, use [solver] backend = "sqp", or free the CPU',
            data,
            elapsed_s,
        )
    if max_ms > budget_ms:
        return Check(
            name,
            Status.WARN,
            text,
            "some steps overran the period: the machine is loaded or slow",
            data,
            elapsed_s,
        )
    return Check(name, Status.PASS, text, data=data, elapsed_s=elapsed_s)


# --- clock and disk ------------------------------------------------------------------------


def _build_time() -> datetime:
    """The newest of the manifest's and the solver library's modification times (the
    software cannot predate its own build), and never before 2024."""

    floor = EARLIEST_SANE_TIME
    for p in (MANIFEST, _lib_path(LIBRARY_ENV, DEFAULT_LIBRARY)):
        with contextlib.suppress(OSError):
            floor = max(floor, datetime.fromtimestamp(p.stat().st_mtime, UTC))
    return floor


def check_clock(now: datetime | None = None, built: datetime | None = None) -> Check:
    name = "clock"
    wall = now or datetime.now(UTC)
    floor = built or _build_time()
    data: dict[str, Any] = {
        "utc": wall.isoformat(timespec="seconds"),
        "not_before": floor.isoformat(timespec="seconds"),
    }
    t0 = time.monotonic()
    time.sleep(0.02)
    dt = time.monotonic() - t0
    data["monotonic_step_s"] = dt
    if not 0.015 <= dt < 1.0:
        return Check(
            name,
            Status.FAIL,
            f"the monotonic clock moved {dt:.3f} s over a 0.02 s sleep",
            "the control loop's timing depends on it: check the kernel clocksource",
            data,
        )
    # A day of slack: a library built on a workstation whose clock ran a little ahead.
    if wall.timestamp() < floor.timestamp() - 86400.0:
        return Check(
            name,
            Status.FAIL,
            f"system time {wall:%Y-%m-%d %H:%M} UTC is before {floor:%Y-%m-%d} (the solver's "
            "build): the clock was never set",
            "enable NTP (timedatectl set-ntp true) and wait for the sync, or set the time by "
            "hand; logs and .tlog stamps are wrong until then",
            data,
        )
    return Check(
        name,
        Status.PASS,
        f"{wall:%Y-%m-%d %H:%M:%S} UTC (not before {floor:%Y-%m-%d}), monotonic clock runs",
        data=data,
    )


def _log_dirs(config: RuntimeConfig) -> list[tuple[Path, str]]:
    dirs: list[tuple[Path, str]] = []
    for path, what in (
        (config.log.path, "[log] path"),
        (config.link.tlog_path, "[link] tlog_path"),
    ):
        if path:
            d = Path(path).parent
            if all(d != e for e, _ in dirs):
                dirs.append((d, what))
    return dirs


def check_disk(config: RuntimeConfig, min_free_bytes: int = MIN_FREE_BYTES) -> list[Check]:
    dirs = _log_dirs(config)
    if not dirs:
        root = Path("/")
        free = shutil.disk_usage(root).free
        status = Status.PASS if free >= min_free_bytes else Status.WARN
        return [
            Check(
                "disk",
                status,
                f"no log files configured (journald only); {free / 2**20:.0f} MB free on /",
                "" if status is Status.PASS else "free some space: the journal lives there",
                {"free_bytes": free},
            )
        ]
    checks = []
    for d, what in dirs:
        name = "disk" if len(dirs) == 1 else f"disk {what}"
        data: dict[str, Any] = {"directory": str(d)}
        try:
            free = shutil.disk_usage(d).free
        except OSError as e:
            checks.append(
                Check(name, Status.FAIL, f"{d} ({what}): {e.strerror}", "create it", data)
            )
            continue
        data["free_bytes"] = free
        try:
            with tempfile.NamedTemporaryFile(dir=d, prefix=".seadrone-doctor-") as f:
                f.write(b"x")
                f.flush()
                os.fsync(f.fileno())
        except OSError as e:
            checks.append(
                Check(
                    name,
                    Status.FAIL,
                    f"{d} ({what}) is not writable by {_user()} ({e.strerror})",
                    f"sudo chown {_user()} {d} (the service's user must own its log directory)",
                    data,
                )
            )
            continue
        text = f"{d} ({what}): writable, {free / 2**20:.0f} MB free"
        if free < min_free_bytes:
            checks.append(
                Check(
                    name,
                    Status.FAIL,
                    f"{text}, need {min_free_bytes / 2**20:.0f} MB",
                    "free space or move the logs (a debug log grows ~3 kB/s at 10 Hz)",
                    data,
                )
            )
        else:
            checks.append(Check(name, Status.PASS, text, data=data))
    return checks


# --- the command ---------------------------------------------------------------------------


def run_doctor(config: RuntimeConfig, options: DoctorOptions | None = None) -> DoctorReport:
    """All checks, in the order they are printed."""
    opts = options or DoctorOptions()
    checks: list[Check] = []
    device = _timed(lambda: check_serial_device(config))
    checks.append(device)
    if device.status is Status.FAIL:
        checks.append(
            Check(
                "heartbeat",
                Status.FAIL,
                "not tried: the serial device is not usable (vehicle type and parameters "
                "not checked)",
                "fix the serial device first",
            )
        )
    else:
        checks += check_vehicle(config, opts.timeout_s)
    t0 = time.monotonic()
    solver_checks = check_solver(config)
    # The load and all the solves are the solver line's time.
    solver_checks[0] = replace(solver_checks[0], elapsed_s=time.monotonic() - t0)
    checks += solver_checks
    checks.append(_timed(check_clock))
    checks += check_disk(config)
    return DoctorReport(config.source, tuple(checks))


__all__ = [
    "Check",
    "DoctorOptions",
    "DoctorReport",
    "Status",
    "check_clock",
    "check_disk",
    "check_serial_device",
    "check_solver",
    "check_vehicle",
    "judge_override_time",
    "check_ais",
    "check_parameters",
    "vehicle_check_checks",
    "reference_problem",
    "run_doctor",
]
