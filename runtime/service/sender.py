"""Always something on the wire: the override refreshed at the control period, even while a
control step overruns (issue 13 item 2).

::

    ControlLoop step ──► CommandSender.send_thrust / send_neutral (commander, under a lock)
                           │ records when, and the last solved plan (its thrust sequence)
    sender thread  ──────► wakes at last write + period·(1 + grace): nothing written since?
                           then it writes itself:
                             the last solved plan replayed at the current time, decayed
                             linearly to zero over ``fallback_horizon_s`` after that plan
                             was solved; after the horizon, neutral (``step_overrun``);
                             after a neutral from the loop, that neutral again

The thread runs on the loop's clock (``clock.start_thread``), so in lockstep it is scheduled
deterministically; an injected slow solve that waits on the clock lets it run meanwhile.
Every write goes through :class:`~...actuators.ThrustCommander` (``guard()``) and the
vehicle gate (link lost, disarmed, not in MANUAL give neutral), never a raw PWM.
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass

import numpy as np

from seadrone.firmware_bridge.mavlink.actuators import GuardedPwm, NeutralReason, ThrustCommander
from seadrone.firmware_bridge.mavlink.clock import Clock
from seadrone.firmware_bridge.mavlink.link import Link, LinkDownError
from seadrone.runtime.service.log import emit

#: The sender steps in once the loop is this fraction of a period late with its write.
GRACE_FRACTION = 0.25
#: At most one ``overrun`` log line per this many seconds (a starved CPU overruns often);
#: each line says how many overruns there were since the previous one.
OVERRUN_LOG_PERIOD_S = 10.0


@dataclass(frozen=True)
class HeldPlan:
    """The last solved plan: its thrust sequence from ``solved_s`` on, ``step_s`` apart."""

    thrusts_n: np.ndarray  # (N, 2)
    step_s: float
    solved_s: float


def decay(age_s: float, horizon_s: float) -> float:
    """The replay's weight ``age_s`` after the plan was solved: 1 → 0 over the horizon."""
    if not math.isfinite(age_s) or age_s >= horizon_s:
        return 0.0
    return max(0.0, 1.0 - max(0.0, age_s) / horizon_s)


def replay_thrust(held: HeldPlan, now_s: float, horizon_s: float) -> np.ndarray | None:
    """The held plan's thrust for ``now_s``, decayed; None once the horizon is over."""
    age_s = now_s - held.solved_s
    w = decay(age_s, horizon_s)
    if w <= 0.0 or len(held.thrusts_n) == 0:
        return None
    k = min(len(held.thrusts_n) - 1, max(0, int(age_s // held.step_s)))
    return np.asarray(held.thrusts_n[k], dtype=float) * w


class CommandSender:
    """The one place the loop and the refresher write overrides from (thread-safe)."""

    def __init__(
        self,
        commander: ThrustCommander,
        link: Link,
        clock: Clock,
        period_s: float,
        horizon_s: float,
    ) -> None:
        self.commander = commander
        self.link = link
        self.clock = clock
        self.period_s = period_s
        self.horizon_s = horizon_s
        self._lock = threading.RLock()
        self._last_write_s = -math.inf
        self._by_loop = True  # the last write was the loop's (not a refresh)
        self._held: HeldPlan | None = None
        self._neutral: NeutralReason | None = None  # the loop's last neutral, if it was one
        self._overrun = False
        self.overruns = 0  # overruns the sender covered (each: one or more refreshes)
        self._overruns_logged = 0
        self._overrun_logged_s = -math.inf
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.refreshes = 0  # writes by the sender thread
        self.replays = 0  # of which a decayed replay of the held plan
        self.overrun_neutrals = 0  # of which neutral because the horizon was over

    # --- what the loop calls ---------------------------------------------------------

    def hold(self, plan_thrusts_n: np.ndarray, step_s: float, solved_s: float) -> None:
        """The plan just solved: what a refresh replays if the next step does not finish."""
        with self._lock:
            self._held = HeldPlan(np.array(plan_thrusts_n, dtype=float), step_s, solved_s)

    def drop_hold(self) -> None:
        with self._lock:
            self._held = None

    def send_thrust(self, port_n: float, starboard_n: float, gate: object) -> GuardedPwm:
        with self._lock:
            pwm = self.commander.send_thrust(port_n, starboard_n, gate=gate)  # type: ignore[arg-type]
            self._wrote(by_loop=True, neutral=pwm.reason)
            return pwm

    def send_neutral(self, reason: NeutralReason) -> GuardedPwm:
        with self._lock:
            pwm = self.commander.send_neutral(reason)
            self._wrote(by_loop=True, neutral=reason)
            return pwm

    def _wrote(self, by_loop: bool, neutral: NeutralReason | None) -> None:
        self._last_write_s = self.clock.now_s()
        self._by_loop = by_loop
        if by_loop:
            self._neutral = neutral
            self._overrun = False

    # --- the refresher -----------------------------------------------------------------

    def start(self) -> None:
        if self._thread is None:
            self._stop.clear()
            self._thread = self.clock.start_thread(self._run, "override-sender")

    def stop(self) -> None:
        """Stop refreshing (before shutdown's neutral and release: nothing may follow them)."""
        self._stop.set()
        if self._thread is not None:
            self.clock.join(self._thread, 2.0)
            self._thread = None

    def _due_s(self) -> float:
        with self._lock:
            gap = self.period_s * (1.0 + GRACE_FRACTION) if self._by_loop else self.period_s
            return self._last_write_s + gap

    def _run(self) -> None:
        while not self._stop.is_set():
            due_s = self._due_s()
            if not math.isfinite(due_s):  # nothing written yet
                if self.clock.wait(self._stop, self.period_s):
                    return
                continue
            if self.clock.wait_until(due_s, self._stop):
                return
            with self._lock:
                if self.clock.now_s() < self._due_s() - 1e-9:
                    continue  # the loop wrote meanwhile
                try:
                    self._refresh()
                except LinkDownError:
                    self._last_write_s = self.clock.now_s()  # retried a period later
                    self._by_loop = False
                except Exception:  # never let the refresher die: the loop would be alone
                    logging.getLogger(__name__).exception("override refresh failed")
                    self._last_write_s = self.clock.now_s()
                    self._by_loop = False

    def _refresh(self) -> None:
        now_s = self.clock.now_s()
        if not self._overrun:
            self._overrun = True
            self.overruns += 1
            if now_s - self._overrun_logged_s >= OVERRUN_LOG_PERIOD_S:
                emit(
                    logging.WARNING,
                    "overrun",
                    "control step overran its period: the sender refreshes the override",
                    overruns=self.overruns - self._overruns_logged,
                    since_s=None
                    if math.isinf(self._overrun_logged_s)
                    else round(now_s - self._overrun_logged_s, 1),
                    horizon_s=self.horizon_s,
                )
                self._overrun_logged_s, self._overruns_logged = now_s, self.overruns
        self.refreshes += 1
        if self._neutral is not None:
            self.commander.send_neutral(self._neutral)
        else:
            thrust = replay_thrust(self._held, now_s, self.horizon_s) if self._held else None
            if thrust is None:
                self.overrun_neutrals += 1
                self.commander.send_neutral(NeutralReason.STEP_OVERRUN)
                self._neutral = NeutralReason.STEP_OVERRUN  # repeated until the loop writes
                emit(
                    logging.WARNING,
                    "neutral",
                    f"neutral thrust: {NeutralReason.STEP_OVERRUN.value}",
                    reason=NeutralReason.STEP_OVERRUN,
                    detail=f"no step finished within the {self.horizon_s:g} s fallback horizon",
                )
            else:
                self.replays += 1
                self.commander.send_thrust(
                    float(thrust[0]), float(thrust[1]), gate=self.link.vehicle(now_s)
                )
        self._last_write_s = now_s
        self._by_loop = False


__all__ = ["CommandSender", "HeldPlan", "decay", "replay_thrust"]
