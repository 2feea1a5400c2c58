"""The AIS hull (issue 13, item 1 end): the planner's circle is placed from the antenna
offsets (bow/stern/port/starboard) and the heading, and dimensions beyond what an AIS report
can carry or a ship can be are discarded and counted, so one absurd report cannot become a
62 km obstacle."""

from __future__ import annotations

import math

import pytest

from seadrone.firmware_bridge.mavlink.codec import mavlink2
from seadrone.firmware_bridge.mavlink.telemetry import (
    MAX_AIS_BEAM_M,
    MAX_AIS_LENGTH_M,
    Telemetry,
    TelemetrySettings,
)
from seadrone.firmware_bridge.vessel.frames import GeodeticOrigin, enu_to_geodetic

ORIGIN = GeodeticOrigin(63.4389, 10.3995, 0.0)
FLAGS = (
    mavlink2.AIS_FLAGS_VALID_COG
    | mavlink2.AIS_FLAGS_VALID_VELOCITY
    | mavlink2.AIS_FLAGS_VALID_DIMENSIONS
)


def ais(
    x_m, y_m, bow, stern, port, starboard, *, cog=9000, heading=9000, mmsi=970000001, flags=FLAGS
):
    lat, lon, _ = enu_to_geodetic(x_m, y_m, 0.0, ORIGIN)
    return mavlink2.MAVLink_ais_vessel_message(
        mmsi, round(lat * 1e7), round(lon * 1e7), cog, heading, 200, 0, 0, 0,
        bow, stern, port, starboard, b"", b"SHIP", 0, flags,
    )  # fmt: skip


def contact_of(msg):
    tel = Telemetry(TelemetrySettings(origin=ORIGIN))
    tel.update(msg, 1.0)
    (c,) = tel.traffic(1.0)
    return tel, c


def test_hull_centre_is_placed_from_the_antenna_offsets_along_the_heading():
    # Antenna 100 m from the bow, 20 m from the stern, 5 m from port, 15 m from starboard;
    # heading east (90 deg): the hull's centre is 40 m ahead (east) and 5 m to starboard
    # (south) of the antenna.
    _, c = contact_of(ais(0.0, 0.0, 100, 20, 5, 15, heading=9000))
    assert c.centre_xy_m == (pytest.approx(40.0, abs=0.05), pytest.approx(-5.0, abs=0.05))
    assert c.radius_m == pytest.approx(0.5 * math.hypot(120.0, 20.0))
    # The whole rectangle lies inside the circle (the old antenna-centred, length/2 circle
    # left the bow 100 m from a 60 m circle's centre).
    cx, cy = c.centre_xy_m
    for ahead, stbd in ((100, 15), (100, -5), (-20, 15), (-20, -5)):
        corner = (ahead, -stbd)  # east = ahead, north = -starboard at heading 90
        assert math.hypot(corner[0] - cx, corner[1] - cy) <= c.radius_m + 0.05
    # Heading north: 40 m north and 5 m east.
    _, c = contact_of(ais(0.0, 0.0, 100, 20, 5, 15, heading=0))
    assert c.centre_xy_m == (pytest.approx(5.0, abs=0.05), pytest.approx(40.0, abs=0.05))


def test_course_stands_in_for_an_unknown_heading_and_neither_centres_on_the_antenna():
    _, c = contact_of(ais(0.0, 0.0, 100, 20, 5, 15, cog=18000, heading=36000))
    assert c.centre_xy_m == (pytest.approx(-5.0, abs=0.05), pytest.approx(-40.0, abs=0.05))
    flags = FLAGS & ~mavlink2.AIS_FLAGS_VALID_COG
    _, c = contact_of(ais(0.0, 0.0, 100, 20, 5, 15, heading=36000, flags=flags))
    assert c.centre_xy_m == (pytest.approx(0.0, abs=0.05), pytest.approx(0.0, abs=0.05))
    assert c.radius_m == pytest.approx(math.hypot(100.0, 15.0))  # any orientation


def test_unknown_dimensions_leave_the_radius_to_the_tracker_default():
    _, c = contact_of(ais(10.0, 0.0, 0, 0, 0, 0))
    assert c.radius_m is None and c.centre_xy_m[0] == pytest.approx(10.0, abs=0.05)


@pytest.mark.parametrize(
    "dims",
    [
        (65535, 65535, 255, 255),  # the 62 km report of issue 13
        (512, 0, 0, 0),  # beyond ITU-R M.1371's 9-bit field
        (300, 250, 10, 10),  # 550 m long
        (10, 10, 50, 50),  # 100 m wide
    ],
)
def test_implausible_dimensions_are_discarded_and_counted(dims):
    tel, c = contact_of(ais(40.0, 0.0, *dims))
    assert tel.implausible_ais == 1
    assert c.radius_m is None and c.length_m == 0.0
    assert c.centre_xy_m == (pytest.approx(40.0, abs=0.05), pytest.approx(0.0, abs=0.05))


def test_the_largest_plausible_hull_is_bounded():
    tel, c = contact_of(ais(0.0, 0.0, 250, 250, 40, 40))
    assert tel.implausible_ais == 0
    assert c.radius_m == pytest.approx(0.5 * math.hypot(MAX_AIS_LENGTH_M, MAX_AIS_BEAM_M))
    assert c.radius_m < 255.0


# --- vehicle timestamps are monotonic (issue 13, item 1) ---------------------------------


def _gpi(x_m: float, t_ms: int):
    lat, lon, _ = enu_to_geodetic(x_m, 0.0, 0.0, ORIGIN)
    return mavlink2.MAVLink_global_position_int_message(
        t_ms, round(lat * 1e7), round(lon * 1e7), 0, 0, 0, 0, 0, 65535
    )


def test_an_older_time_boot_ms_is_dropped_and_a_reboot_is_taken_after_three_frames():
    tel = Telemetry(TelemetrySettings(origin=ORIGIN))
    tel.update(mavlink2.MAVLink_attitude_message(1000, 0, 0, 0, 0, 0, 0), 1.0)
    tel.update(_gpi(10.0, 5000), 1.0)
    tel.update(_gpi(99.0, 4900), 1.1)  # out of order / replayed: dropped, counted
    assert tel.backwards == 1
    assert tel.state(1.1).x_m == pytest.approx(10.0, abs=0.01)
    # The vehicle rebooted: its clock starts again and moves on; taken at the third frame.
    for k, t_ms in enumerate((100, 200, 300)):
        tel.update(_gpi(20.0 + k, t_ms), 1.2 + 0.1 * k)
    assert tel.backwards == 3
    assert tel.state(1.4).x_m == pytest.approx(22.0, abs=0.01)
