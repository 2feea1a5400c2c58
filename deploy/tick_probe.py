#!/usr/bin/env python3
"""Replay the control loop's per-tick work without a clock, so an instruction counter can
measure it (`make pi-instructions`: callgrind in the arm64 root, deploy/README.md).

    tick_probe.py record SCENARIO.toml --out ticks.json [--vessel wamv] [--seconds 40]
    tick_probe.py replay ticks.json [--ticks N] [--backend ipopt|sqp|rti]

``record`` (any machine, casadi-free) closes the loop through an in-process SITL stub ticked
as fast as it computes and stores, for every 0.1 s control period, the bytes the vehicle
sent in it. ``replay`` feeds the first ``--ticks`` of them to what runs on the Pi in a
period: MAVLink decode, telemetry → state, position filter, AIS tracker, guidance, COLREG
planner, solver, thrust guard, RC_OVERRIDE encode and the RTI preparation. It leaves out
what a clock adds (thread wake-ups, serial syscalls, journal writes), so a count of it is
a lower bound on the loop's work; the README says by how much on x86-64.

Replaying the bytes of a recorded closed loop keeps the solver on a realistic trajectory
(warm starts, an obstacle ahead) and excludes the stub's own work, which on a boat is the
control unit's. Two replays of different length give the per-tick cost by difference,
which cancels start-up (imports, library load, the cold first solve).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

from seadrone.firmware_bridge.mavlink.actuators import NeutralReason, ThrustCommander
from seadrone.firmware_bridge.mavlink.ardupilot import RoverMode
from seadrone.firmware_bridge.mavlink.codec import Codec, Message, mavlink2
from seadrone.firmware_bridge.mavlink.link import LinkSettings, companion_heartbeat
from seadrone.firmware_bridge.mavlink.telemetry import (
    DEFAULT_MESSAGE_RATES_HZ,
    StaleTelemetry,
    Telemetry,
)
from seadrone.firmware_bridge.mavlink.transport import MemoryTransport
from seadrone.firmware_bridge.sitl.stub import SitlStub
from seadrone.firmware_bridge.vessel.frames import ground_velocity_from_body
from seadrone.runtime.control.controller import Controller
from seadrone.runtime.control.solver import MpcSolver
from seadrone.runtime.control.solver_types import BACKENDS
from seadrone.runtime.control.state_filter import PositionFilter
from seadrone.runtime.evaluation.hil import recommended_stub_settings, world_from_scenario
from seadrone.runtime.evaluation.scenario import Scenario, load_scenario, with_vessel
from seadrone.runtime.evaluation.simulate import controller_config
from seadrone.runtime.service.feeds import Traffic

CONTROL_PERIOD_S = 0.1
TRAFFIC_MAX_AGE_S = 10.0
FORMAT = "seadrone-tick-probe/1"


class _Outbox:
    """What the runtime would write to the serial line, kept as bytes."""

    def __init__(self, codec: Codec) -> None:
        self.codec = codec
        self.data = bytearray()

    def send(self, msg: Message) -> bool:
        self.data += self.codec.encode(msg)
        return True


@dataclass
class OnboardTick:
    """The Pi's share of one control period, in the order the loop does it."""

    scenario: Scenario
    solver: MpcSolver
    codec: Codec = field(init=False)
    telemetry: Telemetry = field(default_factory=Telemetry)
    position_filter: PositionFilter = field(default_factory=PositionFilter)
    controller: Controller | None = None

    def __post_init__(self) -> None:
        link = LinkSettings(endpoint="memory")
        self.codec = Codec(link.source_system, link.source_component)
        self.outbox = _Outbox(self.codec)
        self.commander = ThrustCommander(self.outbox, self.scenario.profile)
        self.traffic = Traffic(self.telemetry, TRAFFIC_MAX_AGE_S)

    def __call__(self, received: bytes, now_s: float) -> bytes:
        for msg in self.codec.decode(received):
            self.telemetry.update(msg, now_s)
        try:
            state = self.telemetry.state(now_s)
        except StaleTelemetry:
            self.commander.send_neutral(NeutralReason.STALE_TELEMETRY)
            return self._take()
        x = state.as_array()
        if self.controller is None:
            self.controller = Controller.for_route(
                self.scenario.route,
                self.scenario.profile,
                self.solver,
                controller_config(self.scenario),
            )
        x[0], x[1] = self.position_filter.update(
            x[0], x[1], ground_velocity_from_body(x[3], x[4], x[2]), state.received_s, now_s
        )
        vessels = self.traffic.vessels(now_s, (state.x_m, state.y_m), self.solver.slots)
        plan = self.controller.step(x, now_s, vessels)
        self.commander.send_thrust(float(plan.thrust_n[0]), float(plan.thrust_n[1]))
        self.controller.prepare()
        return self._take()

    def _take(self) -> bytes:
        data, self.outbox.data = bytes(self.outbox.data), bytearray()
        return data


def _vehicle_setup(codec: Codec, system_id: int) -> bytes:
    """The loop's vehicle session: its telemetry rates, MANUAL, armed."""
    rates = b"".join(
        codec.encode(
            mavlink2.MAVLink_command_long_message(
                system_id,
                1,
                mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                0,
                msg_id,
                1e6 / rate_hz,
                0,
                0,
                0,
                0,
                0,
            )
        )
        for msg_id, rate_hz in DEFAULT_MESSAGE_RATES_HZ.items()
    )
    arm = mavlink2.MAVLink_command_long_message(
        system_id, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
    )
    mode = mavlink2.MAVLink_set_mode_message(
        system_id, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(RoverMode.MANUAL)
    )
    return rates + codec.encode(mode) + codec.encode(arm)


def record(scenario: Scenario, seconds: float, backend: str) -> dict[str, object]:
    solver = MpcSolver.load(scenario.profile, backend=backend)
    onboard = OnboardTick(scenario, solver)
    line = MemoryTransport()
    stub = SitlStub(world_from_scenario(scenario, seed=1), line, recommended_stub_settings())
    physics_per_tick = round(CONTROL_PERIOD_S / stub.settings.physics_step_s)
    line.inbox += onboard.codec.encode(companion_heartbeat())
    line.inbox += _vehicle_setup(onboard.codec, stub.system_id)
    ticks: list[str] = []
    for k in range(round(seconds / CONTROL_PERIOD_S)):
        for _ in range(physics_per_tick):
            stub.tick()
        received = line.take_sent()
        ticks.append(received.hex())
        now_s = (k + 1) * CONTROL_PERIOD_S
        line.inbox += onboard(received, now_s)
        if k % round(1.0 / CONTROL_PERIOD_S) == 0:
            line.inbox += onboard.codec.encode(companion_heartbeat())
    xy = stub.truth_state[:2]
    goal = (scenario.goal.x_m, scenario.goal.y_m)
    return {
        "format": FORMAT,
        "scenario": str(scenario.source),
        "vessel": scenario.profile.name,
        "backend": backend,
        "control_period_s": CONTROL_PERIOD_S,
        "armed": stub.armed,
        "final_goal_distance_m": round(math.dist(xy, goal), 3),
        "ticks": ticks,
    }


def replay(frames: list[str], ticks: int, backend: str, scenario: Scenario) -> int:
    """The onboard work of the first ``ticks`` periods; returns the bytes it would send."""
    solver = MpcSolver.load(scenario.profile, backend=backend)
    onboard = OnboardTick(scenario, solver)
    sent = 0
    for k, hex_bytes in enumerate(frames[:ticks]):
        sent += len(onboard(bytes.fromhex(hex_bytes), (k + 1) * CONTROL_PERIOD_S))
    return sent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="close the loop through an in-process stub")
    rec.add_argument("scenario")
    rec.add_argument("--out", required=True)
    rec.add_argument("--vessel", default=None, help="profile override (default: the scenario's)")
    rec.add_argument("--seconds", type=float, default=40.0)
    rec.add_argument("--backend", default="ipopt", choices=BACKENDS)
    rep = sub.add_parser("replay", help="the onboard work of the first --ticks periods")
    rep.add_argument("recording")
    rep.add_argument("--ticks", type=int, default=None, help="default: all")
    rep.add_argument("--backend", default=None, choices=BACKENDS)
    args = ap.parse_args(argv)
    if args.command == "record":
        scenario = load_scenario(args.scenario)
        if args.vessel:
            scenario = with_vessel(scenario, args.vessel)
        out = record(scenario, args.seconds, args.backend)
        tmp = Path(args.out).with_suffix(".tmp")
        tmp.write_text(json.dumps(out))
        tmp.replace(args.out)
        print(f"recorded {len(out['ticks'])} ticks; goal distance {out['final_goal_distance_m']} m")
        return 0
    rec_data = json.loads(Path(args.recording).read_text())
    if rec_data.get("format") != FORMAT:
        print(f"tick_probe: {args.recording}: not a {FORMAT} recording", file=sys.stderr)
        return 2
    scenario = with_vessel(load_scenario(rec_data["scenario"]), rec_data["vessel"])
    n = len(rec_data["ticks"]) if args.ticks is None else args.ticks
    sent = replay(rec_data["ticks"], n, args.backend or rec_data["backend"], scenario)
    print(f"replayed {n} ticks; {sent} bytes of commands")
    return 0


if __name__ == "__main__":
    sys.exit(main())
