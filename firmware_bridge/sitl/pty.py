"""Pseudo-terminal pairs for hardware-in-the-loop runs.

The SITL stub serves the master side; the runtime opens ``slave_path`` with pyserial exactly
as it opens the Pi's UART (``/dev/serial0``). With ``link_path`` the slave also gets a stable
name (a symlink, like ``socat pty,link=...``), so a runtime configured with that path finds a
restarted stub again: that is how the reconnect tests make a pty "go away and come back".
"""

from __future__ import annotations

import contextlib
import os
import tty
from dataclasses import dataclass
from pathlib import Path


@dataclass
class PtyPair:
    """An open pty pair. ``close()`` removes it (and the symlink); the slave then reads EIO."""

    master_fd: int
    slave_path: str
    link_path: str | None
    _slave_hold_fd: int

    @property
    def path(self) -> str:
        """The name a serial client should open: the symlink when there is one."""
        return self.link_path or self.slave_path

    def close(self) -> None:
        if self.link_path is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.link_path)
        for fd in (self.master_fd, self._slave_hold_fd):
            with contextlib.suppress(OSError):
                os.close(fd)
        self.master_fd = -1
        self._slave_hold_fd = -1

    def __enter__(self) -> PtyPair:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_pty_pair(link_path: str | Path | None = None) -> PtyPair:
    """Create a raw pty pair; returns the master fd (non-blocking) and the slave's path.

    The slave is switched to raw mode here, before any client opens it, because a cooked
    tty echoes input and rewrites CR/LF, which would corrupt MAVLink frames. One slave fd is
    kept open by the pair so that the master does not see EIO while no client is attached
    (frames written meanwhile are dropped once the tty buffer is full).
    """
    master_fd, slave_fd = os.openpty()
    tty.setraw(slave_fd)
    tty.setraw(master_fd)
    os.set_blocking(master_fd, False)
    slave_path = os.ttyname(slave_fd)
    link: str | None = None
    if link_path is not None:
        link = str(link_path)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(link)
        os.symlink(slave_path, link)
    return PtyPair(master_fd, slave_path, link, slave_fd)
