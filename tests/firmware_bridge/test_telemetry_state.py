"""Telemetry messages -> ENU state, with stale and missing data detected, not papered over."""

from __future__ import annotations

import math

import pytest

from seadrone.firmware_bridge.mavlink.codec import mavlink2
from seadrone.firmware_bridge.mavlink.telemetry import StaleTelemetry, Telemetry, TelemetrySettings
from seadrone.firmware_bridge.vessel.frames import GeodeticOrigin, enu_to_geodetic

ORIGIN = GeodeticOrigin(63.4389, 10.3995, 0.0)


def gpi(x_m: float, y_m: float, vn: float = 0.0, ve: float = 0.0, t_ms: int = 1000):
    lat, lon, _ = enu_to_geodetic(x_m, y_m, 0.0, ORIGIN)
    return mavlink2.MAVLink_global_position_int_message(
        t_ms, round(lat * 1e7), round(lon * 1e7), 0, 0, round(vn * 100), round(ve * 100), 0, 65535
    )


def attitude(yaw_ned_rad: float, yawspeed: float = 0.0, t_ms: int = 1000):
    return mavlink2.MAVLink_attitude_message(t_ms, 0.0, 0.0, yaw_ned_rad, 0.0, 0.0, yawspeed)


def fed(**settings) -> Telemetry:
    return Telemetry(TelemetrySettings(origin=ORIGIN, **settings))


def test_state_from_position_attitude_and_velocity():
    tel = fed()
    # Heading north-east (compass 45 deg), moving 2 m/s north, turning right 0.1 rad/s.
    tel.update(gpi(10.0, -5.0, vn=2.0, ve=0.0), 100.0)
    tel.update(attitude(math.radians(45.0), 0.1), 100.0)
    s = tel.state(100.1)
    assert (s.x_m, s.y_m) == (pytest.approx(10.0, abs=0.02), pytest.approx(-5.0, abs=0.02))
    assert s.yaw_rad == pytest.approx(math.radians(45.0))
    assert s.u_m_s == pytest.approx(2.0 * math.cos(math.radians(45.0)), abs=1e-9)
    assert s.v_m_s == pytest.approx(2.0 * math.sin(math.radians(45.0)), abs=1e-9)  # port
    assert s.r_rad_s == pytest.approx(-0.1)
    assert s.as_array().shape == (6,)


def test_local_position_velocity_is_preferred_when_fresh():
    tel = fed()
    tel.update(gpi(0.0, 0.0, vn=1.0), 10.0)
    tel.update(attitude(0.0), 10.0)
    tel.update(mavlink2.MAVLink_local_position_ned_message(1000, 0, 0, 0, 1.234, 0.0, 0.0), 10.0)
    assert tel.state(10.1).u_m_s == pytest.approx(1.234)
    # Once LOCAL_POSITION_NED is stale, GLOBAL_POSITION_INT's velocity is used again.
    tel.update(gpi(0.0, 0.0, vn=1.0), 11.0)
    tel.update(attitude(0.0), 11.0)
    assert tel.state(11.1).u_m_s == pytest.approx(1.0)


def test_missing_messages_are_reported_by_name():
    tel = fed()
    reasons = tel.stale_reasons(0.0)
    assert any("GLOBAL_POSITION_INT: none received" in r for r in reasons)
    assert any("ATTITUDE: none received" in r for r in reasons)
    with pytest.raises(StaleTelemetry) as e:
        tel.state(0.0)
    assert e.value.reasons == reasons


def test_old_attitude_makes_the_state_stale_and_says_how_old():
    tel = fed(max_attitude_age_s=0.5)
    tel.update(gpi(0.0, 0.0), 10.0)
    tel.update(attitude(0.0), 10.0)
    assert tel.fresh(10.4)
    tel.update(gpi(0.0, 0.0), 10.9)
    assert not tel.fresh(11.0)
    (reason,) = tel.stale_reasons(11.0)
    assert reason.startswith("ATTITUDE: 1.00 s old")


def test_no_fix_position_is_refused_not_used_as_the_origin():
    tel = Telemetry()  # origin from the first fix
    tel.update(mavlink2.MAVLink_global_position_int_message(5, 0, 0, 0, 0, 0, 0, 0, 65535), 1.0)
    tel.update(attitude(0.0), 1.0)
    reasons = tel.stale_reasons(1.0)
    assert any("no position fix" in r for r in reasons)
    assert any("no origin" in r for r in reasons)
    assert tel.origin is None


def test_first_fix_becomes_the_origin_when_none_is_configured():
    tel = Telemetry()
    tel.update(gpi(25.0, 40.0), 1.0)
    tel.update(attitude(0.0), 1.0)
    s = tel.state(1.0)
    assert (s.x_m, s.y_m) == (pytest.approx(0.0, abs=1e-6), pytest.approx(0.0, abs=1e-6))


def test_non_finite_attitude_is_a_reason_and_a_later_good_one_clears_it():
    tel = fed()
    tel.update(gpi(0.0, 0.0), 1.0)
    tel.update(attitude(math.nan), 1.0)
    assert any("non-finite yaw" in r for r in tel.stale_reasons(1.0))
    tel.update(attitude(0.2), 1.1)
    assert tel.fresh(1.1)


def test_ais_vessel_becomes_a_contact_in_the_local_frame():
    tel = fed()
    lat, lon, _ = enu_to_geodetic(30.0, 40.0, 0.0, ORIGIN)
    flags = (
        mavlink2.AIS_FLAGS_VALID_COG
        | mavlink2.AIS_FLAGS_VALID_VELOCITY
        | mavlink2.AIS_FLAGS_VALID_DIMENSIONS
    )
    tel.update(
        mavlink2.MAVLink_ais_vessel_message(
            970000001,
            round(lat * 1e7),
            round(lon * 1e7),
            27000,
            27000,
            150,
            0,
            0,
            0,
            3,
            3,
            2,
            2,
            b"",
            b"FERRY",
            0,
            flags,
        ),
        5.0,
    )
    (c,) = tel.traffic(5.5)
    assert (c.x_m, c.y_m) == (pytest.approx(30.0, abs=0.02), pytest.approx(40.0, abs=0.02))
    assert c.speed_m_s == pytest.approx(1.5)
    assert c.yaw_rad == pytest.approx(math.pi, abs=1e-9) or c.yaw_rad == pytest.approx(-math.pi)
    # 6 m x 4 m, antenna amidships, heading known: the circumscribed circle (hypot / 2).
    assert c.radius_m == pytest.approx(0.5 * math.hypot(6.0, 4.0))
    assert c.name == "FERRY"
    assert len(tel.traffic(45.0)) == 1 and tel.traffic(50.1) == []  # default 45 s (tslc-dated)
