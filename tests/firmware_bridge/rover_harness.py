"""An in-process companion for the stub: frames go straight into its transport and its
replies are decoded, and the stub is ticked by hand (no wall clock, no sockets)."""

from __future__ import annotations

from typing import Any

from seadrone.firmware_bridge.mavlink.ardupilot import RoverMode
from seadrone.firmware_bridge.mavlink.codec import Codec, Message, mavlink2
from seadrone.firmware_bridge.mavlink.transport import MemoryTransport
from seadrone.firmware_bridge.sitl.stub import SitlStub, StubSettings, StubWorld

IGNORE = 65535


class Companion:
    """Sends as system 255 (the GCS id) and decodes what the stub sent."""

    def __init__(self, stub: SitlStub, transport: MemoryTransport, sysid: int = 255) -> None:
        self.stub = stub
        self.transport = transport
        self.codec = Codec(sysid, mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER, None)
        self.rx = Codec(0, 0, None)

    def send(self, msg: Message) -> None:
        self.transport.inbox += self.codec.encode(msg)

    def override(self, ch1: int = IGNORE, ch3: int = IGNORE) -> None:
        ch = [IGNORE] * 8 + [0] * 10
        ch[0], ch[2] = ch1, ch3
        self.send(mavlink2.MAVLink_rc_channels_override_message(1, 1, *ch))

    def heartbeat(self) -> None:
        self.send(
            mavlink2.MAVLink_heartbeat_message(
                mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3
            )
        )

    def command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(mavlink2.MAVLink_command_long_message(1, 1, command, 0, *p))

    def arm(self) -> None:
        self.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def set_mode(self, mode: RoverMode) -> None:
        self.command(mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)

    def received(self, msg_type: str | None = None) -> list[Any]:
        out = self.rx.decode(self.transport.take_sent())
        return [m for m in out if msg_type is None or m.get_type() == msg_type]

    def tick_for(self, seconds: float) -> None:
        for _ in range(round(seconds / self.stub.settings.physics_step_s)):
            self.stub.tick()


def make(world: StubWorld | None = None, **settings: Any) -> tuple[SitlStub, Companion]:
    transport = MemoryTransport()
    stub = SitlStub(world or StubWorld(), transport, StubSettings(**settings))
    return stub, Companion(stub, transport)


def drive(c: Companion, seconds: float, ch1: int, ch3: int, rate_hz: float = 10.0) -> None:
    """The companion's loop: heartbeat at 1 Hz, overrides at ``rate_hz``."""
    step = c.stub.settings.physics_step_s
    every = max(1, round(1.0 / (rate_hz * step)))
    for i in range(round(seconds / step)):
        if i % every == 0:
            c.override(ch1, ch3)
        if i % round(1.0 / step) == 0:
            c.heartbeat()
        c.stub.tick()


def armed_manual(c: Companion) -> None:
    """What ``seadrone run --sim-arm`` does: neutral overrides, arm, MANUAL. The override is
    read in one loop and clears the radio failsafe (radio_in was 0, below FS_THR_VALUE);
    only then does AP_Arming let a receiver-less boat arm ("PreArm: Radio failsafe on")."""
    neutral = c.stub.world.profile.pwm.neutral_us
    c.override(neutral, neutral)
    c.heartbeat()
    c.stub.tick()
    c.arm()
    c.set_mode(RoverMode.MANUAL)
    c.stub.tick()
    assert c.stub.armed and c.stub.mode == RoverMode.MANUAL
