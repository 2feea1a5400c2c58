"""``udpin`` answers only a peer that has proven itself (issue 13 item 3): one datagram from
another host (1 byte, or a whole frame from another system) does not redirect our frames;
with signing, an unsigned vehicle frame proves nothing; configured peers are the only ones
heard. Real UDP sockets on 127.0.0.1 (a second address, 127.0.0.2, is another host)."""

from __future__ import annotations

import socket
import time

import pytest

from seadrone.firmware_bridge.mavlink.codec import Codec, mavlink2
from seadrone.firmware_bridge.mavlink.link import Link, LinkSettings, companion_heartbeat

KEY = bytes(range(32))


def _sock(host: str = "127.0.0.1") -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((host, 0))
    s.settimeout(0.3)
    return s


def _vehicle_heartbeat(key: bytes | None = None, system: int = 1) -> bytes:
    codec = Codec(system, 1, key)
    return codec.encode(mavlink2.MAVLink_heartbeat_message(11, 3, 0, 0, 4, 3))


def _link(**kw) -> Link:
    link = Link(LinkSettings("udpin:127.0.0.1:0", **kw), io_thread=False)
    link.open()
    link.pump()  # opens the socket
    return link


def _port(link: Link) -> int:
    return link.transport.local_port  # type: ignore[attr-defined]


def _received(s: socket.socket) -> bool:
    try:
        s.recvfrom(65536)
        return True
    except TimeoutError:
        return False


def _exchange(link: Link, sender: socket.socket, data: bytes) -> None:
    sender.sendto(data, ("127.0.0.1", _port(link)))
    time.sleep(0.05)
    link.pump()


def _try_127_0_0_2() -> socket.socket:
    try:
        return _sock("127.0.0.2")
    except OSError:
        pytest.skip("no 127.0.0.2 on this machine")


def test_one_byte_from_another_host_does_not_redirect_our_overrides():
    link = _link()
    vehicle, attacker = _sock(), _try_127_0_0_2()
    try:
        _exchange(link, vehicle, _vehicle_heartbeat())
        assert link.vehicle().alive
        _exchange(link, attacker, b"\x00")
        _exchange(link, attacker, _vehicle_heartbeat())  # even a frame: the peer is alive
        link.send(companion_heartbeat())
        assert _received(vehicle)
        assert not _received(attacker)
        assert link.transport.refused_datagrams == 2  # type: ignore[attr-defined]
    finally:
        link.close()
        vehicle.close()
        attacker.close()


def test_a_first_datagram_that_is_not_the_vehicle_is_not_answered():
    link = _link()
    stranger, vehicle = _sock(), _sock()
    try:
        _exchange(link, stranger, b"\x00")
        _exchange(link, stranger, _vehicle_heartbeat(system=7))  # another system
        assert link.send(companion_heartbeat()) is False  # no peer: nothing goes out
        assert not _received(stranger)
        _exchange(link, vehicle, _vehicle_heartbeat())
        link.send(companion_heartbeat())
        assert _received(vehicle)
    finally:
        link.close()
        stranger.close()
        vehicle.close()


def test_with_signing_only_a_validly_signed_vehicle_frame_makes_a_peer(tmp_path):
    key_path = tmp_path / "k.key"
    key_path.write_bytes(KEY)
    link = _link(signing_key_path=str(key_path))
    forger, vehicle = _sock(), _sock()
    try:
        _exchange(link, forger, _vehicle_heartbeat())  # unsigned, with the vehicle's ids
        _exchange(link, forger, _vehicle_heartbeat(key=bytes(32)))  # signed, wrong key
        assert link.send(companion_heartbeat()) is False
        _exchange(link, vehicle, _vehicle_heartbeat(key=KEY))
        link.send(companion_heartbeat())
        assert _received(vehicle)
        assert not _received(forger)
    finally:
        link.close()
        forger.close()
        vehicle.close()


def test_configured_peers_are_the_only_ones_heard():
    vehicle, other = _sock(), _sock()
    port = vehicle.getsockname()[1]
    link = _link(udpin_peers=(f"127.0.0.1:{port}",))
    try:
        _exchange(link, other, _vehicle_heartbeat())
        assert not link.vehicle().alive
        _exchange(link, vehicle, b"\x00")  # a configured address needs no proof
        link.send(companion_heartbeat())
        assert _received(vehicle)
        assert not _received(other)
    finally:
        link.close()
        vehicle.close()
        other.close()


def test_a_configured_peer_name_that_does_not_resolve_hears_nobody():
    link = _link(udpin_peers=("no-such-host.invalid",))
    vehicle = _sock()
    try:
        _exchange(link, vehicle, _vehicle_heartbeat())
        assert not link.vehicle().alive
        assert link.send(companion_heartbeat()) is False
    finally:
        link.close()
        vehicle.close()
