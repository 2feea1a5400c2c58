"""Who may disarm the boat or change its mode, as ArduPilot Rover decides it (issue 12 item 5,
issue 13): GCS_MAVLINK::accept_packet (GCS_Common.cpp) lets any system's COMMAND_LONG /
SET_MODE through unless SYSID_ENFORCE (4.5/4.6) or MAV_OPTIONS bit 0 (4.7) is set; with a
signing key every unsigned frame is dropped by the parser before that (GCS_Signing.cpp
accept_unsigned_callback: only RADIO_STATUS / RADIO, and channel 0, the USB port, pass).
In process (rover_harness), on stub time."""

from __future__ import annotations

from seadrone.firmware_bridge.mavlink.ardupilot import RoverMode
from seadrone.firmware_bridge.mavlink.codec import Codec, mavlink2
from seadrone.firmware_bridge.mavlink.transport import MemoryTransport
from seadrone.firmware_bridge.sitl.stub import SitlStub, StubSettings, StubWorld

from .rover_harness import Companion, armed_manual

KEY = bytes(range(1, 33))
INTRUDER = 77


def _armed_boat(**settings: object) -> tuple[SitlStub, Companion, MemoryTransport]:
    transport = MemoryTransport()
    stub = SitlStub(StubWorld(), transport, StubSettings(**settings))  # type: ignore[arg-type]
    gcs = Companion(stub, transport)
    if settings.get("signing_key"):
        gcs.codec = Codec(255, mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER, KEY)
        gcs.rx = Codec(0, 0, KEY)
    armed_manual(gcs)
    gcs.tick_for(0.1)
    assert stub.armed and stub.mode == RoverMode.MANUAL
    gcs.received()
    return stub, gcs, transport


def _intruder(stub: SitlStub, transport: MemoryTransport, key: bytes | None) -> Companion:
    other = Companion(stub, transport, sysid=INTRUDER)
    other.codec = Codec(INTRUDER, 1, key)
    return other


def _disarm_and_hold(c: Companion) -> None:
    c.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    c.send(mavlink2.MAVLink_set_mode_message(1, 1, int(RoverMode.HOLD)))


def test_an_unsigned_disarm_from_system_77_is_dropped_by_a_signed_vehicle():
    stub, gcs, transport = _armed_boat(signing_key=KEY)
    _disarm_and_hold(_intruder(stub, transport, None))
    gcs.tick_for(0.1)
    assert stub.armed and stub.mode == RoverMode.MANUAL
    assert stub.counters.unsigned_rejected == 2
    assert not gcs.received("COMMAND_ACK")  # dropped by the parser: no answer at all


def test_an_unsigned_disarm_from_system_77_is_obeyed_at_rovers_defaults():
    """SYSID_ENFORCE 0 (Rover's default) and no key: any system may disarm the boat."""
    stub, gcs, transport = _armed_boat()
    _disarm_and_hold(_intruder(stub, transport, None))
    gcs.tick_for(0.1)
    assert not stub.armed and stub.mode == RoverMode.HOLD
    acks = gcs.received("COMMAND_ACK")
    assert [a.result for a in acks] == [mavlink2.MAV_RESULT_ACCEPTED] * 2
    assert all(a.target_system == INTRUDER for a in acks)


def test_sysid_enforce_or_mav_options_bit_0_keep_other_systems_out_even_when_signed():
    for firmware, params in (("4.6", {"SYSID_ENFORCE": 1}), ("4.7", {"MAV_OPTIONS": 1})):
        stub, gcs, transport = _armed_boat(firmware=firmware, params=params, signing_key=KEY)
        _disarm_and_hold(_intruder(stub, transport, KEY))  # correctly signed, wrong system
        gcs.tick_for(0.1)
        assert stub.armed and stub.mode == RoverMode.MANUAL, firmware
        assert stub.counters.foreign_refused == 2 and stub.counters.unsigned_rejected == 0
        assert not gcs.received("COMMAND_ACK")
        # the GCS id is still obeyed
        gcs.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        gcs.tick_for(0.1)
        assert not stub.armed, firmware


def test_a_signed_disarm_from_another_system_is_obeyed_without_sysid_enforce():
    stub, gcs, transport = _armed_boat(signing_key=KEY)
    _disarm_and_hold(_intruder(stub, transport, KEY))
    gcs.tick_for(0.1)
    assert not stub.armed and stub.mode == RoverMode.HOLD
