"""sd_notify against a real unix datagram socket, as systemd's $NOTIFY_SOCKET would be."""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import pytest

from seadrone.runtime.service import sdnotify


@pytest.fixture
def notify_socket(tmp_path, monkeypatch):
    path = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(2.0)
    monkeypatch.setenv("NOTIFY_SOCKET", str(path))
    yield sock
    sock.close()


def test_ready_status_and_watchdog_arrive_as_systemd_reads_them(notify_socket):
    assert sdnotify.notify(ready=True, status="running at 10 Hz")
    assert notify_socket.recv(4096).decode().splitlines() == ["READY=1", "STATUS=running at 10 Hz"]
    assert sdnotify.notify(watchdog=True)
    assert notify_socket.recv(4096) == b"WATCHDOG=1"
    assert sdnotify.notify(stopping=True, status="neutral thrust\nshutting down")
    assert notify_socket.recv(4096).decode().splitlines() == [
        "STOPPING=1",
        "STATUS=neutral thrust shutting down",  # one line: systemd reads KEY=VALUE lines
    ]
    assert sdnotify.notify(errno=5)
    assert notify_socket.recv(4096) == b"ERRNO=5"


def test_abstract_namespace_socket(monkeypatch):
    name = f"seadrone-test-{os.getpid()}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    sock.settimeout(2.0)
    try:
        monkeypatch.setenv("NOTIFY_SOCKET", "@" + name)
        assert sdnotify.notify(watchdog=True)
        assert sock.recv(4096) == b"WATCHDOG=1"
    finally:
        sock.close()


def test_no_notify_socket_is_a_silent_no_op(monkeypatch):
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    assert sdnotify.notify(ready=True) is False
    assert sdnotify.notify(watchdog=True, status="x") is False


def test_a_vanished_socket_never_raises(tmp_path, monkeypatch):
    monkeypatch.setenv("NOTIFY_SOCKET", str(tmp_path / "gone.sock"))
    assert sdnotify.notify(watchdog=True) is False
    monkeypatch.setenv("NOTIFY_SOCKET", "not-a-path")
    assert sdnotify.notify(watchdog=True) is False


def test_nothing_to_say_sends_nothing(notify_socket):
    assert sdnotify.notify() is False
    notify_socket.settimeout(0.05)
    with pytest.raises(TimeoutError):
        notify_socket.recv(4096)


def test_watchdog_interval(monkeypatch):
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    assert sdnotify.watchdog_interval_s() == 2.0
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid() + 1))  # meant for another process
    assert sdnotify.watchdog_interval_s() is None
    monkeypatch.delenv("WATCHDOG_PID")
    monkeypatch.setenv("WATCHDOG_USEC", "junk")
    assert sdnotify.watchdog_interval_s() is None
    monkeypatch.delenv("WATCHDOG_USEC")
    assert sdnotify.watchdog_interval_s() is None


def test_stdlib_only():
    code = (
        "import sys; before = set(sys.modules); import seadrone.runtime.service.sdnotify;"
        "new = {m.split('.')[0] for m in set(sys.modules) - before};"
        "print(sorted(new & {'numpy', 'cffi', 'casadi', 'pymavlink', 'serial'}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_a_full_notify_socket_drops_the_datagram_instead_of_waiting(notify_socket):
    """Nobody reads the socket (systemd busy): once its queue is full, notify returns False
    at once; a blocking send would hold the control step that feeds the watchdog."""
    sent = [sdnotify.notify(watchdog=True) for _ in range(5000)]
    assert sent[0] and not sent[-1]
    assert sent.count(True) < 5000
