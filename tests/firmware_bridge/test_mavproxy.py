"""Real MAVProxy against the stub: it must see a boat, arm it and change its mode."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from seadrone.firmware_bridge.mavlink.ardupilot import RoverMode
from seadrone.firmware_bridge.sitl.stub import StubSettings

from .conftest import LOOPBACK, WAIT_S, wait_until

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")


@pytest.mark.skipif(
    not MAVPROXY.exists() and shutil.which("mavproxy.py") is None,
    reason="MAVProxy is not installed (pip install -e .[dev])",
)
def test_mavproxy_arms_the_stub_and_switches_its_mode(stubs, tmp_path):
    # No RC receiver and no overrides from MAVProxy: without FS_THR_ENABLE 0 Rover's radio
    # failsafe would take MANUAL straight back to HOLD (see test_rover_failsafe.py).
    stub, port = stubs.udp(
        settings=StubSettings(initial_mode=RoverMode.HOLD, params={"FS_THR_ENABLE": 0})
    )
    exe = str(MAVPROXY) if MAVPROXY.exists() else str(shutil.which("mavproxy.py"))
    # Commands go in on stdin once MAVProxy has seen the vehicle: its --cmd runs before the
    # first heartbeat, when it cannot yet map "MANUAL" to a Rover mode number.
    proc = subprocess.Popen(
        [
            sys.executable,
            exe,
            f"--master=udpout:{LOOPBACK}:{port}",
            f"--state-basedir={tmp_path}",
            "--default-modules=link,param,mode,arm,cmdlong",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        cwd=tmp_path,
        env={**os.environ, "HOME": str(tmp_path)},
        text=True,
    )
    output: list[str] = []
    online = threading.Event()

    def read_output() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            output.append(line)
            if "online system 1" in line or "Detected vehicle 1" in line:
                online.set()

    reader = threading.Thread(target=read_output, daemon=True)
    reader.start()
    try:
        assert online.wait(WAIT_S), "".join(output)
        assert proc.stdin is not None
        proc.stdin.write("arm throttle\nmode MANUAL\n")
        proc.stdin.flush()
        assert wait_until(lambda: stub.armed and stub.mode == RoverMode.MANUAL), "".join(output)
        assert wait_until(lambda: any("ARM_DISARM: ACCEPTED" in line for line in output))
        proc.stdin.write("exit\n")
        proc.stdin.close()
        proc.wait(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=WAIT_S)
        reader.join(timeout=WAIT_S)
    assert stub.armed and stub.mode == RoverMode.MANUAL
