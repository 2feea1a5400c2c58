"""Missions end to end: a ground station (pymavlink mavutil over UDP) uploads a mission to the
SITL stub, the runtime process (`seadrone run --sim-arm`, `[mission] source = "vehicle"`, on
the stub's pty) downloads and flies it, and reports MISSION_CURRENT / MISSION_ITEM_REACHED,
which the stub records and relays to the ground station. A changed mission is picked up.

Real time: the missions are short (three legs of ~25 m at 2 m/s).
"""

from __future__ import annotations

import contextlib
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from seadrone.firmware_bridge.codec import mavlink2
from seadrone.firmware_bridge.mission import MissionItem
from seadrone.firmware_bridge.pty_link import open_pty_pair
from seadrone.firmware_bridge.stub import FanoutTransport, SitlStub
from seadrone.firmware_bridge.telemetry import enu_to_geodetic
from seadrone.firmware_bridge.transport import FdTransport, UdpTransport
from seadrone.runtime.hil import (
    DEFAULT_ORIGIN,
    RUNTIME_NICE,
    LineCollector,
    dump_toml,
    prioritise,
    recommended_stub_settings,
    runtime_command,
    runtime_config_for_scenario,
    world_from_scenario,
)
from seadrone.runtime.scenario import load_scenario

from .conftest import WAIT_S, wait_until

pytestmark = pytest.mark.hil

GCS_SYSTEM = 250  # not the runtime's 255 (SYSID_MYGCS), as a second ground station would be
FLY_TIMEOUT_S = 90.0

SCENARIO = """
name = "hil-mission"
vessel = "wamv"
duration_s = 300.0

[start]
x = 0.0
y = 0.0
yaw_deg = 90.0

[goal]
x = 0.0
y = 10.0
"""


def _wp(seq: int, x_m: float, y_m: float) -> MissionItem:
    lat, lon, _ = enu_to_geodetic(x_m, y_m, 0.0, DEFAULT_ORIGIN)
    return MissionItem.waypoint(seq, lat, lon, acceptance_radius_m=2.5)


#: Home (item 0, ArduPilot's), a speed for the legs after it, three waypoints ~25 m apart.
MISSION_A = [
    _wp(0, 0.0, 0.0),
    MissionItem.change_speed(1, 2.0),
    _wp(2, 0.0, 25.0),
    _wp(3, 20.0, 40.0),
    _wp(4, 20.0, 60.0),
]


@dataclass
class MissionRig:
    stub: SitlStub
    proc: subprocess.Popen[str]
    out: LineCollector
    gcs: Any
    work: Path

    def events(self, name: str) -> list[dict[str, Any]]:
        return [e for e in self.out.events() if e.get("event") == name]

    def tail(self) -> str:
        return "\n".join(self.out.lines[-20:])

    def upload(self, items: list[MissionItem]) -> None:
        """The ground station's side of the mission protocol, with mavutil."""
        conn = self.gcs
        conn.mav.mission_count_send(1, 1, len(items), 0)
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            msg = conn.recv_match(
                type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                blocking=True,
                timeout=1.0,
            )
            if msg is None or msg.target_system != GCS_SYSTEM:
                continue
            if msg.get_type() == "MISSION_ACK":
                assert msg.type == mavlink2.MAV_MISSION_ACCEPTED, msg
                return
            conn.mav.send(items[msg.seq].to_message(1, 1))
        raise AssertionError("upload did not finish")

    def relayed_reached(self) -> list[int]:
        seqs = []
        while (m := self.gcs.recv_match(type="MISSION_ITEM_REACHED", blocking=False)) is not None:
            seqs.append(int(m.seq))
        return seqs


@pytest.fixture
def mission_rig(tmp_path: Path, mavutil_v2: Any) -> Iterator[MissionRig]:
    scenario_path = tmp_path / "mission.toml"
    scenario_path.write_text(SCENARIO)
    sc = load_scenario(scenario_path)
    pair = open_pty_pair(tmp_path / "ttyHIL")
    udp = UdpTransport("127.0.0.1", 0, listen=True)
    udp.open()
    line = FanoutTransport([FdTransport(pair.master_fd, "pty"), udp])
    stub = SitlStub(world_from_scenario(sc, seed=3), line, recommended_stub_settings())
    stub.start()
    gcs = mavutil_v2.mavlink_connection(
        f"udpout:127.0.0.1:{udp.port}", source_system=GCS_SYSTEM, source_component=190
    )
    proc: subprocess.Popen[str] | None = None
    try:
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:  # udpout: speak first so the stub learns us
            gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
            if gcs.wait_heartbeat(timeout=0.5) is not None:
                break
        config = runtime_config_for_scenario(
            sc,
            pair.path,
            115200,
            "wamv",
            tlog_path=str(tmp_path / "runtime.tlog"),
            log_path=str(tmp_path / "runtime.jsonl"),
        )
        config["mission"] = {"source": "vehicle", "poll_period_s": 2.0}
        (tmp_path / "runtime.toml").write_text(dump_toml(config))
        proc = subprocess.Popen(
            runtime_command(tmp_path / "runtime.toml", tmp_path / "summary.json"),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert proc.stderr is not None
        prioritise(proc.pid, RUNTIME_NICE)
        yield MissionRig(stub, proc, LineCollector(proc.stderr), gcs, tmp_path)
    finally:
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=15.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=15.0)
        with contextlib.suppress(Exception):
            gcs.close()
        stub.stop()
        pair.close()


def test_uploaded_mission_is_downloaded_flown_and_every_item_reported(mission_rig):
    r = mission_rig
    r.upload(MISSION_A)
    assert r.stub.mission_version == 1
    relayed: list[int] = []

    def done() -> bool:
        relayed.extend(r.relayed_reached())
        return r.stub.mission_reached() == [1, 2, 3, 4]

    assert wait_until(done, FLY_TIMEOUT_S), f"reached {r.stub.mission_reached()}\n{r.tail()}"
    x, y = r.stub.truth_state[:2]
    assert np.hypot(x - 20.0, y - 60.0) <= 3.0, (x, y)
    currents = [rep.seq for rep in r.stub.mission_reports if rep.kind == "current"]
    assert {2, 3, 4} <= set(currents)
    assert wait_until(
        lambda: (relayed.extend(r.relayed_reached()), set(relayed) >= {1, 2, 3, 4})[1], 5.0
    )
    flying = [e for e in r.events("mission") if str(e.get("msg", "")).startswith("flying")]
    assert flying and flying[0]["waypoints"] == [2, 3, 4]


def test_changed_mission_is_picked_up_and_flown_from_where_the_boat_is(mission_rig):
    r = mission_rig
    r.upload(MISSION_A)
    assert wait_until(lambda: 2 in r.stub.mission_reached(), FLY_TIMEOUT_S), r.tail()
    x0, y0 = r.stub.truth_state[:2]
    mission_b = [_wp(0, 0.0, 0.0), _wp(1, x0 - 15.0, y0 + 10.0), _wp(2, x0 - 15.0, y0 + 30.0)]
    r.upload(mission_b)
    version_b = r.stub.mission_version
    assert version_b == 2
    assert wait_until(lambda: r.stub.mission_reached(version_b) == [1, 2], FLY_TIMEOUT_S), (
        f"{r.stub.mission_reached(version_b)}\n{r.tail()}"
    )
    x, y = r.stub.truth_state[:2]
    assert np.hypot(x - (x0 - 15.0), y - (y0 + 30.0)) <= 3.0, (x, y)
    assert any("changed" in str(e.get("msg", "")) for e in r.events("mission")), r.tail()
    assert 3 not in r.stub.mission_reached(version_b)  # mission A's later items were dropped
