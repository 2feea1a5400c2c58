"""Frame conversions at the bridge, each checked against an independent formula."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from seadrone.firmware_bridge.vessel.frames import (
    GeodeticOrigin,
    body_velocity_from_ground,
    enu_to_geodetic,
    geodetic_to_enu_m,
    ground_velocity_from_body,
    velocity_ned_to_enu,
    wrap_pi,
    yaw_enu_to_ned_rad,
    yaw_ned_to_enu_rad,
    yaw_rate_enu_from_ned,
)

# Derandomised: the same examples on every run and machine; no deadline on a loaded CI box.
deterministic = settings(derandomize=True, deadline=None, database=None, max_examples=200)

angles = st.floats(-4 * math.pi, 4 * math.pi, allow_nan=False)
speeds = st.floats(-20.0, 20.0, allow_nan=False)


def angle_diff(a: float, b: float) -> float:
    return abs(math.atan2(math.sin(a - b), math.cos(a - b)))


@pytest.mark.parametrize(
    ("compass_deg", "enu_deg"),
    [
        (0.0, 90.0),
        (90.0, 0.0),
        (180.0, -90.0),
        (-180.0, -90.0),
        (270.0, -180.0),
        (-90.0, -180.0),
        (45.0, 45.0),
        (135.0, -45.0),
        (-135.0, -135.0),
        (179.9, -89.9),
        (-179.9, -90.1),
    ],
)
def test_ned_yaw_maps_to_enu_yaw_across_plus_minus_180(compass_deg: float, enu_deg: float):
    got = yaw_ned_to_enu_rad(math.radians(compass_deg))
    assert angle_diff(got, math.radians(enu_deg)) < 1e-9
    assert -math.pi <= got < math.pi


@deterministic
@given(angles)
def test_yaw_conversion_is_its_own_inverse_and_wrapped(yaw_rad: float):
    back = yaw_enu_to_ned_rad(yaw_ned_to_enu_rad(yaw_rad))
    assert angle_diff(back, yaw_rad) < 1e-9
    assert -math.pi <= back < math.pi


@deterministic
@given(angles)
def test_yaw_conversion_matches_the_unit_vector_swap(yaw_ned_rad: float):
    # Independent formula: the compass unit vector (north=cos, east=sin) read as ENU.
    east, north = math.sin(yaw_ned_rad), math.cos(yaw_ned_rad)
    assert angle_diff(yaw_ned_to_enu_rad(yaw_ned_rad), math.atan2(north, east)) < 1e-9


def test_wrap_pi_keeps_range_and_value():
    for a in np.linspace(-20, 20, 401):
        w = wrap_pi(float(a))
        assert -math.pi <= w < math.pi
        assert angle_diff(w, float(a)) < 1e-9


def test_yaw_rate_sign_is_flipped_between_frd_and_flu():
    # Turning right (clockwise seen from above) is +yawspeed in FRD and -r in FLU.
    assert yaw_rate_enu_from_ned(0.3) == pytest.approx(-0.3)


def test_heading_north_moving_north_is_pure_surge():
    # Compass 0 (north) = ENU yaw 90 deg; ground velocity 2 m/s north.
    yaw = yaw_ned_to_enu_rad(0.0)
    u, v = body_velocity_from_ground(velocity_ned_to_enu(2.0, 0.0), yaw)
    assert u == pytest.approx(2.0)
    assert v == pytest.approx(0.0, abs=1e-12)


def test_heading_north_moving_west_is_sway_to_port():
    yaw = yaw_ned_to_enu_rad(0.0)
    u, v = body_velocity_from_ground(velocity_ned_to_enu(0.0, -1.5), yaw)
    assert u == pytest.approx(0.0, abs=1e-12)
    assert v == pytest.approx(1.5)  # west is the port side when facing north


@deterministic
@given(speeds, speeds, angles, speeds, speeds)
def test_body_velocity_round_trip_against_a_rotation_matrix(u, v, yaw, ce, cn):
    current = np.array([ce, cn]) * 0.1
    ground = ground_velocity_from_body(u, v, yaw, current)
    rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    np.testing.assert_allclose(ground, rot @ [u, v] + current, atol=1e-9)
    back = body_velocity_from_ground(ground, yaw, current)
    np.testing.assert_allclose(back, [u, v], atol=1e-9)


@deterministic
@given(
    st.floats(-60.0, 60.0),
    st.floats(-179.0, 179.0),
    st.floats(-500.0, 500.0),
    st.floats(-500.0, 500.0),
)
def test_geodetic_round_trip_and_flat_earth_sanity_bound(lat0, lon0, x, y):
    origin = GeodeticOrigin(lat0, lon0, 0.0)
    lat, lon, alt = enu_to_geodetic(x, y, 0.0, origin)
    x2, y2, up = geodetic_to_enu_m(lat, lon, alt, origin)
    assert math.hypot(x2 - x, y2 - y) < 1e-6
    # Independent flat-earth (equirectangular) formula; within 1 km it agrees to ~1e-3.
    earth_radius_m = 6_371_000.0
    x_flat = math.radians(lon - lon0) * math.cos(math.radians(lat0)) * earth_radius_m
    y_flat = math.radians(lat - lat0) * earth_radius_m
    tolerance_m = 0.01 * math.hypot(x, y) + 0.05
    assert abs(x_flat - x) < tolerance_m
    assert abs(y_flat - y) < tolerance_m


def test_one_microdegree_of_latitude_is_about_eleven_centimetres():
    origin = GeodeticOrigin(45.0, 10.0)
    _, north, _ = geodetic_to_enu_m(45.0 + 1e-6, 10.0, 0.0, origin)
    assert north == pytest.approx(0.1111, rel=0.01)


def test_origin_rejects_impossible_latitude():
    with pytest.raises(ValueError, match="latitude"):
        GeodeticOrigin(91.0, 0.0)
