"""Byte transports under the MAVLink codec: a serial device (pyserial) or a UDP socket.

This is the bottom layer of the bridge::

    transport (bytes)  ->  codec (pymavlink's generated MAVLink 2 class)  ->  adapter (link.py)

A transport knows nothing about MAVLink. It moves bytes and says, with
:class:`TransportLost`, when the device or socket has gone away so that the layer above can
reopen it. "Nothing arrived" is not an error: :meth:`Transport.read` returns ``b""``.

Endpoints are written as strings, as users know them from MAVProxy:

=================================  ==========================================================
``/dev/serial0`` or ``serial:PATH`` a serial device (or a pty) opened with pyserial
``udpin:HOST:PORT``                 listen on HOST:PORT; reply to whoever spoke last
``udpout:HOST:PORT``                send to HOST:PORT; accept replies from it
=================================  ==========================================================
"""

from __future__ import annotations

import contextlib
import errno
import math
import os
import select
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import serial


class TransportLost(OSError):
    """The device or socket is gone (unplugged, pty closed, socket error); reopen it."""


class Transport(Protocol):
    """What the codec layer needs from a byte pipe."""

    @property
    def description(self) -> str: ...

    @property
    def is_open(self) -> bool: ...

    def open(self) -> None:
        """Open the device; raises ``OSError`` (or :class:`TransportLost`) when it cannot."""

    def close(self) -> None: ...

    def read(self, timeout_s: float) -> bytes:
        """Whatever bytes arrive within ``timeout_s`` (``b""`` if none)."""

    def write(self, data: bytes) -> bool:
        """Send ``data``; ``False`` if it was dropped (no peer yet, buffer full)."""


@dataclass(frozen=True)
class Endpoint:
    """A parsed endpoint string (see the module docstring)."""

    kind: str  # "serial", "udpin" or "udpout"
    path: str = ""
    host: str = ""
    port: int = 0

    @staticmethod
    def parse(text: str) -> Endpoint:
        if text.startswith(("udpin:", "udpout:", "udp:")):
            kind, _, rest = text.partition(":")
            host, sep, port_text = rest.rpartition(":")
            if not sep or not host or not port_text.isdigit() or not 0 <= int(port_text) < 65536:
                raise ValueError(f"endpoint {text!r}: expected {kind}:HOST:PORT")
            # MAVProxy's bare "udp:" listens; keep that meaning.
            listen_kind = "udpout" if kind == "udpout" else "udpin"
            return Endpoint(listen_kind, host=host, port=int(port_text))
        path = text.removeprefix("serial:")
        if not path:
            raise ValueError(f"endpoint {text!r}: empty serial device path")
        return Endpoint("serial", path=path)


class SerialTransport:
    """A serial device or a pty opened with pyserial (8N1, raw, no flow control)."""

    def __init__(self, path: str, baud: int = 57600, write_timeout_s: float = 0.5) -> None:
        self.path = path
        self.baud = baud
        self.write_timeout_s = write_timeout_s
        self._port: serial.Serial | None = None

    @property
    def description(self) -> str:
        return f"serial:{self.path}@{self.baud}"

    @property
    def is_open(self) -> bool:
        return self._port is not None

    def open(self) -> None:
        try:
            port = serial.Serial(
                self.path, self.baud, timeout=0, write_timeout=self.write_timeout_s
            )
        except serial.SerialException as e:
            raise TransportLost(f"{self.description}: cannot open ({e})") from None
        # Bytes queued while nobody was listening are old telemetry: drop them.
        port.reset_input_buffer()
        self._port = port

    def close(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            # The device may already be gone; closing is best effort.
            with contextlib.suppress(OSError, serial.SerialException):
                port.close()

    def read(self, timeout_s: float) -> bytes:
        port = self._require()
        try:
            port.timeout = max(0.0, timeout_s)
            first = port.read(1)
            if not first:
                return b""
            waiting = port.in_waiting
            return first + (port.read(waiting) if waiting else b"")
        except (OSError, serial.SerialException) as e:
            self.close()
            raise TransportLost(f"{self.description}: {e}") from None

    def write(self, data: bytes) -> bool:
        port = self._require()
        try:
            port.write(data)
            return True
        except serial.SerialTimeoutException:
            return False  # the far end is not reading; a dropped frame, not a lost device
        except (OSError, serial.SerialException) as e:
            self.close()
            raise TransportLost(f"{self.description}: {e}") from None

    def _require(self) -> serial.Serial:
        if self._port is None:
            raise TransportLost(f"{self.description}: not open")
        return self._port


def _resolve(host: str) -> str:
    """An IPv4 address for ``host``; a name that does not resolve stays as it is (it then
    matches no datagram's address: nobody is heard, rather than anybody)."""
    try:
        return socket.gethostbyname(host)
    except OSError:
        return host


class UdpTransport:
    """UDP datagrams. ``listen=True`` binds HOST:PORT and answers its peer (``udpin``);
    ``listen=False`` sends to HOST:PORT from an ephemeral port (``udpout``).

    ``udpin``'s peer must prove itself (:meth:`set_peer_policy`, which the link sets): with
    ``allowed`` hosts (``"HOST"`` or ``"HOST:PORT"``) only those are heard at all; a datagram
    from a new address is taken (and the address becomes the peer) only if ``proves(data)``
    (the link: a frame from the vehicle that its codec accepts, signed when signing is on),
    and only while the current peer has been silent for ``hold_s``. Anything else is
    dropped and counted (``refused_datagrams``): one stray datagram cannot redirect us.
    Without a policy (a bare transport) the first sender is the peer, and a silent one
    is replaced by the next sender.
    """

    def __init__(self, host: str, port: int, listen: bool) -> None:
        self.host = host
        self.port = port
        self.listen = listen
        self._sock: socket.socket | None = None
        self._peer: tuple[str, int] | None = None if listen else (host, port)
        self._proves: Callable[[bytes], bool] | None = None
        self._allowed: tuple[tuple[str, int | None], ...] = ()
        self._hold_s = 3.0
        self._peer_heard_s = -math.inf
        self.refused_datagrams = 0
        self.peer_changes = 0

    def set_peer_policy(
        self, proves: Callable[[bytes], bool], allowed: Sequence[str] = (), hold_s: float = 3.0
    ) -> None:
        """How ``udpin`` picks its peer (see the class docstring)."""
        self._proves = proves
        self._hold_s = hold_s
        parsed = []
        for item in allowed:
            host, _, port = item.rpartition(":") if ":" in item else (item, "", "")
            parsed.append((host, int(port)) if port.isdigit() else (item, None))
        self._allowed = tuple((_resolve(h), p) for h, p in parsed)

    @property
    def peer(self) -> tuple[str, int] | None:
        return self._peer

    def _accept(self, addr: tuple[str, int], data: bytes) -> bool:
        """udpin: whether a datagram from ``addr`` is heard (and becomes the peer)."""
        now = time.monotonic()
        if self._allowed and not any(
            addr[0] == h and (p is None or addr[1] == p) for h, p in self._allowed
        ):
            self.refused_datagrams += 1
            return False
        if addr == self._peer:
            self._peer_heard_s = now
            return True
        if self._peer is not None and now - self._peer_heard_s < self._hold_s:
            self.refused_datagrams += 1  # the peer is alive: nobody takes its place
            return False
        if self._proves is not None and not self._allowed and not self._proves(data):
            self.refused_datagrams += 1
            return False
        if self._peer is not None:
            self.peer_changes += 1
        self._peer, self._peer_heard_s = addr, now
        return True

    @property
    def description(self) -> str:
        return f"{'udpin' if self.listen else 'udpout'}:{self.host}:{self.port}"

    @property
    def is_open(self) -> bool:
        return self._sock is not None

    @property
    def local_port(self) -> int:
        """The bound port (useful after binding port 0 to let the OS choose)."""
        if self._sock is None:
            raise TransportLost(f"{self.description}: not open")
        return int(self._sock.getsockname()[1])

    def open(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            if self.listen:
                sock.bind((self.host, self.port))
                self.port = int(sock.getsockname()[1])
            # udpout needs no bind: the first sendto picks an ephemeral port.
        except OSError:
            sock.close()
            raise
        sock.setblocking(False)
        self._sock = sock

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()
        if self.listen:
            self._peer = None

    def read(self, timeout_s: float) -> bytes:
        sock = self._require()
        try:
            ready, _, _ = select.select([sock], [], [], max(0.0, timeout_s))
            if not ready:
                return b""
            chunks = []
            while True:
                try:
                    data, addr = sock.recvfrom(65536)
                except BlockingIOError:
                    break
                except ConnectionRefusedError:
                    # ICMP "port unreachable" from an earlier send: the peer is not there
                    # (yet). The socket is fine; the heartbeat watch reports the silence.
                    break
                if self.listen:
                    if not self._accept((addr[0], int(addr[1])), data):
                        continue
                elif (addr[0], int(addr[1])) != self._peer:
                    continue  # udpout talks to one peer only
                chunks.append(data)
            return b"".join(chunks)
        except OSError as e:
            self.close()
            raise TransportLost(f"{self.description}: {e}") from None

    def write(self, data: bytes) -> bool:
        sock = self._require()
        if self._peer is None:
            return False  # udpin before anyone spoke: nobody to talk to
        try:
            sock.sendto(data, self._peer)
            return True
        except (BlockingIOError, ConnectionRefusedError):
            return False
        except OSError as e:
            self.close()
            raise TransportLost(f"{self.description}: {e}") from None

    def _require(self) -> socket.socket:
        if self._sock is None:
            raise TransportLost(f"{self.description}: not open")
        return self._sock


class FdTransport:
    """An already-open file descriptor: the master side of a pty pair that the SITL stub owns.

    On Linux a pty master reads ``EIO`` while no process holds the slave open; that is "no
    peer", not "gone", so it is reported as an empty read after the timeout.
    """

    def __init__(self, fd: int, description: str = "fd") -> None:
        self._fd: int | None = fd
        self._description = description

    @property
    def description(self) -> str:
        return self._description

    @property
    def is_open(self) -> bool:
        return self._fd is not None

    def open(self) -> None:
        if self._fd is None:
            raise TransportLost(f"{self.description}: closed for good (pty pairs cannot reopen)")

    def close(self) -> None:
        # The fd belongs to whoever created the pty pair; it closes it.
        self._fd = None

    def read(self, timeout_s: float) -> bytes:
        fd = self._require()
        ready, _, _ = select.select([fd], [], [], max(0.0, timeout_s))
        if not ready:
            return b""
        try:
            return os.read(fd, 4096)
        except BlockingIOError:
            return b""
        except OSError as e:
            if e.errno == errno.EIO:
                time.sleep(max(0.0, timeout_s))  # no slave yet: wait instead of spinning
                return b""
            raise TransportLost(f"{self.description}: {e}") from None

    def write(self, data: bytes) -> bool:
        fd = self._require()
        try:
            os.write(fd, data)
            return True
        except BlockingIOError:
            return False  # nobody reads the slave side: drop, as a UART would
        except OSError as e:
            if e.errno == errno.EIO:
                return False
            raise TransportLost(f"{self.description}: {e}") from None

    def _require(self) -> int:
        if self._fd is None:
            raise TransportLost(f"{self.description}: not open")
        return self._fd


class MemoryTransport:
    """Both ends in one process, with no clock: ``inbox`` is what the other side put in for us
    to read, ``sent`` what we wrote (taken with :meth:`take_sent`). For the stub driven by hand
    in tests and for the instruction-count probe (deploy/tick_probe.py)."""

    description = "memory"

    def __init__(self) -> None:
        self.inbox = bytearray()
        self.sent = bytearray()
        self.is_open = True

    def open(self) -> None:
        self.is_open = True

    def close(self) -> None:
        self.is_open = False

    def read(self, timeout_s: float) -> bytes:
        data, self.inbox = bytes(self.inbox), bytearray()
        return data

    def write(self, data: bytes) -> bool:
        self.sent += data
        return True

    def take_sent(self) -> bytes:
        data, self.sent = bytes(self.sent), bytearray()
        return data


def make_transport(endpoint: str | Endpoint, baud: int = 57600) -> SerialTransport | UdpTransport:
    """A transport for an endpoint string (see the module docstring)."""
    ep = Endpoint.parse(endpoint) if isinstance(endpoint, str) else endpoint
    if ep.kind == "serial":
        return SerialTransport(ep.path, baud)
    return UdpTransport(ep.host, ep.port, listen=ep.kind == "udpin")
