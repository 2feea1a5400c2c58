"""Perception messages at the bridge (issue 15 item 4): OBSTACLE_DISTANCE sectors clustered
into objects and OBSTACLE_DISTANCE_3D points grouped by id, both turned from the sender's
frame (body FRD, north-aligned, local NED) into ENU with the own ship's pose."""

from __future__ import annotations

import math

import numpy as np
import pytest

from seadrone.firmware_bridge.mavlink.clock import LockstepClock
from seadrone.firmware_bridge.mavlink.codec import Codec, mavlink2
from seadrone.firmware_bridge.mavlink.link import Link, LinkSettings
from seadrone.firmware_bridge.mavlink.perception import (
    DEFAULT_PERCEPTION_COMPONENT,
    PerceptionInput,
    PerceptionSettings,
)
from seadrone.firmware_bridge.mavlink.transport import MemoryTransport
from seadrone.firmware_bridge.sitl.perception import PerceptionModel, PerceptionSensor, SeenObject
from seadrone.firmware_bridge.sitl.stub import SitlStub, StubObstacle, StubWorld

NO_RETURN = 65535
#: The own ship at (10, 20) ENU heading north (ENU yaw 90°).
POSE = (10.0, 20.0, math.pi / 2.0)


def _sectors(returns: dict[int, int], frame: int, increment_deg: float = 5.0, offset_deg=0.0):
    distances = [NO_RETURN] * 72
    for j, cm in returns.items():
        distances[j] = cm
    return mavlink2.MAVLink_obstacle_distance_message(
        0,
        mavlink2.MAV_DISTANCE_SENSOR_LASER,
        distances,
        0,
        20,
        10_000,
        increment_deg,
        offset_deg,
        frame,
    )


def _point(obstacle_id: int, x: float, y: float, frame: int, time_boot_ms: int = 1000):
    return mavlink2.MAVLink_obstacle_distance_3d_message(
        time_boot_ms,
        mavlink2.MAV_DISTANCE_SENSOR_UNKNOWN,
        frame,
        obstacle_id,
        x,
        y,
        0.0,
        0.0,
        80.0,
    )


def _input(pose=POSE) -> PerceptionInput:
    return PerceptionInput(lambda _t: pose, PerceptionSettings(cluster_gap_m=2.0))


def test_adjacent_sectors_at_one_range_are_one_object_placed_by_the_boats_heading():
    inp = _input()
    # body FRD, clockwise from the bow: 3 sectors around the bow at 30 m, 3 around 90° (to
    # starboard) at 20 m, and one lone return astern
    msg = _sectors(
        {71: 3000, 0: 3000, 1: 3000, 17: 2000, 18: 2000, 19: 2000, 36: 4000},
        mavlink2.MAV_FRAME_BODY_FRD,
    )
    inp.update(msg, 5.0)
    dets = sorted(inp.take(), key=lambda d: d.y_m)
    assert len(dets) == 3  # the bow cluster wraps from sector 71 to 1: one object
    astern, starboard, ahead = dets
    # heading north: ahead is north, starboard is east, astern is south
    assert (ahead.x_m, ahead.y_m) == pytest.approx((10.0, 20.0 + 30.0), abs=0.2)
    assert (starboard.x_m, starboard.y_m) == pytest.approx((10.0 + 20.0, 20.0), abs=0.2)
    assert (astern.x_m, astern.y_m) == pytest.approx((10.0, 20.0 - 40.0), abs=1e-6)
    # the spread of three 5° sectors at 30 m: ±2.6 m about the centre
    assert ahead.radius_m == pytest.approx(30.0 * math.sin(math.radians(5.0)), rel=0.05)
    assert astern.radius_m == PerceptionSettings().min_radius_m
    assert all(d.time_s == 5.0 and d.sensor_id is None for d in dets)


def test_a_range_step_between_adjacent_sectors_separates_two_objects():
    inp = _input()
    inp.update(_sectors({0: 3000, 1: 3000, 2: 1500, 3: 1500}, mavlink2.MAV_FRAME_BODY_FRD), 0.0)
    assert len(inp.take()) == 2


def test_north_aligned_sectors_ignore_the_heading_and_bad_messages_are_refused():
    inp = _input()
    inp.update(_sectors({18: 2000}, mavlink2.MAV_FRAME_GLOBAL), 0.0)  # 90° from north: east
    (d,) = inp.take()
    assert (d.x_m, d.y_m) == pytest.approx((30.0, 20.0), abs=1e-6)
    inp.update(_sectors({0: 2000}, mavlink2.MAV_FRAME_LOCAL_NED), 0.0)  # no sector frame
    inp.update(_sectors({0: 2000}, mavlink2.MAV_FRAME_BODY_FRD, increment_deg=0.0), 0.0)
    assert inp.take() == [] and inp.refused == 2


def test_sectors_are_read_as_ardupilots_proximity_library_reads_them():
    """AP_Proximity_MAV::handle_msg (ArduPilot 085f9aa): the integer ``increment`` when
    ``increment_f`` is 0; round(360 / increment) sectors (here 36: entries beyond are not
    read); sector j centred at j * increment + angle_offset clockwise from the bow; 0,
    UINT16_MAX and ranges below ``min_distance`` or above ``max_distance`` (cm) are skipped,
    a range of exactly max_distance is a return."""
    distances = [NO_RETURN] * 72
    distances[9] = 3000  # 9 * 10 + 5 = 95 deg: abaft the starboard beam
    distances[27] = 5000  # = max_distance: kept, at 275 deg
    distances[0] = 50  # below min_distance
    distances[3] = 6000  # above max_distance
    distances[6] = 0  # no return
    distances[40] = 2000  # beyond the 36 sectors a 10-degree increment has
    msg = mavlink2.MAVLink_obstacle_distance_message(
        0,
        mavlink2.MAV_DISTANCE_SENSOR_LASER,
        distances,
        10,
        100,
        5000,
        0.0,
        5.0,
        mavlink2.MAV_FRAME_BODY_FRD,
    )
    inp = _input()
    inp.update(msg, 1.0)
    dets = sorted(inp.take(), key=lambda d: d.x_m)
    assert len(dets) == 2 and inp.refused == 0
    port, starboard = dets  # heading north: the bow is north, starboard east
    b95, b275 = math.radians(95.0), math.radians(275.0)
    assert (starboard.x_m, starboard.y_m) == pytest.approx(
        (10.0 + 30.0 * math.sin(b95), 20.0 + 30.0 * math.cos(b95)), abs=1e-6
    )
    assert (port.x_m, port.y_m) == pytest.approx(
        (10.0 + 50.0 * math.sin(b275), 20.0 + 50.0 * math.cos(b275)), abs=1e-6
    )


def test_3d_points_of_one_id_are_one_object_whose_size_is_their_spread():
    inp = _input()
    frd = mavlink2.MAV_FRAME_BODY_FRD
    for x, y in ((25.0, 5.0), (25.0, 2.0), (25.0, 8.0)):  # centre and two edges, 3 m apart
        inp.update(_point(7, x, y, frd), 1.0)
    inp.update(_point(8, 10.0, -4.0, mavlink2.MAV_FRAME_LOCAL_NED), 1.0)  # 10 N, 4 W
    inp.update(_point(9, 1.0, 1.0, mavlink2.MAV_FRAME_GLOBAL), 1.0)  # not a relative frame
    a, b = inp.take()
    # heading north: forward 25 = north, 5 to starboard = east
    assert (a.sensor_id, a.x_m, a.y_m) == pytest.approx((7, 15.0, 45.0))
    assert a.radius_m == pytest.approx(3.0)
    assert (b.sensor_id, b.x_m, b.y_m) == pytest.approx((8, 6.0, 30.0))
    assert inp.refused == 1


def test_nothing_is_placed_without_the_own_ships_pose():
    inp = _input(pose=None)
    inp.update(_point(1, 5.0, 0.0, mavlink2.MAV_FRAME_BODY_FRD), 0.0)
    assert inp.take() == [] and inp.refused == 1


# --- the stub's perception computer and the link ---------------------------------------------


def _stub_frames(model: PerceptionModel, obstacles, seconds: float):
    wire = MemoryTransport()
    world = StubWorld(
        start_state=(0.0, 0.0, math.pi / 2.0, 0.0, 0.0, 0.0), obstacles=obstacles, perception=model
    )
    stub = SitlStub(world, wire)
    for _ in range(int(round(seconds / stub.settings.physics_step_s))):
        stub.tick()
    return stub, Codec(255, 190).decode(wire.take_sent())


def test_the_stub_sends_what_its_sensor_sees_from_the_perception_component_and_no_ais_for_it():
    model = PerceptionModel(fov_deg=120.0, range_m=80.0, position_sigma_m=0.0, p_detect=1.0)
    ahead = StubObstacle(0.0, 40.0, 2.0, ais=False)  # 40 m ahead (heading north)
    astern = StubObstacle(0.0, -40.0, 2.0)  # out of view
    stub, msgs = _stub_frames(model, [ahead, astern], 2.0)
    points = [m for m in msgs if m.get_type() == "OBSTACLE_DISTANCE_3D"]
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in points} == {
        (stub.system_id, DEFAULT_PERCEPTION_COMPONENT)
    }
    assert {m.obstacle_id for m in points} == {1}  # the vessel ahead only
    assert len(points) == 3 * stub.perception.scans  # centre + two edges, every scan at 2 Hz
    assert stub.perception.scans == 5  # t = 0, 0.5, ..., 2.0
    # decoded at the bridge: the object where the world has it, its size from the points
    inp = PerceptionInput(lambda _t: (0.0, 0.0, math.pi / 2.0))
    for m in points[:3]:
        inp.update(m, 0.0)
    (d,) = inp.take()
    assert (d.x_m, d.y_m, d.radius_m) == pytest.approx((0.0, 40.0, 2.0), abs=1e-4)
    assert len(stub.ais.vessels) == 1  # AIS only from the vessel that has it


def test_the_stubs_scan_mode_sends_one_sector_scan_the_bridge_decodes_into_one_detection_each():
    # A lidar-like sensor: 120 deg in 5 deg sectors, 80 m; three objects in view (one near the
    # edge of the view, one small and far), one astern. Heading north, so body FRD x = north.
    model = PerceptionModel(
        fov_deg=120.0,
        range_m=80.0,
        position_sigma_m=0.0,
        p_detect=1.0,
        message="obstacle_distance",
        sector_deg=5.0,
    )
    objects = [
        StubObstacle(0.0, 40.0, 2.0, ais=False),  # dead ahead, straddling sectors 11 and 12
        StubObstacle(30.0, 30.0, 3.0, ais=False),  # 45 deg to starboard
        StubObstacle(-60.0, 50.0, 1.0, ais=False),  # 50 deg to port, 78 m: 1.5 deg wide
        StubObstacle(0.0, -40.0, 2.0, ais=False),  # astern: out of view
    ]
    stub, msgs = _stub_frames(model, objects, 2.0)
    scans = [m for m in msgs if m.get_type() == "OBSTACLE_DISTANCE"]
    assert not [m for m in msgs if m.get_type() == "OBSTACLE_DISTANCE_3D"]
    assert len(scans) == stub.perception.scans == 5  # one message per scan
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in scans} == {
        (stub.system_id, DEFAULT_PERCEPTION_COMPONENT)
    }
    m = scans[0]
    # 24 sectors over the view centred on the bow, the rest unused; the message's own fields
    assert (m.increment_f, m.increment, m.angle_offset) == (5.0, 5, -57.5)
    assert m.frame == mavlink2.MAV_FRAME_BODY_FRD and (m.min_distance, m.max_distance) == (10, 8000)
    assert list(m.distances[24:]) == [NO_RETURN] * 48
    assert 8001 in m.distances[:24]  # max_distance + 1: looked, nothing there
    inp = PerceptionInput(lambda _t: (0.0, 0.0, math.pi / 2.0))
    inp.update(m, 0.0)
    got = sorted(inp.take(), key=lambda d: d.x_m)
    assert inp.refused == 0 and len(got) == 3  # one per object in view, none astern
    sector_rad = math.radians(5.0)
    for d, ob in zip(got, sorted(objects[:3], key=lambda o: o.x_m), strict=True):
        # on the object's near side: within its radius plus one sector's arc of its centre
        dist = math.hypot(ob.x_m, ob.y_m)
        assert math.hypot(d.x_m - ob.x_m, d.y_m - ob.y_m) <= ob.radius_m + dist * sector_rad
        assert math.hypot(d.x_m, d.y_m) <= dist  # never beyond the centre
        assert d.source == "obstacle_distance" and d.sensor_id is None
    # the nearest edge is measured, not the centre: dead ahead, 38 m (40 - 2) in its sectors
    ahead = got[1]
    assert math.hypot(ahead.x_m, ahead.y_m) == pytest.approx(38.0, abs=0.1)


def test_the_sensor_models_misses_noise_and_false_alarm_rate():
    model = PerceptionModel(
        fov_deg=90.0,
        range_m=50.0,
        position_sigma_m=1.0,
        p_detect=0.8,
        false_alarm_per_min=6.0,
        rate_hz=2.0,
        seed=3,
    )
    sensor = PerceptionSensor(model)
    objects = [SeenObject(30.0, 0.0, 1.0), SeenObject(-30.0, 0.0, 1.0)]  # ahead, astern
    real, errors = 0, []
    scans = 7200  # one hour at 2 Hz
    for k in range(scans):
        for s in sensor.scan(0.5 * k, (0.0, 0.0), 0.0, objects):  # heading east
            if not s.false_alarm:
                assert s.sensor_id == 1  # never the one astern
                real += 1
                errors.append(s.x_fwd_m - 30.0)
            else:
                assert math.hypot(s.x_fwd_m, s.y_right_m) <= 50.0
                assert abs(math.degrees(math.atan2(s.y_right_m, s.x_fwd_m))) <= 45.0
    assert real / scans == pytest.approx(0.8, abs=0.02)
    assert float(np.std(errors)) == pytest.approx(1.0, abs=0.05)
    assert sensor.false_alarms == pytest.approx(6.0 * 60, rel=0.15)  # Poisson: 360 ± 19


def test_the_link_gives_the_perception_components_frames_only_to_its_listener():
    wire = MemoryTransport()
    link = Link(LinkSettings("lockstep"), wire, LockstepClock(0.02), io_thread=False)
    seen, perceived = [], []
    link.add_listener(lambda m, _t: seen.append(m.get_type()))
    link.add_component_listener(DEFAULT_PERCEPTION_COMPONENT, lambda m, _t: perceived.append(m))
    link.open()
    jetson = Codec(1, DEFAULT_PERCEPTION_COMPONENT)
    other = Codec(1, 42)
    heartbeat = mavlink2.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 3)
    wire.inbox += jetson.encode(_point(1, 5.0, 0.0, mavlink2.MAV_FRAME_BODY_FRD))
    wire.inbox += jetson.encode(heartbeat)
    wire.inbox += other.encode(heartbeat)
    link.pump()
    assert [m.get_type() for m in perceived] == ["OBSTACLE_DISTANCE_3D", "HEARTBEAT"]
    assert seen == [] and not link.vehicle().alive  # no telemetry, no vehicle heartbeat
    stats = link.stats()
    assert stats.component_frames == 2 and stats.impostor_frames == 1
