"""Real MAVProxy against the stub: it must see a boat, arm it and change its mode, load a
waypoint file and a fence, and drive RC overrides (issue 12 item 5)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from pymavlink import mavutil

from seadrone.firmware_bridge.mavlink.ardupilot import RoverMode
from seadrone.firmware_bridge.sitl.params import RECOMMENDED_BOAT_PARAMS
from seadrone.firmware_bridge.sitl.stub import StubSettings

from .conftest import LOOPBACK, WAIT_S, wait_until

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
#: MAVProxy imports its modules before it looks at the link: seconds on a loaded machine
#: (readiness, not a speed claim).
START_S = 90.0


NEEDS_MAVPROXY = pytest.mark.skipif(
    not MAVPROXY.exists() and shutil.which("mavproxy.py") is None,
    reason="MAVProxy is not installed (pip install -e .[dev])",
)


class MavproxySession:
    """MAVProxy as a ground station on ``udpout`` to a stub; commands go in on stdin once it
    has seen the vehicle (its --cmd runs before the first heartbeat, when it cannot yet map
    "MANUAL" to a Rover mode number)."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc = proc
        self.output: list[str] = []
        self.online = threading.Event()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.output.append(line)
            if "online system 1" in line or "Detected vehicle 1" in line:
                self.online.set()

    def say(self, *commands: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write("".join(c + "\n" for c in commands))
        self.proc.stdin.flush()

    def text(self) -> str:
        return "".join(self.output)

    def exit(self) -> None:
        self.say("exit")
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait(timeout=WAIT_S)


@contextmanager
def mavproxy(port: int, workdir: Path, modules: str) -> Iterator[MavproxySession]:
    exe = str(MAVPROXY) if MAVPROXY.exists() else str(shutil.which("mavproxy.py"))
    proc = subprocess.Popen(
        [
            sys.executable,
            exe,
            f"--master=udpout:{LOOPBACK}:{port}",
            f"--state-basedir={workdir}",
            f"--default-modules={modules}",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        cwd=workdir,
        env={**os.environ, "HOME": str(workdir)},
        text=True,
    )
    session = MavproxySession(proc)
    try:
        assert session.online.wait(START_S), session.text()
        yield session
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=WAIT_S)
        session.reader.join(timeout=WAIT_S)


@NEEDS_MAVPROXY
def test_mavproxy_arms_the_stub_and_switches_its_mode(stubs, tmp_path):
    # No RC receiver and no overrides from MAVProxy: without FS_THR_ENABLE 0 Rover's radio
    # failsafe would take MANUAL straight back to HOLD (see test_rover_failsafe.py).
    stub, port = stubs.udp(
        settings=StubSettings(initial_mode=RoverMode.HOLD, params={"FS_THR_ENABLE": 0})
    )
    with mavproxy(port, tmp_path, "link,param,mode,arm,cmdlong") as gcs:
        gcs.say("arm throttle", "mode MANUAL")
        assert wait_until(lambda: stub.armed and stub.mode == RoverMode.MANUAL), gcs.text()
        assert wait_until(lambda: any("ARM_DISARM: ACCEPTED" in line for line in gcs.output))
        gcs.exit()
    assert stub.armed and stub.mode == RoverMode.MANUAL


WPL = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t63.4389000\t10.3995000\t0.000000\t1
1\t0\t3\t16\t0\t2\t0\t0\t63.4392000\t10.3999000\t0.000000\t1
2\t0\t3\t178\t1\t1.5\t-1\t0\t0.0000000\t0.0000000\t0.000000\t1
3\t0\t3\t16\t0\t2\t0\t0\t63.4395000\t10.4004000\t0.000000\t1
"""
#: MAVProxy's old fence format: the return point, then the polygon closed on its first vertex.
FENCE = """63.4389 10.3995
63.4380 10.3980
63.4380 10.4020
63.4400 10.4020
63.4400 10.3980
63.4380 10.3980
"""


@NEEDS_MAVPROXY
def test_mavproxy_loads_a_waypoint_file_and_a_fence_and_drives_overrides(stubs, tmp_path):
    """``wp load`` (QGC WPL 110) and ``fence load`` (mission protocol, MAV_MISSION_TYPE_FENCE)
    against the stub, then ``rc 1`` / ``rc 3`` overrides reaching the motors of a boat set up
    as recommended (two paddles, ThrottleLeft/Right). No receiver and MAVProxy's 1 Hz
    override resend: FS_THR_ENABLE 0 and RC_OVERRIDE_TIME 3 keep MANUAL driven by it."""
    (tmp_path / "mission.txt").write_text(WPL)
    (tmp_path / "fence.txt").write_text(FENCE)
    params = {**RECOMMENDED_BOAT_PARAMS, "FS_THR_ENABLE": 0, "RC_OVERRIDE_TIME": 3.0}
    stub, port = stubs.udp(settings=StubSettings(initial_mode=RoverMode.HOLD, params=params))
    fence_type = int(mavutil.mavlink.MAV_MISSION_TYPE_FENCE)
    with mavproxy(port, tmp_path, "link,param,mode,arm,cmdlong,wp,fence,rc") as gcs:
        gcs.say("wp load mission.txt")
        assert wait_until(lambda: len(stub.mission) == 4), gcs.text()
        assert [it.command for it in stub.mission] == [16, 16, 178, 16]
        assert (stub.mission[3].x, stub.mission[3].y) == (634395000, 104004000)
        gcs.say("fence load fence.txt")
        assert wait_until(lambda: len(stub.on_item_types().get(fence_type, [])) >= 5), gcs.text()
        fence = stub.on_item_types()[fence_type]
        assert fence[0].command == mavutil.mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT
        assert {it.command for it in fence[1:]} == {
            mavutil.mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
        }
        assert stub.fence.present  # MAVProxy's upload is a fence the stub enforces
        gcs.say("arm throttle", "mode MANUAL")
        assert wait_until(lambda: stub.armed and stub.mode == RoverMode.MANUAL), gcs.text()
        gcs.say("rc 1 1700", "rc 3 1350")
        assert wait_until(lambda: stub.servo_pwm_us == (1700, 1350)), (
            stub.servo_pwm_us,
            gcs.text(),
        )
        assert stub.counters.overrides_accepted > 0
        gcs.say("rc 1 1500", "rc 3 1500")
        assert wait_until(lambda: stub.servo_pwm_us == (1500, 1500))
        gcs.exit()
