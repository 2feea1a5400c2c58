"""Hardware-in-the-loop: the real runtime process drives the SITL stub over a serial line.

::

    seadrone hil SCENARIO.toml
      │ open_pty_pair()  ── master ── SerialLineEmulation(baud) ── SitlStub (this process,
      │                                                             truth plant, AIS)
      │                  ── slave ─── pyserial @ baud ── `seadrone run --config … --sim-arm`
      │                                                   (a child process: the Pi's runtime)
      └ the world (boat and AIS traffic, scripted manoeuvres included) held at t = 0 until
        the runtime has engaged control; then every 0.1 s of world time: record the truth
        (plant state, thrust, obstacles);
        stop when the truth is at the goal and at rest, or at duration_s; then SIGTERM the
        runtime (its neutral + release is on the wire while the stub still runs), read its
        summary (latency, deadline misses, solve times), write the result JSON (simulate's
        metrics, per-obstacle COLREG checks included, from the truth record).

Why the stub runs here and the runtime in a child process: the runtime is exactly what runs on
the Pi (`seadrone run`, its own interpreter, pyserial on a tty, its timing unaffected by the
stub's Python), and the truth that the result JSON is computed from is the stub's plant,
read directly, not through a log. The stub is driven tick by tick from the harness thread
(``run_for``), so every truth sample is taken between physics steps.

The same closed loop on simulated time, in one process and deterministic, is
``lockstep.py`` (``run_lockstep``): what `make test` runs; this module's real-time runs keep
what only a real process and a real clock show (latency, deadlines, signals, a paced line).

A pty moves bytes as fast as the kernel copies them, whatever the baud. To make 57600 and
115200 mean something, :class:`SerialLineEmulation` paces the stub's end of the line like a
UART (8N1, 10 bits a byte) in both directions: what the stub sends trickles out at the baud
rate through a bounded FIFO (overflow drops frames, as a UART would), and what it receives
is handed over only after its wire time.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from seadrone.firmware_bridge.mavlink.fence import Fence, FencePolygon
from seadrone.firmware_bridge.mavlink.transport import FdTransport, Transport, TransportLost
from seadrone.firmware_bridge.sitl.params import RECOMMENDED_BOAT_PARAMS
from seadrone.firmware_bridge.sitl.pty import open_pty_pair
from seadrone.firmware_bridge.sitl.stub import (
    SitlStub,
    StubObstacle,
    StubSettings,
    StubWorld,
    cruise_thrust_n,
)
from seadrone.firmware_bridge.vessel.frames import (
    SIMULATION_ORIGIN,
    GeodeticOrigin,
    enu_to_geodetic,
    yaw_rad_to_course_rad,
)
from seadrone.runtime.control.controller import parse_controller_config
from seadrone.runtime.control.guidance import RouteGuidance
from seadrone.runtime.control.route import (
    DEFAULT_HEADING_TOLERANCE_DEG,
    DEFAULT_POSITION_TOLERANCE_M,
    within_goal,
)
from seadrone.runtime.evaluation.results import History, ResultJson, result_json, write_csv_atomic
from seadrone.runtime.evaluation.scenario import Scenario
from seadrone.runtime.evaluation.simulate import traffic_free_times

#: Where the HIL boat floats (the stub's default: Trondheim harbour).
DEFAULT_ORIGIN = SIMULATION_ORIGIN
BITS_PER_BYTE = 10  # 8N1: start bit, 8 data bits, stop bit
RECORD_PERIOD_S = 0.1
#: The runtime is the real-time process of the pair; on the Pi its unit gives it priority
#: (``Nice=``). Here the same, when allowed (root): a loaded machine then delays the stub,
#: which resyncs, rather than the control loop.
RUNTIME_NICE = -10


# --- the scenario as the stub's world ------------------------------------------------------


def scenario_fence(scenario: Scenario, origin: GeodeticOrigin) -> Fence | None:
    """The scenario's fence features (``fence = true``: the keep_in area, exclusion zones) as
    the vehicle's fence at ``origin``, or None: HIL gives it to the stub, which enforces it."""
    polygons = []
    for f in scenario.hazard_features:
        if not f.fence:
            continue
        ring = list(f.polygon.exterior.coords)[:-1]
        vertices = tuple(enu_to_geodetic(x, y, 0.0, origin)[:2] for x, y in ring)
        polygons.append(FencePolygon(vertices, f.keep_in))
    return Fence(polygons=tuple(polygons)) if polygons else None


def world_from_scenario(
    scenario: Scenario,
    origin: GeodeticOrigin = DEFAULT_ORIGIN,
    seed: int = 0,
    noise: bool = True,
) -> StubWorld:
    """Start state, obstacles (as AIS traffic, with their scripted manoeuvres), current and
    seeded sensor noise. A boat that starts under way starts with the thrust that holds its
    speed, as in the middle of a passage (not with idle thrusters that would let it slow
    down before the first command has come through the lag)."""
    obstacles = [
        StubObstacle(
            o.x_m,
            o.y_m,
            o.radius_m,
            o.speed_m_s,
            yaw_rad_to_course_rad(o.yaw_rad),  # AIS speaks nautical course
            name=o.name,
            maneuver=o.maneuver,
            ais=o.ais,
        )
        for o in scenario.obstacles
    ]
    world = StubWorld(
        profile=scenario.profile,
        start_state=tuple(scenario.start_state),
        start_thrust_n=cruise_thrust_n(
            scenario.profile, scenario.start_state, scenario.current_enu_m_s
        ),
        origin=origin,
        obstacles=obstacles,
        current_enu_m_s=scenario.current_enu_m_s,
        fence=scenario_fence(scenario, origin),
        seed=seed,
        perception=scenario.perception,
    )
    if not noise:
        world.gps_position_std_m = world.gps_velocity_std_m_s = 0.0
        world.compass_std_rad = world.gyro_std_rad_s = 0.0
    return world


def recommended_stub_settings(**overrides: Any) -> StubSettings:
    """A stub configured as the boat the runtime is built for: RECOMMENDED_ARDUPILOT_PARAMS
    (thrust path and failsafes) plus an AIS receiver (sitl.params.RECOMMENDED_BOAT_PARAMS)."""
    return StubSettings(params=dict(RECOMMENDED_BOAT_PARAMS), **overrides)


# --- a paced serial line ------------------------------------------------------------------


class SerialLineEmulation:
    """A :class:`Transport` wrapper that moves bytes no faster than a UART at ``baud``.

    Sending: frames go into a FIFO of ``fifo_bytes`` that a thread drains at the line rate
    (a full FIFO drops the frame: ``write`` returns False). Receiving: bytes are handed on
    only once their wire time, counted from when the line was last free, has passed.
    """

    def __init__(self, inner: Transport, baud: int, fifo_bytes: int = 4096) -> None:
        if baud <= 0:
            raise ValueError(f"baud must be > 0, got {baud}")
        self.inner = inner
        self.baud = baud
        self.byte_s = BITS_PER_BYTE / baud
        self.fifo_bytes = fifo_bytes
        self._tx = bytearray()
        self._cond = threading.Condition()
        self._closed = False
        self._rx_free_s = 0.0
        self._thread = threading.Thread(target=self._drain, name="uart-tx", daemon=True)
        self._thread.start()

    @property
    def description(self) -> str:
        return f"{self.inner.description}@{self.baud}"

    @property
    def is_open(self) -> bool:
        return self.inner.is_open

    def open(self) -> None:
        self.inner.open()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._thread.join(timeout=2.0)
        self.inner.close()

    def read(self, timeout_s: float) -> bytes:
        data = self.inner.read(timeout_s)
        if data:
            now = time.monotonic()
            done_s = max(now, self._rx_free_s) + len(data) * self.byte_s
            self._rx_free_s = done_s
            time.sleep(max(0.0, done_s - now))
        return data

    def write(self, data: bytes) -> bool:
        with self._cond:
            if len(self._tx) + len(data) > self.fifo_bytes:
                return False
            self._tx += data
            self._cond.notify()
        return True

    def _drain(self) -> None:
        chunk_bytes = 16  # a UART's FIFO; keeps pacing within ~3 ms at 57600 baud
        free_s = time.monotonic()
        while True:
            with self._cond:
                while not self._tx and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                chunk = bytes(self._tx[:chunk_bytes])
                del self._tx[:chunk_bytes]
            free_s = max(free_s, time.monotonic()) + len(chunk) * self.byte_s
            with contextlib.suppress(TransportLost, OSError):
                if self.inner.is_open:
                    self.inner.write(chunk)
            time.sleep(max(0.0, free_s - time.monotonic()))


# --- the runtime's config for a scenario -----------------------------------------------------


def _toml_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot write {value!r} to TOML")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # JSON string escapes are valid TOML basic-string escapes
    if isinstance(value, list | tuple) and not any(isinstance(v, Mapping) for v in value):
        return "[" + ", ".join(_toml_scalar(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def dump_toml(data: Mapping[str, Any], prefix: str = "") -> str:
    """A small TOML writer for config tables (scalars, tables, arrays of tables)."""
    lines: list[str] = []
    tables: list[tuple[str, Mapping[str, Any]]] = []
    arrays: list[tuple[str, list[Mapping[str, Any]]]] = []
    for k, v in data.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, Mapping):
            tables.append((key, v))
        elif isinstance(v, list) and v and all(isinstance(x, Mapping) for x in v):
            arrays.append((key, v))
        else:
            lines.append(f"{k} = {_toml_scalar(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for key, t in tables:
        out += f"\n[{key}]\n" + dump_toml(t, key)
    for key, items in arrays:
        for item in items:
            out += f"\n[[{key}]]\n" + dump_toml(item, key)
    return out


def scenario_vessel_spec(scenario: Scenario, vessel: str | None) -> str:
    """The profile as the runtime config names it: ``--vessel``, else the scenario's own
    ``vessel`` (a path made absolute), else the profile's name."""
    if vessel:
        return vessel
    with contextlib.suppress(OSError, tomllib.TOMLDecodeError):
        with open(scenario.source, "rb") as f:
            spec = tomllib.load(f).get("vessel")
        if isinstance(spec, str):
            if spec.endswith(".toml") or "/" in spec:
                p = Path(spec)
                return str(p if p.is_absolute() else Path(scenario.source).parent / p)
            return spec
    return scenario.profile.name


def runtime_config_for_scenario(
    scenario: Scenario,
    endpoint: str,
    baud: int,
    vessel_spec: str,
    origin: GeodeticOrigin = DEFAULT_ORIGIN,
    tlog_path: str | None = None,
    log_path: str | None = None,
    link_overrides: Mapping[str, Any] | None = None,
    safety_overrides: Mapping[str, Any] | None = None,
    loop_overrides: Mapping[str, Any] | None = None,
    solver_backend: str | None = None,
) -> dict[str, Any]:
    """The ``seadrone run`` config that flies ``scenario`` (mission in the stub's ENU frame)."""
    if scenario.goal.yaw_rad is not None or len(scenario.waypoints) == 1:
        goal: dict[str, Any] = {"x": scenario.goal.x_m, "y": scenario.goal.y_m}
        if scenario.goal.yaw_rad is not None:
            goal["yaw_deg"] = math.degrees(scenario.goal.yaw_rad)
        if scenario.waypoints[-1].speed_m_s is not None:
            goal["speed"] = scenario.waypoints[-1].speed_m_s
        goal["position_tolerance_m"] = scenario.position_tolerance_m
        goal["heading_tolerance_deg"] = scenario.heading_tolerance_deg
        mission: dict[str, Any] = {"goal": goal}
    else:
        wps = []
        for w in scenario.waypoints:
            d: dict[str, Any] = {"x": w.x_m, "y": w.y_m}
            if w.speed_m_s is not None:
                d["speed"] = w.speed_m_s
            wps.append(d)
        mission = {"waypoints": wps}
    link: dict[str, Any] = {"endpoint": endpoint, "baud": baud}
    if tlog_path:
        link["tlog_path"] = tlog_path
    link.update(link_overrides or {})
    vehicle: dict[str, Any] = {"profile": vessel_spec, "mode": "MANUAL"}
    if scenario.vessel_override:
        vehicle["override"] = scenario.vessel_override
    safety: dict[str, Any] = {"min_separation_m": scenario.min_separation_m}
    safety.update(safety_overrides or {})
    cfg: dict[str, Any] = {
        "name": scenario.name,
        "link": link,
        "vehicle": vehicle,
        "origin": {"latitude_deg": origin.latitude_deg, "longitude_deg": origin.longitude_deg},
        "mission": mission,
        "safety": safety,
    }
    if scenario.controller:
        cfg["controller"] = scenario.controller
    if scenario.hazard_features:
        # The charts go in the runtime's [world] (the scenario's map file); the fence reaches
        # it over MAVLink from the stub (scenario_fence). [[hazards]] that are neither are
        # not the runtime's to know (docs/world.md).
        world: dict[str, Any] = {"clearance_m": scenario.hazards.clearance_m}
        if scenario.hazards_file:
            world["hazards"] = scenario.hazards_file
        cfg["world"] = world
    if scenario.perception is not None:
        # The boat's config says what its perception sensor covers (the fusion expires a
        # stationary track only for what the sensor should see: docs/perception.md) and how
        # noisy it is; here it is the stub's sensor model.
        cfg["perception"] = {
            "fov_deg": scenario.perception.fov_deg,
            "range_m": scenario.perception.range_m,
        }
        if scenario.perception.position_sigma_m > 0.0:  # and its noise
            cfg["perception"]["position_sigma_m"] = scenario.perception.position_sigma_m
    if loop_overrides:
        cfg["loop"] = dict(loop_overrides)
    if solver_backend:
        cfg["solver"] = {"backend": solver_backend}
    if log_path:
        cfg["log"] = {"path": log_path, "file_level": "debug", "stderr_level": "info"}
    return cfg


def runtime_command(config_path: str | Path, summary_path: str | Path | None = None) -> list[str]:
    """``seadrone run --config … --sim-arm`` with this interpreter (no PATH lookup)."""
    cmd = [sys.executable, "-m", "seadrone.cli", "run", "--config", str(config_path), "--sim-arm"]
    if summary_path is not None:
        cmd += ["--summary", str(summary_path)]
    return cmd


def prioritise(pid: int, nice: int) -> bool:
    """Set a child's nice value (its main thread, before it starts its own threads, which
    inherit it); False when not permitted (not root), which only costs timing margin."""
    try:
        os.setpriority(os.PRIO_PROCESS, pid, nice)
    except (PermissionError, ProcessLookupError):
        return False
    return True


class LineCollector:
    """Reads a child's stream in a thread; keeps the lines; can wait for a JSON event."""

    def __init__(self, stream: Any) -> None:
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream: Any) -> None:
        for line in stream:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self.lines.append("")  # EOF marker for waiters
            self._cond.notify_all()

    def events(self) -> list[dict[str, Any]]:
        out = []
        with self._cond:
            lines = list(self.lines)
        for line in lines:
            with contextlib.suppress(json.JSONDecodeError):
                d = json.loads(line)
                if isinstance(d, dict):
                    out.append(d)
        return out

    def wait_event(self, event: str, timeout_s: float) -> dict[str, Any] | None:
        deadline = time.monotonic() + timeout_s
        seen = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    if line == "":
                        return None
                    with contextlib.suppress(json.JSONDecodeError):
                        d = json.loads(line)
                        if isinstance(d, dict) and d.get("event") == event:
                            return d
                seen = len(self.lines)
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return None
                self._cond.wait(remaining)

    def join(self, timeout_s: float) -> None:
        self._thread.join(timeout_s)


# --- the HIL run ---------------------------------------------------------------------------


@dataclass(frozen=True)
class HilOptions:
    """``seadrone hil`` settings. Goal tolerances default to the design card's (0.5 m, 5°)
    rather than a scenario's own: the stub's GPS noise (0.2 m, 1 σ) makes the thesis files'
    0.1 m a test of the sensor, not of the controller."""

    baud: int = 115200
    position_tolerance_m: float = DEFAULT_POSITION_TOLERANCE_M
    heading_tolerance_deg: float = DEFAULT_HEADING_TOLERANCE_DEG
    seed: int = 0
    noise: bool = True
    origin: GeodeticOrigin = DEFAULT_ORIGIN
    vessel_spec: str | None = None
    log_dir: str | None = None  # keep the runtime's config, log, tlog, summary here
    deadline_s: float | None = None  # the runtime's [loop] deadline_s (default: its period)
    runtime_nice: int = RUNTIME_NICE
    solver_backend: str = "ipopt"
    startup_timeout_s: float = 60.0
    stop_timeout_s: float = 10.0


@dataclass
class HilRun:
    scenario: Scenario
    history: History
    result: ResultJson
    summary: dict[str, Any]
    runtime_exit_code: int | None
    runtime_log: list[str] = field(default_factory=list)


class HilError(RuntimeError):
    """The runtime did not start or stop as it should; the message carries its log tail."""


def _hil_scenario(scenario: Scenario, options: HilOptions) -> Scenario:
    return replace(
        scenario,
        position_tolerance_m=options.position_tolerance_m,
        heading_tolerance_deg=options.heading_tolerance_deg,
    )


def run_hil(scenario: Scenario, options: HilOptions | None = None) -> HilRun:
    """Fly ``scenario`` in real time: stub here, ``seadrone run`` in a child process."""
    opts = options or HilOptions()
    sc = _hil_scenario(scenario, opts)
    ctrl_cfg = parse_controller_config(sc.controller, sc.source)
    tmp: tempfile.TemporaryDirectory[str] | None = None
    if opts.log_dir:
        # Absolute: the runtime resolves relative paths against its config file's folder.
        work = Path(opts.log_dir).resolve()
        work.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="seadrone-hil-")
        work = Path(tmp.name)
    try:
        return _run_hil(sc, opts, ctrl_cfg.rest_speed_m_s, ctrl_cfg.rest_yaw_rate_deg_s, work)
    finally:
        if tmp is not None:
            tmp.cleanup()


def _run_hil(
    sc: Scenario,
    opts: HilOptions,
    rest_speed_m_s: float,
    rest_yaw_rate_deg_s: float,
    work: Path,
) -> HilRun:
    pair = open_pty_pair(work / "ttyHIL")
    transport = SerialLineEmulation(FdTransport(pair.master_fd, f"pty:{pair.path}"), opts.baud)
    stub = SitlStub(
        world_from_scenario(sc, opts.origin, opts.seed, opts.noise),
        transport,
        recommended_stub_settings(),
    )
    config_path, summary_path = work / "runtime.toml", work / "summary.json"
    summary_path.unlink(missing_ok=True)
    config = runtime_config_for_scenario(
        sc,
        pair.path,
        opts.baud,
        scenario_vessel_spec(sc, opts.vessel_spec),
        opts.origin,
        tlog_path=str(work / "runtime.tlog"),
        log_path=str(work / "runtime.jsonl"),
        loop_overrides={"deadline_s": opts.deadline_s} if opts.deadline_s else None,
        solver_backend=opts.solver_backend,
    )
    config_path.write_text(dump_toml(config))
    proc = subprocess.Popen(
        runtime_command(config_path, summary_path),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stderr is not None
    prioritise(proc.pid, opts.runtime_nice)
    out = LineCollector(proc.stderr)
    history = History()
    guidance = RouteGuidance.from_goal(
        (sc.start_state[0], sc.start_state[1]),
        [(w.x_m, w.y_m, w.speed_m_s) for w in sc.waypoints],
        sc.goal.yaw_rad,
        parse_controller_config(sc.controller, sc.source).guidance(),
    )
    reached, t_goal = False, None
    try:
        # Start the stub only when the runtime is up (solver loaded, link opening), so that
        # the scenario's time is not spent importing numpy; and its world (boat and traffic)
        # only when the runtime has engaged control: the scenario's t = 0 is the controller's
        # first step, as in `simulate`, and a boat that starts under way does not coast while
        # the runtime finds the vehicle and arms it.
        if out.wait_event("start", opts.startup_timeout_s) is None:
            raise HilError("runtime did not start:\n" + "\n".join(out.lines[-20:]))
        _serve_until_engaged(stub, out, proc, opts.startup_timeout_s)
        while stub.world_time_s < sc.duration_s - 1e-9 and proc.poll() is None:
            stub.run_for(RECORD_PERIOD_S)
            t = stub.world_time_s
            state = stub.truth_state
            obs_xy = np.array(stub.obstacle_positions()).reshape(-1, 2)
            cross = guidance.progress(state[0], state[1]).cross_track_m
            history.add(t, state, stub.thrust_n, 0.0, "solved", 0, cross, obs_xy)
            at_rest = (
                math.hypot(state[3], state[4]) <= rest_speed_m_s
                and abs(math.degrees(state[5])) <= rest_yaw_rate_deg_s
            )
            if within_goal(sc, state) and at_rest:
                reached, t_goal = True, t
                break
    finally:
        code = _stop_runtime(proc, stub, opts.stop_timeout_s)
        out.join(2.0)
        stub.stop()
        pair.close()
    # The truth next to the runtime's own logs (its JSON log has what it believed).
    write_csv_atomic(work / "truth.csv", history)
    summary: dict[str, Any] = {}
    with contextlib.suppress(OSError, json.JSONDecodeError):
        summary = json.loads(summary_path.read_text())
    extra: dict[str, Any] = {
        "mode": "hil",
        "baud": opts.baud,
        "latency_ms": summary.get("latency_ms"),
        "deadline_misses": summary.get("deadline_misses"),
        "deadline_s": summary.get("deadline_s"),
        "overruns": summary.get("overruns"),
        "solve_ms": summary.get("solve_ms"),
        "solver_failures": summary.get("solver_failures"),
        "steps": summary.get("steps"),
        "runtime_exit_code": code,
        "solver": summary.get("solver", opts.solver_backend),
        "stub_fence_breaches": stub.fence.breach_count if stub.fence.present else None,
    }
    result = result_json(sc, history, "hil", reached, t_goal, extra, traffic_free_times())
    return HilRun(sc, history, result, summary, code, out.lines)


#: How often the harness looks for the runtime's ``engaged`` event (stub seconds): the world
#: starts at most this late after the controller's first step.
ENGAGE_POLL_S = 0.02


def _serve_until_engaged(
    stub: SitlStub, out: LineCollector, proc: subprocess.Popen[str], timeout_s: float
) -> None:
    """Serve MAVLink with the world held until the runtime logs ``engaged``; then release."""
    stub.hold()
    deadline = time.monotonic() + timeout_s
    while out.wait_event("engaged", 0.0) is None:
        if proc.poll() is not None or time.monotonic() > deadline:
            raise HilError("runtime did not engage control:\n" + "\n".join(out.lines[-20:]))
        stub.run_for(ENGAGE_POLL_S)
    stub.release()


def _stop_runtime(proc: subprocess.Popen[str], stub: SitlStub, timeout_s: float) -> int | None:
    """SIGTERM the runtime while the stub keeps running (so its neutral and release are
    received), then wait; SIGKILL only if it does not go."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    while proc.poll() is None and time.monotonic() < deadline:
        stub.run_for(RECORD_PERIOD_S)
    if proc.poll() is None:
        proc.kill()
        proc.wait(timeout=timeout_s)
    # A little longer, so the last frames in the line are served before the stub stops.
    stub.run_for(0.2)
    return proc.returncode


def sitl_main(
    scenario: Scenario,
    transport: Transport,
    where: str,
    seed: int,
    noise: bool,
    origin: GeodeticOrigin,
    duration_s: float,
    settings: StubSettings,
) -> int:
    """``seadrone sitl``: serve the scenario's world until ``duration_s`` or SIGINT/SIGTERM."""
    stub = SitlStub(world_from_scenario(scenario, origin, seed, noise), transport, settings)
    print(f"stub: serving {where}", flush=True)

    def on_signal(_signum: int, _frame: Any) -> None:
        stub.request_stop()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        stub.run_for(duration_s if duration_s > 0.0 else math.inf)
    finally:
        stub.stop()
        for s, h in old.items():
            signal.signal(s, h)
    return 0


__all__ = [
    "DEFAULT_ORIGIN",
    "HilError",
    "HilOptions",
    "HilRun",
    "LineCollector",
    "SerialLineEmulation",
    "dump_toml",
    "prioritise",
    "recommended_stub_settings",
    "run_hil",
    "runtime_command",
    "runtime_config_for_scenario",
    "scenario_vessel_spec",
    "sitl_main",
    "world_from_scenario",
]
