"""`seadrone sitl SCENARIO --pty`: the scenario's world served by the stub in its own process;
a link on the pty sees the boat at the scenario's start and the obstacle as AIS traffic."""

from __future__ import annotations

import math
import select
import subprocess
import sys
from pathlib import Path

import pytest

from seadrone.firmware_bridge.mavlink.link import Link, LinkSettings
from seadrone.firmware_bridge.mavlink.telemetry import (
    DEFAULT_MESSAGE_RATES_HZ,
    Telemetry,
    TelemetrySettings,
)
from seadrone.firmware_bridge.vessel.frames import GeodeticOrigin

from .conftest import WAIT_S, wait_until

pytestmark = pytest.mark.hil

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios/thesis/stationary_obstacle_180kg.toml"


def test_sitl_command_serves_the_scenario_start_and_its_obstacle_as_ais(tmp_path):
    link_path = tmp_path / "ttySITL"
    cmd = [sys.executable, "-m", "seadrone.cli", "sitl", str(SCENARIO), "--pty", str(link_path)]
    # --duration only bounds a stub that outlives the test (it is terminated at the end):
    # long enough that a slow start on a loaded machine does not end it under the test.
    cmd += ["--vessel", "wamv", "--no-noise", "--duration", "900", "--origin", "63.4,10.4"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    link = None
    try:
        assert proc.stdout is not None
        # bounded: a child slow to start (imports on a loaded machine) gets WAIT_S
        ready, _, _ = select.select([proc.stdout], [], [], WAIT_S)
        assert ready, f"the stub printed nothing within {WAIT_S:g} s"
        line = proc.stdout.readline()
        assert line.strip() == f"stub: serving pty:{link_path}", line
        telemetry = Telemetry(TelemetrySettings(origin=GeodeticOrigin(63.4, 10.4)))
        link = Link(LinkSettings(str(link_path), baud=115200)).open()
        link.add_listener(telemetry.update)
        status = link.wait_vehicle(WAIT_S)
        assert status.mav_type == 11  # MAV_TYPE_SURFACE_BOAT
        # As Rover, the stub sends AIS_VESSEL only when asked (SET_MESSAGE_INTERVAL 301),
        # as the runtime's vehicle session asks for it: ask for the runtime's rates.
        link.request_rates(DEFAULT_MESSAGE_RATES_HZ)
        assert wait_until(
            lambda: telemetry.fresh(link.now_s()) and telemetry.traffic(link.now_s()), WAIT_S
        )
        state = telemetry.state(link.now_s())
        assert abs(state.x_m) < 0.05 and abs(state.y_m) < 0.05  # the scenario's start
        assert state.yaw_rad == pytest.approx(0.0, abs=1e-3)
        (contact,) = telemetry.traffic(link.now_s())
        assert math.hypot(contact.x_m - 15.0, contact.y_m - 10.0) < 0.05
        assert contact.speed_m_s == 0.0
        # the recommended set-up; a generous per-try wait (the default 1 s is the boat's)
        assert link.param_get("RC_OVERRIDE_TIME", timeout_s=10.0) == 0.5
    finally:
        if link is not None:
            link.close()
        proc.terminate()
        proc.wait(timeout=WAIT_S)
    assert proc.returncode == 0
