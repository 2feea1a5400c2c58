"""Signing that cannot be locked (issue 12 item 4): a forged frame with a far-future
timestamp must not move the stream's timestamp, so genuine frames after it still pass.
pymavlink's own check_signature fails this (it records the timestamp first); ArduPilot's
C library checks the signature first, and so does the codec both the runtime and the stub
use."""

from __future__ import annotations

import struct

from seadrone.firmware_bridge.mavlink.ardupilot import RECOMMENDED_ARDUPILOT_PARAMS
from seadrone.firmware_bridge.mavlink.codec import Codec, MAVLink, mavlink2
from seadrone.firmware_bridge.mavlink.transport import MemoryTransport
from seadrone.firmware_bridge.sitl.stub import SitlStub, StubSettings, StubWorld

from .rover_harness import armed_manual

KEY = bytes(range(32))


def _heartbeat() -> object:
    return mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3)


def forged_far_future(genuine: bytes) -> bytes:
    """``genuine`` with its signing timestamp moved a year ahead (signature now wrong)."""
    frame = bytearray(genuine)
    tlow, thigh = struct.unpack("<IH", frame[-12:-6])
    ts = tlow + (thigh << 32) + 100_000 * 3600 * 24 * 365
    frame[-12:-6] = struct.pack("<IH", ts & 0xFFFFFFFF, ts >> 32)
    return bytes(frame)


def _good(msgs: list) -> list:
    return [m for m in msgs if m.get_type() != "BAD_DATA"]


def test_plain_pymavlink_is_locked_out_by_one_forged_frame():
    """The bug this guards against, shown on pymavlink itself."""
    sender = Codec(255, 190, KEY)
    plain = MAVLink(None, 0, 0)
    plain.robust_parsing = True
    plain.signing.secret_key = KEY
    plain.signing.timestamp = sender.encoder.signing.timestamp
    first = sender.encode(_heartbeat())
    assert _good(plain.parse_buffer(first) or [])
    assert not _good(plain.parse_buffer(forged_far_future(sender.encode(_heartbeat()))) or [])
    assert not _good(plain.parse_buffer(sender.encode(_heartbeat())) or [])  # locked out


def test_codec_rejects_the_forged_frame_and_keeps_accepting_genuine_ones():
    sender = Codec(255, 190, KEY)
    receiver = Codec(1, 1, KEY)
    assert _good(receiver.decode(sender.encode(_heartbeat())))
    forged = forged_far_future(sender.encode(_heartbeat()))
    assert not _good(receiver.decode(forged))
    for _ in range(5):
        assert _good(receiver.decode(sender.encode(_heartbeat())))
    # A replayed genuine frame is still refused (timestamps must move forward).
    frame = sender.encode(_heartbeat())
    assert _good(receiver.decode(frame))
    assert not _good(receiver.decode(frame))


def test_stub_keeps_obeying_the_signed_companion_after_a_forged_frame():
    transport = MemoryTransport()
    stub = SitlStub(
        StubWorld(),
        transport,
        StubSettings(signing_key=KEY, params=dict(RECOMMENDED_ARDUPILOT_PARAMS)),
    )

    from .rover_harness import Companion

    c = Companion(stub, transport)
    c.codec = Codec(255, 191, KEY)
    armed_manual(c)
    transport.inbox += forged_far_future(c.codec.encode(_heartbeat()))
    stub.tick()
    for _ in range(20):
        c.override(1700, 1700)
        stub.tick()
    assert stub.servo_pwm_us == (1700, 1700)
    assert stub.counters.overrides_accepted >= 20
