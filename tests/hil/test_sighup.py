"""SIGHUP (issue 13 item 4): handled like SIGTERM - neutral, release, exit 0, the reason
logged - in a real `seadrone run` process on the pty rig (conftest.py). Not "reopen logs":
the step log and the .tlog are appended per run and rotated by size (log.py, codec.py)."""

from __future__ import annotations

import signal
import time

import pytest

from .conftest import WAIT_S, wait_until

pytestmark = pytest.mark.hil


def test_sighup_stops_like_sigterm_neutral_then_release_exit_0(rig):
    r = rig()
    r.wait_driving()
    n = r.neutral_us
    sent_s = time.monotonic()
    r.proc.send_signal(signal.SIGHUP)
    assert r.proc.wait(timeout=WAIT_S) == 0
    assert wait_until(lambda: any(o.port_us == 0 for o in r.line.overrides_since(sent_s)), 5.0)
    after = r.line.overrides_since(sent_s)
    assert [(o.port_us, o.starboard_us) for o in after[-2:]] == [(n, n), (0, 0)]
    r.out.join(5.0)
    shutdown = r.events("shutdown")[-1]
    assert shutdown["reason"] == "SIGHUP"
    assert shutdown["neutral_sent"] and shutdown["released"]
    assert r.events("summary")[-1]["exit_reason"] == "SIGHUP"
