"""The Pi's control loop (``seadrone run --config CONFIG.toml``): telemetry → MPC → thrusters.

::

    every control period (10 Hz), released on a fixed monotonic grid t0 + k·P:
        state   = telemetry.state(now)                 # GLOBAL_POSITION_INT + ATTITUDE → ENU
        vessels = traffic.vessels(now, state)          # AIS_VESSEL → Tracker → Vessel
        plan    = controller.step(state, t, vessels)   # guidance + planner + generated MPC
        commander.send_thrust(plan.thrust_n)           # guard() → RC_CHANNELS_OVERRIDE

Anything that is not a fresh, armed, MANUAL, solved step sends neutral thrust instead, with
the reason logged once when it changes (``NeutralReason``): stale telemetry (older than
``[safety] max_telemetry_age_s``), ``fallback_neutral`` from the solver, disarmed, wrong mode,
link lost, shutdown. A ``fallback_shifted`` plan is still sent (it is the last good plan,
shifted in time) and logged as a solver fallback.

Timing. Step k is released at ``t0 + k·P`` and must have put its override on the wire by
``t0 + (k+1)·P``; a step that ends later is a *deadline miss*, and the loop then skips to the
next grid point in the future (it never bursts to catch up, and never drifts: the grid is
fixed on the loop's clock). The clock is a constructor argument (``firmware_bridge/mavlink/
clock.py``): ``WallClock`` (``time.monotonic()``) on the boat, a ``LockstepClock`` in the
lockstep harness (``runtime/evaluation/lockstep.py``), where waiting for a release drives the
simulated world up to it and a step's computing (the solve) costs no simulated time.
``run()`` may be called again after it returned: it goes on on the same grid.
*Latency* is the time from the arrival of the
``GLOBAL_POSITION_INT`` the step used (the link thread's receive stamp) to the write of the
override it produced.

Threads: the link's I/O thread (decode, heartbeats, listeners), a :class:`VehicleSession`
thread (message rates, parameter check and, with ``--sim-arm`` only, arming and MANUAL
after each (re)connection: these wait for COMMAND_ACKs and must not stall the loop), and the
loop in the main thread, where SIGINT/SIGTERM/SIGHUP set the stop event (SIGHUP is a stop,
like SIGTERM: the logs are appended and rotated, there is nothing to reopen).

Missions (``[mission] source``). ``local``: the config's points. ``plan``: a QGroundControl
``.plan`` read at start. ``vehicle``: a :class:`MissionFeed` thread downloads the control
unit's mission (MISSION_REQUEST_LIST → COUNT → REQUEST_INT per item → ACK) once the vehicle
is there and then every ``poll_period_s``, at once too when a MISSION_ACK from the vehicle
to someone else (a ground station finishing an upload) is seen; a mission whose items
differ from the last one is a new version, and the loop then rebuilds the route from where
the boat is. Until there is a mission with a waypoint, neutral thrust goes out (reason
``no_mission``). While the vehicle session sets the vehicle up, the reason is
``vehicle_setup``. With ``vehicle``, progress goes back on the link:
MISSION_CURRENT (the target item, on change and at 1 Hz) and MISSION_ITEM_REACHED for every
item in order (a waypoint when the boat is within its acceptance radius or has passed it
along the route; other items when the leg after them starts). Events: ``mission``,
``mission_item``.

Logging: JSON lines through :mod:`logging` (:class:`JsonLinesFormatter`), formatted in the
thread that logs and written by a writer thread; the ``.tlog`` has its own writer thread. No
step waits for the disk: a writer that falls behind (a stalled disk) makes its bounded queue
drop records, counted in the summary's ``log`` and ``tlog``. One ``step`` record per period
at DEBUG, events at INFO/WARNING (``start``, ``link``, ``vehicle``,
``vehicle_setup``, ``sim_arm``, ``engaged``, ``neutral``, ``resumed``, ``solver``,
``deadline_miss``, ``goal``, ``shutdown``, ``summary``). The MAVLink ``.tlog`` is the link's
(``[link] tlog_path``).
"""

from __future__ import annotations

import logging
import math
import signal
import threading
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypedDict

import numpy as np

from seadrone.exit_codes import ExitCode
from seadrone.firmware_bridge.mavlink.actuators import GuardedPwm, NeutralReason, ThrustCommander
from seadrone.firmware_bridge.mavlink.clock import Clock
from seadrone.firmware_bridge.mavlink.link import Link, LinkDownError, VehicleStatus
from seadrone.firmware_bridge.mavlink.mission import (
    MissionItem,
    MissionProgress,
    MissionRoute,
    mission_route,
)
from seadrone.firmware_bridge.mavlink.perception import PerceptionInput
from seadrone.firmware_bridge.mavlink.telemetry import (
    StaleTelemetry,
    Telemetry,
    TelemetrySettings,
    VesselState,
)
from seadrone.firmware_bridge.vessel.frames import (
    body_velocity_from_ground,
    ground_velocity_from_body,
)
from seadrone.firmware_bridge.vessel.settings import SettingsError, write_json_atomic
from seadrone.runtime.control.controller import Controller
from seadrone.runtime.control.detour import NoDetour, reroute
from seadrone.runtime.control.hazard_files import HazardFeature, hazard_map
from seadrone.runtime.control.hazards import NO_HAZARDS, HazardMap
from seadrone.runtime.control.route import (
    Route,
    StartState,
    Waypoint,
    hazard_conflict,
    within_goal,
)
from seadrone.runtime.control.solver import MpcSolver, Plan, SolverStatus
from seadrone.runtime.control.state_filter import Plausibility
from seadrone.runtime.service.config import RuntimeConfig
from seadrone.runtime.service.feeds import (
    CurrentFeed,
    MissionFeed,
    Traffic,
    perception_summary,
    telemetry_pose,
)
from seadrone.runtime.service.log import (
    Samples,
    emit,
    jsonable,
    percentiles_ms,
    structured_logging,
)
from seadrone.runtime.service.notifier import ServiceNotifier, StopRequest
from seadrone.runtime.service.sender import CommandSender, decay
from seadrone.runtime.service.session import VehicleSession
from seadrone.runtime.service.world import FenceFeed, fence_features

log = logging.getLogger(__name__)

#: Percentiles are over the most recent steps (10 Hz × 200 000 ≈ 5.5 h); counts are totals.
_SAMPLES_KEPT = 200_000
#: A gap in control longer than this restarts the solver cold (``Controller.restart``): its
#: warm start no longer fits; the route's progress and the COLREG planner's roles stay.
_REENGAGE_RESET_S = 1.0
#: After the last neutral on shutdown, let the vehicle apply it before the channels go back.
_RELEASE_DELAY_S = 0.1


class StepRecord(TypedDict, total=False):
    """One ``step`` line of the log (DEBUG): the keys a reader of the log may find.

    Every step has ``step``, ``t_s``, ``late_ms``; an engaged step the state and the solve;
    a neutral step ``neutral`` and ``detail``. Units as in the names; ``state`` is the MPC's
    ``x, y, yaw, u, v, r`` (ENU, through the water) after plausibility and the current.
    """

    step: int
    t_s: float
    late_ms: float
    link_down: bool
    rejected: list[str]
    state: list[float]
    fix_xy: list[float]
    current_enu_m_s: list[float]
    status: SolverStatus
    iterations: int
    ipopt_fallback: bool
    solve_ms: float
    vessels: int
    thrust_n: list[float]
    pwm_us: list[int]
    latency_ms: float
    cross_track_m: float
    along_m: float
    remaining_m: float
    neutral: NeutralReason
    detail: str


@dataclass
class _ActiveMission:
    """The route being flown for a vehicle/plan mission and how far along it is."""

    version: int
    route: MissionRoute
    cum_m: list[float]  # arc length from the start to each waypoint
    progress: MissionProgress | None  # None: nothing reported (plan files)
    target: int = 0


# --- the loop ----------------------------------------------------------------------------


@dataclass
class LoopStats:
    steps: int = 0
    engaged_steps: int = 0
    deadline_misses: int = 0
    overruns: int = 0
    skipped_periods: int = 0
    solver_fallbacks: int = 0
    step_errors: int = 0
    link_down_steps: int = 0
    neutral_steps: Counter[str] = field(default_factory=Counter)
    latency_ms: Samples = field(default_factory=lambda: Samples(_SAMPLES_KEPT))
    solve_ms: Samples = field(default_factory=lambda: Samples(_SAMPLES_KEPT))
    release_late_ms: Samples = field(default_factory=lambda: Samples(_SAMPLES_KEPT))
    step_ms: Samples = field(default_factory=lambda: Samples(_SAMPLES_KEPT))


class _ControllerBuild:
    """``make()`` run once on a thread of ``clock`` (so that in lockstep it is scheduled on
    simulated time like the loop's other threads); ``done`` is set when it returned or
    raised."""

    def __init__(
        self,
        clock: Clock,
        make: Callable[[], Controller],
        start: StartState,
        origin: tuple[float, float],
    ) -> None:
        self.start = start
        self.origin = origin
        self.done = threading.Event()
        self.controller: Controller | None = None
        self.error: Exception | None = None
        self._make = make
        clock.start_thread(self._run, "controller-build")

    def _run(self) -> None:
        try:
            self.controller = self._make()
        except Exception as e:  # handed to the loop's step, which logs it and goes neutral
            self.error = e
        finally:
            self.done.set()


class ControlLoop:
    """The fixed-rate loop. ``run(stop)`` until the event is set; ``shutdown(reason)`` after.

    The route is built when control first engages (fresh state, vehicle armed and in the
    configured mode), from where the boat is then.
    """

    def __init__(
        self,
        config: RuntimeConfig,
        solver: MpcSolver,
        link: Link,
        telemetry: Telemetry,
        session: VehicleSession,
        notifier: ServiceNotifier | None = None,
        mission_feed: MissionFeed | None = None,
        clock: Clock | None = None,
        fence_feed: FenceFeed | None = None,
    ) -> None:
        self.config = config
        self.clock: Clock = clock or link.clock
        self.mission_feed = mission_feed
        # The static map (at the origin, once known) and the vehicle's fence: one HazardMap.
        self.fence_feed = fence_feed
        self.hazards: HazardMap = NO_HAZARDS
        self._static_features: list[HazardFeature] | None = None
        self._fence_version = -1
        self._route_conflict: str | None = None
        self.active_mission: _ActiveMission | None = None
        self._route_cache: tuple[int, MissionRoute] | None = None
        self.missions_flown = 0
        self.solver = solver
        self.link = link
        self.telemetry = telemetry
        self.session = session
        self.notifier = notifier or ServiceNotifier()
        self.commander = ThrustCommander(
            link,
            config.vehicle.profile,
            config.link.vehicle_system,
            config.link.vehicle_component,
        )
        perception = None
        if config.perception.component:  # the perception computer's detections (issue 15)
            perception = PerceptionInput(telemetry_pose(telemetry), config.perception)
            link.add_component_listener(config.perception.component, perception.update)
        self.traffic = Traffic(telemetry, config.safety.ais_max_age_s, perception, config.fusion)
        self.plausibility = Plausibility.for_profile(config.vehicle.profile, config.filter)
        self.position_filter = self.plausibility.position_filter
        self.current = CurrentFeed(config.current, config.vehicle.profile)
        self.period_s = config.controller.control_period_s
        self.fallback_horizon_s = config.safety.fallback_horizon_s
        # Every override goes out through the sender, which also refreshes it at the period
        # while a step overruns (runtime/service/sender.py).
        self.sender = CommandSender(
            self.commander, link, self.clock, self.period_s, self.fallback_horizon_s
        )
        self._solved_s = -math.inf  # when the last solved plan was computed
        self.stats = LoopStats()
        self.controller: Controller | None = None
        self._build: _ControllerBuild | None = None
        self.route: Route | None = None
        self._t0_s = 0.0
        self._grid_s: float | None = None  # release k is at _grid_s + k * period
        self._k = 0
        self._last_engaged_s = -math.inf
        self._neutral: NeutralReason | None = None
        self._solver_status = SolverStatus.SOLVED
        self._link_up: bool | None = None
        self._vehicle_alive: bool | None = None
        self._at_goal = False
        self._step_fix_s: float | None = None
        self._fix_waits_s: deque[float] = deque(maxlen=5)

    # --- schedule ----------------------------------------------------------------------

    def run(self, stop: threading.Event) -> LoopStats:
        period = self.period_s
        deadline_s = self.config.loop.deadline_s or period
        clock = self.clock
        if self._grid_s is None:
            self._t0_s = clock.now_s()
            self._grid_s, self._k = self._t0_s, 0
            self.notifier.ready(f"running at {1.0 / period:g} Hz")
        else:  # called again: go on at the latest grid point that is due (at once, late by
            # less than a period; skipping it would leave a period without a step)
            due = int(math.floor((clock.now_s() - self._grid_s) / period + 1e-9))
            self._k = max(self._k, due)
        self.sender.start()
        grid_s, k = self._grid_s, self._k
        while not stop.is_set():
            release_s = grid_s + k * period
            if clock.wait_until(release_s, stop):
                break
            start_s = clock.now_s()
            self._step_fix_s = None
            self._step(start_s, start_s - release_s)
            end_s = clock.now_s()
            self.stats.step_ms.append((end_s - start_s) * 1e3)
            self.notifier.watchdog(end_s)
            if end_s > release_s + deadline_s:
                self.stats.deadline_misses += 1
                emit(
                    logging.WARNING,
                    "deadline_miss",
                    "control step missed its deadline",
                    step=k,
                    late_ms=round((end_s - release_s - deadline_s) * 1e3, 3),
                    deadline_ms=round(deadline_s * 1e3, 3),
                )
            if end_s > release_s + period:
                # Overran its period: rejoin the grid at the next future point (no burst of
                # catch-up steps, no drift).
                next_k = int(math.floor((end_s - grid_s) / period)) + 1
                self.stats.overruns += 1
                self.stats.skipped_periods += next_k - k - 1
                k = next_k
            else:
                k += 1
            grid_s += self._phase_correction_s(release_s)
            self._grid_s, self._k = grid_s, k
        return self.stats

    def _phase_correction_s(self, release_s: float) -> float:
        """How far to move the grid so that releases fall just after a position fix arrives.

        The period never changes; the phase is slewed by at most ``phase_slew_ms`` per step
        towards ``fix + phase_offset_ms`` (the shorter way round), using the median of the
        last few fix-to-release delays so that one late frame does not move it. Without this
        a fix waits a random fraction of a period (up to 100 ms) before it is used.
        """
        cfg = self.config.loop
        if not cfg.align_to_telemetry or self._step_fix_s is None:
            return 0.0
        period = self.period_s
        waited_s = release_s - self._step_fix_s
        if not 0.0 <= waited_s < 2.0 * period:
            return 0.0  # an old fix (telemetry gap): nothing to align to
        self._fix_waits_s.append(waited_s)
        if len(self._fix_waits_s) < self._fix_waits_s.maxlen:  # type: ignore[operator]
            return 0.0
        waited = float(np.median(self._fix_waits_s))
        error_s = math.remainder(cfg.phase_offset_ms * 1e-3 - waited, period)
        if abs(error_s) <= cfg.phase_deadband_ms * 1e-3:
            return 0.0
        slew_s = cfg.phase_slew_ms * 1e-3
        self._fix_waits_s.clear()  # measure afresh after each move
        return max(-slew_s, min(slew_s, error_s))

    # --- one step -----------------------------------------------------------------------

    def _step(self, now_s: float, late_s: float) -> None:
        self.stats.steps += 1
        self.stats.release_late_ms.append(late_s * 1e3)
        record: StepRecord = {"step": self.stats.steps, "t_s": round(now_s - self._t0_s, 3)}
        record["late_ms"] = round(late_s * 1e3, 3)
        try:
            self._watch_link(now_s)
            self._control(now_s, late_s, record)
        except LinkDownError:
            # The transport is gone (device unplugged, pty closed): nothing can be sent; the
            # link reopens it by itself and the vehicle's override timeout stops the boat.
            self.stats.link_down_steps += 1
            record["link_down"] = True
        except Exception as e:  # never let one bad step end the loop with thrust applied
            self.stats.step_errors += 1
            log.exception("control step failed", extra={"event": "step_error", "fields": {}})
            self._send_neutral(NeutralReason.SOLVER_FAILURE, f"step error: {e}", record)
        emit(logging.DEBUG, "step", **record)

    def _watch_link(self, now_s: float) -> None:
        up = self.link.connected
        if up != self._link_up:
            s = self.link.stats()
            if self._link_up is not None or not up:
                emit(
                    logging.INFO if up else logging.WARNING,
                    "link",
                    "link up" if up else "link down",
                    up=up,
                    transport_opens=s.transport_opens,
                    transport_losses=s.transport_losses,
                    detail=s.last_error,
                )
            self._link_up = up
        alive = self.link.vehicle(now_s).alive
        if alive != self._vehicle_alive:
            if self._vehicle_alive is not None or alive:
                emit(
                    logging.INFO if alive else logging.WARNING,
                    "vehicle",
                    "vehicle found" if alive else "vehicle lost",
                    alive=alive,
                    vehicle_losses=self.link.stats().vehicle_losses,
                )
            self._vehicle_alive = alive

    def _gate(self, vehicle: VehicleStatus) -> tuple[NeutralReason, str] | None:
        if not self.link.connected:
            raise LinkDownError("transport closed")
        if not vehicle.alive:
            return NeutralReason.LINK_LOST, f"no heartbeat for {vehicle.heartbeat_age_s:.1f} s"
        if not self.session.ready.is_set():
            return NeutralReason.VEHICLE_SETUP, "vehicle set-up in progress"
        unsafe = self.session.unsafe
        if unsafe is not None:
            return NeutralReason.UNSAFE_PARAMS, unsafe
        misconfigured = self.session.misconfigured
        if misconfigured is not None:
            return NeutralReason.VEHICLE_CONFIG, misconfigured
        if self.config.world.fence_required:
            feed = self.fence_feed
            fence = feed.snapshot()[1] if feed is not None else None
            if fence is None or fence.empty:
                why = "the vehicle has no fence" if fence is not None else "not downloaded yet"
                if feed is not None and feed.error:
                    why = feed.error
                return NeutralReason.NO_FENCE, f"fence_required: {why}"
        if not vehicle.armed:
            return NeutralReason.DISARMED, "vehicle disarmed"
        if vehicle.custom_mode != self.config.vehicle.custom_mode:
            return (
                NeutralReason.WRONG_MODE,
                f"mode {vehicle.custom_mode}, need {self.config.vehicle.mode_name}",
            )
        return None

    def _control(self, now_s: float, late_s: float, record: StepRecord) -> None:
        vehicle = self.link.vehicle(now_s)
        gate = self._gate(vehicle)
        if gate is not None:
            self._send_neutral(*gate, record)
            return
        try:
            state = self.telemetry.state(now_s)
        except StaleTelemetry as e:
            self._send_neutral(NeutralReason.STALE_TELEMETRY, str(e), record)
            return
        if self._mission_unavailable(record):
            return
        self._update_hazards()
        controller = self._engage(state, now_s)
        if self._route_conflict is not None:
            self._send_neutral(NeutralReason.ROUTE_THROUGH_HAZARD, self._route_conflict, record)
            return
        if controller is None:
            self._send_neutral(NeutralReason.ENGAGING, "route and controller being built", record)
            return
        x = state.as_array()
        raw_xy = (float(x[0]), float(x[1]))
        fix_s = self._position_received_s(state, now_s)
        self._step_fix_s = fix_s
        # Plausibility before use (state_filter.py): a rejected fix, speed or yaw rate never
        # reaches the filter's correction, the current estimator or the guidance.
        verdict = self.plausibility.check(
            x, ground_velocity_from_body(x[3], x[4], x[2]), fix_s, now_s
        )
        if verdict.rejected:
            record["rejected"] = list(verdict.rejected)
        if verdict.new_streak:
            emit(logging.WARNING, "implausible", "; ".join(verdict.rejected), fix_s=fix_s)
        if verdict.neutral_reason is not None:
            self._send_neutral(NeutralReason.STALE_TELEMETRY, verdict.neutral_reason, record)
            return
        ground_enu_m_s = verdict.ground_enu_m_s
        current_enu_m_s = self.current.update(
            state, raw_xy if verdict.fix_used else None, ground_enu_m_s, fix_s
        )
        x[0], x[1] = verdict.xy_m
        x[5] = verdict.r_rad_s
        # The MPC's u, v are through the water: over ground less the current.
        x[3], x[4] = body_velocity_from_ground(ground_enu_m_s, x[2], current_enu_m_s)
        vessels = self.traffic.vessels(
            now_s, (float(x[0]), float(x[1])), self.solver.slots, float(x[2])
        )
        self.solver.set_deadline(self.clock.solve_deadline_s(self._solve_deadline_s(now_s, late_s)))
        plan = controller.step(x, now_s - self._t0_s, vessels, current_enu_m_s)
        self._note_solver(plan)
        self.stats.solve_ms.append(plan.solve_ms)
        record.update(
            {
                "state": [round(float(v), 4) for v in x],
                "fix_xy": [round(v, 3) for v in raw_xy],
                "current_enu_m_s": [round(float(c), 3) for c in current_enu_m_s],
                "status": plan.status,
                "iterations": plan.iterations,
                "ipopt_fallback": plan.fallback_to_ipopt,
                "solve_ms": round(plan.solve_ms, 3),
                "vessels": len(vessels),
            }
        )
        thrust_n = plan.thrust_n
        computed_s = self.clock.now_s() - now_s  # > 0 only when the step itself overran
        if plan.ok:
            self._solved_s = now_s
            self.sender.hold(plan.thrusts_n, self.solver.step_s, now_s)
        elif plan.status == SolverStatus.FALLBACK_SHIFTED:
            # The solver's shifted replay, bounded and decaying: at most the fallback horizon
            # after the last solved plan (the solver itself would replay its whole horizon).
            thrust_n = plan.thrust_n * decay(now_s - self._solved_s, self.fallback_horizon_s)
        if plan.status == SolverStatus.FALLBACK_NEUTRAL:
            pwm = self._send_neutral(NeutralReason.SOLVER_FAILURE, plan.reason, record)
        elif plan.status == SolverStatus.FALLBACK_SHIFTED and now_s - self._solved_s >= (
            self.fallback_horizon_s
        ):
            pwm = self._send_neutral(
                NeutralReason.SOLVER_FAILURE,
                f"{plan.reason}; no solved plan for {now_s - self._solved_s:.2f} s "
                f"(fallback horizon {self.fallback_horizon_s:g} s)",
                record,
            )
        elif computed_s >= self.fallback_horizon_s:
            pwm = self._send_neutral(
                NeutralReason.STEP_OVERRUN,
                f"the step took {computed_s:.2f} s (fallback horizon "
                f"{self.fallback_horizon_s:g} s): its plan is for a boat that has moved",
                record,
            )
        else:
            pwm = self.sender.send_thrust(float(thrust_n[0]), float(thrust_n[1]), gate=vehicle)
            self._note_neutral(pwm.reason, pwm.detail)
            record["thrust_n"] = [round(float(v), 2) for v in thrust_n]
            if not pwm.neutral:
                self.current.applied(thrust_n)
        sent_s = self.clock.now_s()
        # The command is out: the real-time-iteration backend linearises for the next step
        # now, off the latency path (a no-op for the other backends).
        controller.prepare()
        self.stats.engaged_steps += 1
        latency_ms = (sent_s - fix_s) * 1e3
        self.stats.latency_ms.append(latency_ms)
        record.update(
            {"pwm_us": [pwm.port_us, pwm.starboard_us], "latency_ms": round(latency_ms, 3)}
        )
        # Path errors, for the log (after the command: off the latency path). The along-track
        # position is the boat's own projection, which the reference starts from.
        prog = controller.guidance.progress(float(x[0]), float(x[1]))
        record.update(
            {
                "cross_track_m": round(prog.cross_track_m, 3),
                "along_m": round(prog.along_m, 2),
                "remaining_m": round(prog.remaining_m, 2),
            }
        )
        self._note_goal(controller, x)
        self._note_mission(controller, x, now_s)

    def _update_hazards(self) -> None:
        """The map file (ENU at the origin, once) and the fence (at each new version) -> the
        controller's :class:`HazardMap`; a fence that changed re-checks the route."""
        origin = self.telemetry.origin
        if origin is None:
            return
        world = self.config.world
        if self._static_features is None:
            self._static_features = world.static_features(origin)
            self._fence_version = -1
        version, fence = self.fence_feed.snapshot() if self.fence_feed else (0, None)
        if version == self._fence_version:
            return
        self._fence_version = version
        features = list(self._static_features)
        if fence is not None:
            features += fence_features(fence, origin, "vehicle fence")
        try:
            self.hazards = hazard_map(features, world.clearance_m, "vehicle fence")
        except SettingsError as e:
            emit(logging.WARNING, "hazards", f"hazard map not usable: {e}", ok=False)
            return
        emit(
            logging.INFO,
            "hazards",
            f"hazard map: {len(self.hazards.keep_out)} keep-out polygons, "
            f"{'an' if self.hazards.keep_in is not None else 'no'} inclusion fence",
            fence_version=version,
            names=list(self.hazards.names),
        )
        if self.controller is not None:
            self.controller.hazards = self.hazards  # a new fence: the MPC keeps out of it now
        if self.route is not None:
            self._check_route(self.route)

    def _route_round_hazards(self, route: Route) -> Route:
        """The route as engaged: a leg through a hazard rerouted round it
        (``detour.reroute``; an item mission's waypoints keep their arc lengths along the
        new route, for its progress), or refused (neutral, one log) when there is no way."""
        try:
            got = reroute(route, self.hazards, self.config.vehicle.profile.hull_radius_m)
        except NoDetour as e:
            self._note_route_conflict(str(e))
            return route
        if got.legs:
            emit(
                logging.INFO,
                "hazards",
                f"route rerouted round the hazards: {got.describe()}",
                route=[[round(w.x_m, 2), round(w.y_m, 2)] for w in got.route.waypoints],
            )
            if self.active_mission is not None:
                self.active_mission.cum_m = got.arc_lengths_m()
        self._check_route(got.route)
        return got.route

    def _check_route(self, route: Route) -> None:
        """A route through a hazard (or out of the fence) is not driven: neutral, one log.
        Under way (a fence that changed) it is not rerouted: the boat is somewhere along it."""
        why = hazard_conflict(route, self.hazards, self.config.vehicle.profile.hull_radius_m)
        self._note_route_conflict(why)

    def _note_route_conflict(self, why: str | None) -> None:
        if why != self._route_conflict:
            if why is not None:
                emit(logging.WARNING, "hazards", f"route refused: {why}", ok=False)
            elif self._route_conflict is not None:
                emit(logging.INFO, "hazards", "route clear of the hazards again", ok=True)
        self._route_conflict = why

    def _solve_deadline_s(self, now_s: float, late_s: float) -> float:
        """When the solve must stop: the step's deadline after its release, less the margin
        the rest of the step needs (the time left in the period, not a fixed CPU limit)."""
        loop = self.config.loop
        release_s = now_s - late_s
        return release_s + (loop.deadline_s or self.period_s) - loop.solve_margin_ms * 1e-3

    @staticmethod
    def _position_received_s(state: VesselState, now_s: float) -> float:
        """When the fix in ``state`` arrived, as of the step that started at ``now_s``.

        The fix read with the state, not the newest one: a fix that arrives while the step
        runs (engaging builds the route and the controller) belongs to the next step. One
        that came in between the step's start and the read is as of now (age 0): the filter
        would take it for a future-stamped, implausible fix."""
        fix_s = state.received_s if state.position_received_s is None else state.position_received_s
        return min(fix_s, now_s)

    # --- missions as items (vehicle, plan) ------------------------------------------------

    def _mission_items(self) -> tuple[int, tuple[MissionItem, ...]] | None:
        """(version, items) for item missions; None for a local mission."""
        m = self.config.mission
        if m.source == "plan":
            return 1, m.plan_items
        if m.source == "vehicle" and self.mission_feed is not None:
            return self.mission_feed.snapshot()
        return None

    def _route(self, version: int, items: tuple[MissionItem, ...]) -> MissionRoute:
        """The items as a route at the telemetry's origin (cached per version)."""
        cached = self._route_cache
        if cached is not None and cached[0] == version:
            return cached[1]
        origin = self.telemetry.origin
        assert origin is not None  # a fresh state implies an origin
        m = self.config.mission
        route = mission_route(items, origin, m.skip_home, m.acceptance_radius_m)
        self._route_cache = (version, route)
        return route

    def _mission_unavailable(self, record: StepRecord) -> bool:
        """True (neutral sent) while an item mission has no waypoint to fly; a new version
        drops the current route so that :meth:`_engage` builds it from here."""
        got = self._mission_items()
        if got is None:
            return False
        version, items = got
        active = self.active_mission
        if active is not None and active.version != version:
            emit(
                logging.INFO,
                "mission",
                f"mission changed (v{active.version} -> v{version}): route restarts here",
                version=version,
            )
            self.controller = None
            self._build = None  # one in flight is for the old mission: its result is dropped
            self.active_mission = None
        if version == 0:
            self._send_neutral(NeutralReason.NO_MISSION, "no mission from the vehicle yet", record)
            return True
        if not self._route(version, items).waypoints:
            self._send_neutral(NeutralReason.NO_MISSION, "no mission: no waypoint in it", record)
            return True
        return False

    def _start_item_mission(self, start: StartState, now_s: float) -> Route:
        got = self._mission_items()
        assert got is not None
        version, items = got
        m = self.config.mission
        route = self._route(version, items)
        waypoints = [Waypoint(w.x_m, w.y_m, w.speed_m_s) for w in route.waypoints]
        cum, prev, total = [], (start[0], start[1]), 0.0
        for w in route.waypoints:
            total += math.hypot(w.x_m - prev[0], w.y_m - prev[1])
            cum.append(total)
            prev = (w.x_m, w.y_m)
        progress = MissionProgress(self.link, route) if m.source == "vehicle" else None
        self.active_mission = _ActiveMission(version, route, cum, progress)
        self.missions_flown += 1
        if progress is not None:
            progress.start(now_s)
        emit(
            logging.INFO,
            "mission",
            f"flying {m.source} mission v{version}: {len(route.waypoints)} waypoints",
            version=version,
            source=m.source,
            waypoints=[w.seq for w in route.waypoints],
            ignored=list(route.ignored),
        )
        return self.config.route(start, waypoints)

    def _note_mission(self, controller: Controller, x: np.ndarray, now_s: float) -> None:
        a = self.active_mission
        if a is None:
            return
        wps = a.route.waypoints
        reached = a.target - 1
        along_m = controller.guidance.progress(float(x[0]), float(x[1])).along_m
        for i in range(a.target, len(wps)):
            w = wps[i]
            near = math.hypot(float(x[0]) - w.x_m, float(x[1]) - w.y_m) <= w.acceptance_radius_m
            passed = i < len(wps) - 1 and along_m >= a.cum_m[i] - w.acceptance_radius_m
            if near or passed:
                reached = i
        if reached >= a.target:
            for i in range(a.target, reached + 1):
                emit(logging.INFO, "mission_item", "waypoint reached", seq=wps[i].seq, index=i)
            a.target = reached + 1
            if a.progress is not None:
                a.progress.waypoint_reached(reached, now_s)
        if a.progress is not None:
            a.progress.tick(now_s)

    def _engage(self, state: VesselState, now_s: float) -> Controller | None:
        """The controller for this step; None while it is being built.

        The route is made here, on the loop's thread (the mission's bookkeeping lives
        here); the controller for it is built on a thread of the loop's clock, because on a
        long survey that takes longer than a period (the guidance's path and speed profile:
        ~50 ms for 69 waypoints here, a few times that on a Pi) and the step must end on time.
        Meanwhile the steps send neutral (``ENGAGING``): the boat is at rest, just armed."""
        if self.controller is None:
            if self._build is None:
                self._start_build(state, now_s)
                return None
            build = self._build
            if not build.done.is_set():
                return None
            self._build = None
            if build.error is not None:
                raise build.error  # a step error: neutral and logged; the next step retries
            assert build.controller is not None
            self.controller = build.controller
            self.controller.hazards = self.hazards  # the map may have changed meanwhile
            assert self.route is not None
            emit(
                logging.INFO,
                "engaged",
                "control engaged: route built from the current position",
                start=[round(v, 3) for v in build.start],
                route=[[w.x_m, w.y_m] for w in self.route.waypoints],
                origin=list(build.origin),
            )
        elif now_s - self._last_engaged_s > _REENGAGE_RESET_S:
            # Back after a pause: the solver restarts cold and the previous thrust is
            # forgotten (both describe a boat that has since drifted); the route's progress
            # and the COLREG planner's held roles and latched sides stay.
            self.controller.restart()
            emit(
                logging.INFO, "engaged", "control re-engaged", paused_s=now_s - self._last_engaged_s
            )
        self._last_engaged_s = now_s
        return self.controller

    def _start_build(self, state: VesselState, now_s: float) -> None:
        origin = self.telemetry.origin
        assert origin is not None  # a fresh state implies an origin
        start: StartState = (
            state.x_m,
            state.y_m,
            state.yaw_rad,
            state.u_m_s,
            state.v_m_s,
            state.r_rad_s,
        )
        if self._mission_items() is not None:
            route = self._start_item_mission(start, now_s)
        else:
            route = self.config.mission_route(start, origin)
        self.route = route = self._route_round_hazards(route)
        self.solver.reset()
        profile, settings, hazards = (
            self.config.vehicle.profile,
            self.config.controller,
            self.hazards,
        )

        def make() -> Controller:
            return Controller.for_route(route, profile, self.solver, settings, hazards=hazards)

        self._build = _ControllerBuild(
            self.clock, make, start, (origin.latitude_deg, origin.longitude_deg)
        )

    # --- bookkeeping --------------------------------------------------------------------

    def _send_neutral(self, reason: NeutralReason, detail: str, record: StepRecord) -> GuardedPwm:
        pwm = self.sender.send_neutral(reason)
        self.current.applied((0.0, 0.0))
        self._note_neutral(reason, detail)
        record.update(
            {"neutral": reason, "detail": detail, "pwm_us": [pwm.port_us, pwm.starboard_us]}
        )
        return pwm

    def _note_neutral(self, reason: NeutralReason | None, detail: str) -> None:
        if reason is not None:
            self.stats.neutral_steps[reason.name.lower()] += 1
        if reason == self._neutral:
            return
        if reason is None:
            emit(logging.INFO, "resumed", "thrust commands resumed", after=self._neutral)
            self.notifier.status("controlling")
        else:
            emit(
                logging.WARNING,
                "neutral",
                f"neutral thrust: {reason.value}",
                reason=reason,
                detail=detail,
            )
            self.notifier.status(f"neutral: {reason.value}")
        self._neutral = reason

    def _note_solver(self, plan: Plan) -> None:
        if not plan.ok:
            self.stats.solver_fallbacks += 1
        if plan.status != self._solver_status:
            emit(
                logging.INFO if plan.ok else logging.WARNING,
                "solver",
                f"solver {plan.status}",
                status=plan.status,
                reason=plan.reason,
                solve_ms=round(plan.solve_ms, 3),
            )
            self._solver_status = plan.status

    def _note_goal(self, controller: Controller, x: np.ndarray) -> None:
        assert self.route is not None
        at_goal = within_goal(self.route, x) and controller.at_rest(x)
        if at_goal != self._at_goal:
            emit(
                logging.INFO,
                "goal",
                "goal reached (as measured)" if at_goal else "left the goal",
                reached=at_goal,
                state=[round(float(v), 3) for v in x],
            )
            self._at_goal = at_goal

    # --- shutdown --------------------------------------------------------------------------

    def shutdown(self, reason: str) -> None:
        """Neutral thrust, then hand channels 1 and 3 back to the radio; both logged."""
        self.notifier.stopping(reason)
        sent_neutral = released = False
        self.sender.stop()  # nothing may follow the neutral and the release
        try:
            self.commander.send_neutral(NeutralReason.SHUTDOWN)
            sent_neutral = True
            self.clock.sleep(_RELEASE_DELAY_S)
            self.commander.release()
            released = True
        except LinkDownError as e:
            emit(
                logging.WARNING,
                "shutdown",
                f"link down at shutdown ({e}): the vehicle's RC_OVERRIDE_TIME stops the boat",
            )
        emit(
            logging.INFO,
            "shutdown",
            f"shutdown: {reason}",
            reason=reason,
            neutral_sent=sent_neutral,
            released=released,
        )

    def _mission_summary(self) -> dict[str, Any]:
        a = self.active_mission
        out: dict[str, Any] = {
            "source": self.config.mission.source,
            "routes_started": self.missions_flown,
        }
        if a is not None:
            out.update(
                version=a.version,
                waypoints_reached=a.target,
                waypoints=len(a.route.waypoints),
                items_reported=list(a.progress.reached) if a.progress is not None else [],
            )
        if self.mission_feed is not None:
            out.update(
                downloads=self.mission_feed.downloads, download_failures=self.mission_feed.failures
            )
        return out

    def summary(self, exit_reason: str, log_counts: dict[str, int] | None = None) -> dict[str, Any]:
        """The run's figures; ``log_counts`` are the step log's (:class:`LogWriters`), when
        the caller installed it. What the disk did not take is counted here: the writers
        drop rather than make a step wait."""
        s = self.stats
        ls = self.link.stats()
        return {
            "config": self.config.name,
            "solver": self.solver.backend,
            "exit_reason": exit_reason,
            "steps": s.steps,
            "engaged_steps": s.engaged_steps,
            "deadline_misses": s.deadline_misses,
            "deadline_s": self.config.loop.deadline_s or self.period_s,
            "overruns": s.overruns,
            "skipped_periods": s.skipped_periods,
            "period_s": self.period_s,
            "latency_ms": percentiles_ms(s.latency_ms.values()),
            "solve_ms": percentiles_ms(s.solve_ms.values()),
            "step_ms": percentiles_ms(s.step_ms.values()),
            "release_late_ms": percentiles_ms(s.release_late_ms.values()),
            "solver_failures": s.solver_fallbacks,
            "step_errors": s.step_errors,
            "neutral_steps": dict(s.neutral_steps),
            "link_down_steps": s.link_down_steps,
            "override_refreshes": self.sender.refreshes,
            "overruns_covered": self.sender.overruns,
            "overrun_replays": self.sender.replays,
            "overrun_neutrals": self.sender.overrun_neutrals,
            "vehicle_setups": self.session.setups,
            "vehicle_reboots": self.session.reboots,
            "param_checks": self.session.param_checks,
            "mission": self._mission_summary(),
            "current": self.current.summary(),
            "perception": perception_summary(self.traffic),
            "implausible": self.plausibility.summary(),
            "link": {
                "transport_opens": ls.transport_opens,
                "transport_losses": ls.transport_losses,
                "vehicle_losses": ls.vehicle_losses,
                "frames_received": ls.frames_received,
                "frames_sent": ls.frames_sent,
                "bad_frames": ls.bad_frames,
                "foreign_frames": ls.foreign_frames,
                "impostor_frames": ls.impostor_frames,
                "dropped_writes": ls.dropped_writes,
            },
            "log": log_counts,
            "tlog": self.link.tlog_counts(),
        }


# --- the process -------------------------------------------------------------------------


def run_runtime(
    config: RuntimeConfig,
    sim_arm: bool = False,
    summary_path: str | Path | None = None,
    stop: threading.Event | None = None,
) -> int:
    """``seadrone run``: load the solver, open the link, run the loop until SIGINT/SIGTERM
    (or ``stop``; SIGHUP is handled as SIGTERM), then neutral, release, close. Returns the
    exit code (0 after a clean stop).

    Raises ``SolverLoadError`` (the CLI's exit 3) before anything is sent.
    """

    request = StopRequest(stop or threading.Event())
    with structured_logging(
        config.log.path, config.log.file_level, config.log.stderr_level
    ) as logs:
        solver = MpcSolver.load(
            config.vehicle.profile,
            weights=config.controller.weights or None,
            backend=config.solver.backend,
        )
        previous: dict[signal.Signals, Any] = {}
        if threading.current_thread() is threading.main_thread():
            # SIGHUP (a closed terminal, ``systemctl kill -s HUP``) stops like SIGTERM: the
            # logs are appended per run and rotated by size (log.py), so there is nothing to
            # reopen, and a controller that went on unattended after a hang-up would surprise.
            for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
                previous[sig] = signal.signal(sig, request.handler)
        link = Link(config.link)
        s = config.safety
        telemetry = Telemetry(
            TelemetrySettings(
                origin=config.origin,
                max_position_age_s=s.max_telemetry_age_s,
                max_attitude_age_s=s.max_telemetry_age_s,
                max_local_age_s=s.max_telemetry_age_s,
            )
        )
        link.add_listener(telemetry.update)
        session = VehicleSession(link, config, sim_arm)
        feed = MissionFeed(link, config) if config.mission.source == "vehicle" else None
        fence = FenceFeed.for_config(link, config.world)
        loop = ControlLoop(
            config, solver, link, telemetry, session, mission_feed=feed, fence_feed=fence
        )
        emit(
            logging.INFO,
            "start",
            "runtime started",
            config=config.source,
            endpoint=config.link.endpoint,
            baud=config.link.baud,
            profile=config.vehicle.profile.name,
            solver=solver.backend,
            sim_arm=sim_arm,
            period_s=loop.period_s,
            tlog=config.link.tlog_path,
            sdnotify=loop.notifier.available,
        )
        try:
            link.open()
            session.start()
            if feed is not None:
                feed.start()
            if fence is not None:
                fence.start()
            try:
                loop.run(request.event)
            except BaseException as e:
                loop.shutdown(f"error: {e!r}")
                raise
            reason = request.reason or "stop requested"
            loop.shutdown(reason)
        finally:
            if feed is not None:
                feed.stop()
            if fence is not None:
                fence.stop()
            session.stop()
            link.close()
            for sig, old in previous.items():
                signal.signal(sig, old)
        summary = loop.summary(reason, logs.counts())
        emit(logging.INFO, "summary", "run summary", **summary)
        if summary_path:
            write_json_atomic(summary_path, jsonable(summary))
    return ExitCode.OK


__all__ = [
    "ControlLoop",
    "LoopStats",
    "run_runtime",
]
