"""The vehicle session: the blocking exchanges with the vehicle after each (re)connection,
in a thread of their own so they never stall the control loop."""

from __future__ import annotations

import logging
import threading

from seadrone.firmware_bridge.mavlink.ardupilot import RECOMMENDED_ARDUPILOT_PARAMS
from seadrone.firmware_bridge.mavlink.link import CommandRefused, Link, LinkError
from seadrone.firmware_bridge.mavlink.telemetry import DEFAULT_MESSAGE_RATES_HZ
from seadrone.runtime.service.config import RuntimeConfig
from seadrone.runtime.service.log import emit

# --- vehicle session: set-up after each (re)connection -------------------------------------


class VehicleSession:
    """Runs the blocking exchanges with the vehicle in its own thread.

    Each time the vehicle's heartbeat (re)appears: request the runtime's message rates,
    set (``apply_recommended_params``) or check the override timeout, and with ``sim_arm``
    switch to the configured mode and arm. ``ready`` is cleared when the vehicle is lost.
    Without ``sim_arm`` the vehicle's mode and arming are never touched.
    """

    def __init__(self, link: Link, config: RuntimeConfig, sim_arm: bool) -> None:
        self.link = link
        self.config = config
        self.sim_arm = sim_arm
        self.ready = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.setups = 0

    def start(self) -> VehicleSession:
        self._thread = self.link.clock.start_thread(self._run, "vehicle-session")
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self.link.clock.join(self._thread, 5.0)
            self._thread = None

    def _run(self) -> None:
        clock = self.link.clock  # every wait on the link's clock (simulated in lockstep)
        while not self._stop.is_set():
            if not self.link.vehicle().alive:
                self.ready.clear()
                clock.wait(self._stop, 0.05)
                continue
            if self.ready.is_set():
                clock.wait(self._stop, 0.1)
                continue
            try:
                self._setup()
            except LinkError as e:
                emit(logging.WARNING, "vehicle_setup", f"vehicle set-up failed: {e}", ok=False)
                clock.wait(self._stop, 1.0)
                continue
            self.setups += 1
            self.ready.set()

    def _setup(self) -> None:
        refused = []
        for message_id, rate_hz in DEFAULT_MESSAGE_RATES_HZ.items():
            try:
                self.link.set_message_interval(message_id, rate_hz)
            except CommandRefused:
                refused.append(message_id)  # telemetry staleness will say if it mattered
        params: dict[str, float] = {}
        if self.config.vehicle.apply_recommended_params:
            params = self.link.configure(RECOMMENDED_ARDUPILOT_PARAMS)
        else:
            params["RC_OVERRIDE_TIME"] = self.link.param_get("RC_OVERRIDE_TIME")
        override_time_s = params["RC_OVERRIDE_TIME"]
        emit(
            logging.INFO,
            "vehicle_setup",
            "vehicle set up",
            ok=True,
            rates_refused=refused,
            params=params,
        )
        if not 0.0 < override_time_s <= 1.0:
            # Not fatal (the vehicle's owner decides), but the failsafe after a runtime crash
            # is this timeout: say so loudly.
            emit(
                logging.WARNING,
                "vehicle_setup",
                f"RC_OVERRIDE_TIME is {override_time_s:g} s; 0.5 s is recommended",
                rc_override_time_s=override_time_s,
            )
        if self.sim_arm:
            status = self.link.vehicle()
            wanted = self.config.vehicle.custom_mode
            if status.custom_mode != wanted:
                self.link.set_mode(wanted)
            if not status.armed:
                self.link.arm()
            emit(logging.INFO, "sim_arm", "simulation: mode set and armed", mode=wanted)
