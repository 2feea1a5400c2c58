"""systemd's sd_notify protocol in a few lines of stdlib: readiness, watchdog, status.

The deployed service (``deploy/seadrone.service``) is ``Type=notify`` with ``WatchdogSec=``:
systemd passes the path of a unix datagram socket in ``$NOTIFY_SOCKET`` and, when the watchdog
is on, ``$WATCHDOG_USEC`` (and ``$WATCHDOG_PID``). The control loop calls::

    from seadrone.runtime.service import sdnotify

    sdnotify.notify(ready=True, status="running at 10 Hz")  # once, when the link is up
    sdnotify.notify(watchdog=True)                          # every loop step (cheap)
    sdnotify.notify(stopping=True)                          # on shutdown

Without ``$NOTIFY_SOCKET`` (a terminal, a test, the simulator) every call is a no-op that
returns False, so the loop needs no "am I under systemd" branches. Feed the watchdog only from
the loop itself, after a completed step, so a stuck solver or link really stops the feeding
and systemd restarts the service (``Restart=on-failure`` counts a watchdog kill as failure).
"""

from __future__ import annotations

import os
import socket

__all__ = ["notify", "watchdog_interval_s"]

_sock: socket.socket | None = None


def _address() -> str | None:
    addr = os.environ.get("NOTIFY_SOCKET")
    if not addr or addr[0] not in "/@":
        return None
    return "\0" + addr[1:] if addr[0] == "@" else addr  # '@' is the abstract namespace


def notify(
    ready: bool = False,
    watchdog: bool = False,
    status: str | None = None,
    stopping: bool = False,
    **fields: str | int,
) -> bool:
    """Send one sd_notify datagram (``READY=1``, ``WATCHDOG=1``, ``STATUS=...``,
    ``STOPPING=1`` and any extra ``KEY=value``). Returns True when sent, False when there is
    no ``$NOTIFY_SOCKET`` or the send failed or would block (never raises, never waits:
    supervision must not stop or delay the loop).
    """
    global _sock
    addr = _address()
    if addr is None:
        return False
    lines = []
    if ready:
        lines.append("READY=1")
    if stopping:
        lines.append("STOPPING=1")
    if watchdog:
        lines.append("WATCHDOG=1")
    if status is not None:
        lines.append("STATUS=" + " ".join(str(status).splitlines()))
    lines += [f"{k.upper()}={v}" for k, v in fields.items()]
    if not lines:
        return False
    try:
        if _sock is None:
            # Non-blocking: a datagram systemd has no room for is dropped (BlockingIOError,
            # False), never waited for; the loop sends this after each step.
            _sock = socket.socket(
                socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC | socket.SOCK_NONBLOCK
            )
        _sock.sendto("\n".join(lines).encode(), addr)
        return True
    except OSError:
        return False


def watchdog_interval_s() -> float | None:
    """The watchdog timeout systemd set for this process (``$WATCHDOG_USEC``), or None when
    there is none (or it is meant for another PID). Feed at least twice per interval."""
    usec = os.environ.get("WATCHDOG_USEC")
    pid = os.environ.get("WATCHDOG_PID")
    if not usec or (pid and pid.isdigit() and int(pid) != os.getpid()):
        return None
    try:
        value = int(usec)
    except ValueError:
        return None
    return value / 1e6 if value > 0 else None
