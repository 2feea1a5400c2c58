"""Missions end to end: a ground station (pymavlink mavutil over UDP) uploads a mission to the
SITL stub, the runtime process (`seadrone run --sim-arm`, `[mission] source = "vehicle"`, on
the stub's pty) downloads and flies it, and reports MISSION_CURRENT / MISSION_ITEM_REACHED,
which the stub records and relays to the ground station. The flown track (the stub's truth)
is scored by the same cross-track code as the simulated path scenarios
(``runtime.baseline.path_following_metrics``) against the issue's bounds + 0.2 m. A changed
mission is picked up.

Real time: the survey is ~95 m at 1.5 m/s (~75 s); the changed-mission test flies three
legs of ~25 m at 2 m/s.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from seadrone.firmware_bridge.mavlink.codec import mavlink2
from seadrone.firmware_bridge.mavlink.mission import MissionItem
from seadrone.firmware_bridge.mavlink.transport import FdTransport, UdpTransport
from seadrone.firmware_bridge.sitl.pty import open_pty_pair
from seadrone.firmware_bridge.sitl.stub import FanoutTransport, SitlStub
from seadrone.firmware_bridge.vessel.frames import enu_to_geodetic
from seadrone.runtime.control.route import Pose, Waypoint
from seadrone.runtime.evaluation.baseline import path_following_metrics
from seadrone.runtime.evaluation.hil import (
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
from seadrone.runtime.evaluation.results import History
from seadrone.runtime.evaluation.scenario import Scenario, load_scenario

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


#: A small lawn-mower survey at the path scenarios' 1.5 m/s: two 40 m lines 15 m apart and the
#: 15 m leg between them, so the track has straight legs to score and two 90-degree turns.
SURVEY_SPEED_M_S = 1.5
MISSION_SURVEY = [
    _wp(0, 0.0, 0.0),
    MissionItem.change_speed(1, SURVEY_SPEED_M_S),
    _wp(2, 0.0, 40.0),
    _wp(3, 15.0, 40.0),
    _wp(4, 15.0, 0.0),
]
SURVEY_TIMEOUT_S = 120.0
#: Issue 5's simulate bounds (mean on the straight legs 0.3 m, max 1.5 m) + 0.2 m for what
#: HIL adds: GPS and compass noise, the position filter, a real-time loop over a serial line.
HIL_STRAIGHT_MEAN_M = 0.3 + 0.2
HIL_MAX_M = 1.5 + 0.2
RECORD_PERIOD_S = 0.1  # as runtime/evaluation/hil.py records the truth


@dataclass
class MissionRig:
    stub: SitlStub
    proc: subprocess.Popen[str]
    out: LineCollector
    gcs: Any
    work: Path
    scenario: Scenario

    def log_records(self) -> list[dict[str, Any]]:
        """The runtime's JSON-lines log so far (every level, one record per step included)."""
        lines = (self.work / "runtime.jsonl").read_text(encoding="utf-8").splitlines()
        return [json.loads(line) for line in lines if line.strip()]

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


@dataclass
class TruthRecorder:
    """The stub's truth, sampled every ``RECORD_PERIOD_S`` of its clock once the runtime has
    engaged (before that the boat waits at rest for its mission: no path to score yet)."""

    rig: MissionRig
    history: History
    engaged: dict[str, Any] | None = None

    def sample(self) -> None:
        r = self.rig
        if self.engaged is None:
            self.engaged = next(iter(r.events("engaged")), None)
            if self.engaged is None:
                return
        t = r.stub.time_s
        if self.history.t_s and t - self.history.t_s[-1] < RECORD_PERIOD_S:
            return
        state = r.stub.truth_state
        self.history.add(t, state, r.stub.thrust_n, 0.0, "solved", 0, 0.0, np.zeros((0, 2)))

    def flown_route(self, base: Scenario) -> Scenario:
        """The route the runtime flew: from where it engaged (its own estimate of the boat's
        position) through the waypoints it logged, at the mission's speed."""
        assert self.engaged is not None
        x0, y0, yaw0 = (float(v) for v in self.engaged["start"][:3])
        wps = tuple(Waypoint(x, y, SURVEY_SPEED_M_S) for x, y in self.engaged["route"])
        return replace(
            base,
            start_state=(x0, y0, yaw0, 0.0, 0.0, 0.0),
            waypoints=wps,
            goal=Pose(wps[-1].x_m, wps[-1].y_m, None),
        )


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
        yield MissionRig(stub, proc, LineCollector(proc.stderr), gcs, tmp_path, sc)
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


#: Both run in lockstep in `make test` (test_lockstep_mission.py); real time with make hil.
@pytest.mark.hil_full
def test_uploaded_mission_is_downloaded_flown_and_every_item_reported(mission_rig):
    """Issue 5 in HIL: the survey is flown to the end, every item is reported reached, and the
    track keeps the simulate bounds + 0.2 m (scored like the path scenarios)."""
    r = mission_rig
    r.upload(MISSION_SURVEY)
    assert r.stub.mission_version == 1
    relayed: list[int] = []
    truth = TruthRecorder(r, History())

    def done() -> bool:
        truth.sample()
        relayed.extend(r.relayed_reached())
        return r.stub.mission_reached() == [1, 2, 3, 4]

    assert wait_until(done, SURVEY_TIMEOUT_S), f"reached {r.stub.mission_reached()}\n{r.tail()}"
    x, y = r.stub.truth_state[:2]
    assert np.hypot(x - 15.0, y - 0.0) <= 3.0, (x, y)
    currents = [rep.seq for rep in r.stub.mission_reports if rep.kind == "current"]
    assert {2, 3, 4} <= set(currents)
    assert wait_until(
        lambda: (relayed.extend(r.relayed_reached()), set(relayed) >= {1, 2, 3, 4})[1], 5.0
    )
    flying = [e for e in r.events("mission") if str(e.get("msg", "")).startswith("flying")]
    assert flying and flying[0]["waypoints"] == [2, 3, 4]

    m = path_following_metrics(truth.flown_route(r.scenario), truth.history)
    print(f"HIL survey path following: {m}")
    assert m["straight_fraction"] >= 0.2, m  # there are legs to score
    assert m["mean_cross_track_straight_m"] <= HIL_STRAIGHT_MEAN_M, m
    assert m["max_cross_track_m"] <= HIL_MAX_M, m

    # The runtime logs its own view of the path errors with every engaged step.
    steps = [rec for rec in r.log_records() if rec.get("event") == "step" and "along_m" in rec]
    assert len(steps) >= 0.5 * len(truth.history.t_s), len(steps)
    along = np.array([rec["along_m"] for rec in steps])
    cross = np.array([rec["cross_track_m"] for rec in steps])
    assert np.all(np.diff(along) >= 0.0)  # progress never goes back
    assert np.all(np.isfinite(cross)) and np.max(np.abs(cross)) <= HIL_MAX_M + 0.5
    assert steps[-1]["remaining_m"] <= 3.0, steps[-1]


@pytest.mark.hil_full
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
