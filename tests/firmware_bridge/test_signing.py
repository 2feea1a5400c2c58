"""MAVLink 2 signing: with a key on the stub, unsigned commands and overrides are refused."""

from __future__ import annotations

import pytest

from seadrone.firmware_bridge.mavlink.actuators import ThrustCommander
from seadrone.firmware_bridge.mavlink.ardupilot import RECOMMENDED_ARDUPILOT_PARAMS, RoverMode
from seadrone.firmware_bridge.mavlink.codec import SigningKeyError, load_signing_key
from seadrone.firmware_bridge.mavlink.codec import mavlink2 as m
from seadrone.firmware_bridge.mavlink.link import CommandTimeout
from seadrone.firmware_bridge.sitl.stub import StubSettings

from .conftest import WAIT_S, quiet_world, wait_until

KEY = bytes(range(32))


@pytest.fixture
def key_file(tmp_path):
    path = tmp_path / "signing.key"
    path.write_bytes(KEY)
    return path


def signed_stub(stubs):
    return stubs.udp(
        quiet_world(),
        # The boat's thrust path; no radio failsafe (these tests are about signing).
        StubSettings(signing_key=KEY, params={**RECOMMENDED_ARDUPILOT_PARAMS, "FS_THR_ENABLE": 0}),
    )


def test_signed_link_arms_and_overrides_a_signing_stub(stubs, key_file):
    stub, port = signed_stub(stubs)
    link = stubs.link(f"udpout:127.0.0.1:{port}", signing_key_path=str(key_file))
    link.wait_vehicle(WAIT_S)
    link.arm()
    assert stub.armed
    ThrustCommander(link, stub.world.profile).send_thrust(100.0, 100.0)
    # The servo output changes at the physics step after the override was taken.
    assert wait_until(lambda: stub.servo_pwm_us[0] > 1500)
    assert stub.counters.overrides_accepted == 1
    assert stub.counters.unsigned_rejected == 0
    hb, _ = link.latest("HEARTBEAT")
    assert hb._signed  # the stub signs what it sends


def test_unsigned_commands_and_overrides_are_refused(stubs, gcs):
    stub, port = signed_stub(stubs)
    conn = gcs(port)  # unsigned mavutil GCS: it can hear the boat, but not command it
    conn.mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    conn.mav.rc_channels_override_send(1, 1, 1900, 65535, 1900, *[65535] * 5, *[0] * 10)
    assert wait_until(lambda: stub.counters.unsigned_rejected >= 3)  # heartbeat(s) too
    assert conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0) is None
    assert not stub.armed
    assert stub.counters.overrides_accepted == 0


def test_unsigned_link_gets_a_timeout_not_a_refusal(stubs):
    stub, port = signed_stub(stubs)
    link = stubs.link(f"udpout:127.0.0.1:{port}", command_timeout_s=0.3, command_retries=1)
    link.wait_vehicle(WAIT_S)
    with pytest.raises(CommandTimeout, match="DO_SET_MODE not acknowledged after 2"):
        link.set_mode(RoverMode.HOLD)
    assert stub.mode == RoverMode.MANUAL


def test_wrong_key_is_refused_too(stubs, tmp_path):
    stub, port = signed_stub(stubs)
    other = tmp_path / "other.key"
    other.write_bytes(bytes(32))
    link = stubs.link(
        f"udpout:127.0.0.1:{port}",
        signing_key_path=str(other),
        command_timeout_s=0.3,
        command_retries=0,
    )
    # Our decoder refuses the stub's frames too (different key): no vehicle heartbeat.
    assert not wait_until(lambda: link.vehicle().alive, timeout_s=1.5)
    with pytest.raises(CommandTimeout):
        link.arm()
    assert not stub.armed
    assert link.stats().unsigned_rejected > 0


def test_key_file_must_be_32_bytes(tmp_path):
    bad = tmp_path / "short.key"
    bad.write_bytes(b"123")
    with pytest.raises(SigningKeyError, match="32 bytes"):
        load_signing_key(bad)
    with pytest.raises(SigningKeyError, match="cannot read"):
        load_signing_key(tmp_path / "missing.key")
