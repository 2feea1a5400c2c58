"""AIS on the boat (issue 12 item 3): each AIS_VESSEL dated by its ``tslc`` (ArduPilot
re-sends an unchanged vessel every 30 s with the seconds since its last report), a track kept
across the re-sends and the 2-10 s report intervals (3 min at anchor), its uncertainty growing
with age and entering the clearance the planner keeps, and a log line when no AIS arrives."""

from __future__ import annotations

import logging

import pytest

from seadrone.firmware_bridge.mavlink.codec import mavlink2
from seadrone.firmware_bridge.mavlink.telemetry import (
    AIS_STATIONARY_MAX_AGE_S,
    Telemetry,
    TelemetrySettings,
)
from seadrone.firmware_bridge.vessel.frames import GeodeticOrigin, enu_to_geodetic
from seadrone.runtime.control.tracks import (
    EnuObservation,
    Tracker,
    TrackerConfig,
    class_a_report_interval_s,
)
from seadrone.runtime.service.config import SafetyConfig
from seadrone.runtime.service.feeds import AIS_SILENCE_S, Traffic

ORIGIN = GeodeticOrigin(63.4389, 10.3995, 0.0)
FLAGS = (
    mavlink2.AIS_FLAGS_VALID_COG
    | mavlink2.AIS_FLAGS_VALID_VELOCITY
    | mavlink2.AIS_FLAGS_VALID_DIMENSIONS
)


def ais(mmsi: int, x_m: float, y_m: float, tslc: int = 0, speed_cm_s: int = 300):
    lat, lon, _ = enu_to_geodetic(x_m, y_m, 0.0, ORIGIN)
    return mavlink2.MAVLink_ais_vessel_message(
        mmsi, round(lat * 1e7), round(lon * 1e7), 9000, 9000, speed_cm_s, 0, 0, 0,
        5, 5, 2, 2, b"", b"TEST", tslc, FLAGS,
    )  # fmt: skip


def telemetry() -> Telemetry:
    return Telemetry(TelemetrySettings(origin=ORIGIN))


def test_the_default_age_covers_rovers_30_s_resend():
    assert SafetyConfig().ais_max_age_s >= 30.0 + 10.0


def test_a_report_is_dated_by_its_tslc_and_a_resend_is_the_same_report():
    tel = telemetry()
    tel.update(ais(1, 100.0, 0.0, tslc=2), 10.4)
    (c,) = tel.traffic(10.4)
    assert c.received_s == pytest.approx(8.4) and c.arrived_s == 10.4
    # Rover re-sends the unchanged vessel 30 s later with tslc 32: the same report.
    tel.update(ais(1, 100.0, 0.0, tslc=32), 40.9)
    (again,) = tel.traffic(40.9)
    assert again is c and tel.ais_resends == 1
    # 40.9 - 8.4 = 32.5 s old: kept by the 45 s default, forgotten by the old 10 s
    assert tel.traffic(40.9, max_age_s=10.0) == []


def test_a_new_report_replaces_the_old_and_an_older_one_is_ignored():
    tel = telemetry()
    tel.update(ais(1, 100.0, 0.0, tslc=0), 10.0)
    tel.update(ais(1, 130.0, 0.0, tslc=0), 20.0)  # the next report, 10 s later
    (c,) = tel.traffic(20.0)
    assert c.received_s == 20.0 and c.x_m == pytest.approx(130.0, abs=0.1)
    tel.update(ais(1, 115.0, 0.0, tslc=7), 22.0)  # made at 15 s: older than the one held
    assert tel.traffic(22.0)[0] is c and tel.ais_out_of_order == 1


def test_a_vessel_at_anchor_is_kept_between_its_3_min_reports():
    tel = telemetry()
    tel.update(ais(1, 100.0, 0.0, speed_cm_s=0), 0.0)
    tel.update(ais(2, 200.0, 0.0), 0.0)  # moving: 3 m/s
    t = 120.0  # re-sent at 30, 60, 90, 120 s with tslc = the age
    tel.update(ais(1, 100.0, 0.0, tslc=120, speed_cm_s=0), t)
    assert [c.mmsi for c in tel.traffic(t)] == [1]  # the moving one's 120 s report is gone
    assert tel.traffic(AIS_STATIONARY_MAX_AGE_S + 1.0) == []


def test_uncertainty_grows_once_a_report_is_overdue_and_enters_the_clearance():
    tracker = Tracker(TrackerConfig(max_age_s=45.0))
    for t in range(3):  # a vessel at 1 m/s east (2 kn: a report every 10 s)
        tracker.ingest(EnuObservation(7, 10.0 * t, 10.0 * t, 0.0, 1.0, 0.0, 4.0))
    assert class_a_report_interval_s(1.0) == 10.0
    (fresh,) = tracker.tracks(20.0)
    assert fresh.uncertainty_m == 0.0 and fresh.clearance_radius_m == 4.0
    # while reports come as they should (10 s + 2 s grace) nothing; then it grows
    on_time = [tracker.tracks(20.0 + age)[0].uncertainty_m for age in (5.0, 10.0, 12.0)]
    assert on_time == [0.0, 0.0, 0.0]
    grown = [tracker.tracks(20.0 + age)[0].uncertainty_m for age in (15.0, 20.0, 30.0, 44.0)]
    assert all(0.0 < a < b for a, b in zip(grown, grown[1:], strict=False)), grown
    assert grown[-1] <= tracker.config.max_uncertainty_m
    (old,) = tracker.tracks(50.0)
    assert old.age_s == 30.0 and old.clearance_radius_m == 4.0 + old.uncertainty_m
    assert old.uncertainty_m > 4.0  # Rover's 30 s re-send of a vessel it no longer hears
    # the order by distance counts it: the 30 s old one (50 m off, grown) comes first
    tracker.ingest(EnuObservation(8, 50.0, 50.0 + old.uncertainty_m - 1.0, 0.0, 1.0, 0.0, 4.0))
    assert [t.id for t in tracker.tracks(50.0, own_xy=(0.0, 0.0))] == [7, 8]
    # switched off: the hull's radius only
    off = Tracker(TrackerConfig(max_age_s=45.0, uncertainty_sigmas=0.0))
    off.ingest(EnuObservation(7, 0.0, 0.0, 0.0, 1.0, 0.0, 4.0))
    assert off.tracks(40.0)[0].clearance_radius_m == 4.0


def test_traffic_hands_the_planner_the_grown_radius_across_a_resend():
    tel = telemetry()
    traffic = Traffic(tel, max_age_s=SafetyConfig().ais_max_age_s)
    tel.update(ais(1, 100.0, 0.0), 0.0)
    (v0,) = traffic.vessels(0.0, (0.0, 0.0), 8)
    tel.update(ais(1, 100.0, 0.0, tslc=30), 30.0)  # re-sent: nothing new
    (v30,) = traffic.vessels(30.0, (0.0, 0.0), 8)
    assert traffic.tracker.get(1).updates == 1  # folded in once
    assert v30.radius_m > v0.radius_m + 1.0
    assert v30.x_m == pytest.approx(100.0 + 3.0 * 30.0, abs=0.5)  # extrapolated, 3 m/s east


def test_no_ais_is_said_once_in_the_log(caplog):
    tel = telemetry()
    traffic = Traffic(tel, max_age_s=45.0)
    with caplog.at_level(logging.INFO):
        for k in range(int(AIS_SILENCE_S) + 5):
            traffic.vessels(float(k), (0.0, 0.0), 8)
        silent = [r for r in caplog.records if "no AIS_VESSEL" in r.getMessage()]
        assert len(silent) == 1 and "AIS_TYPE 0" in silent[0].getMessage()
        tel.update(ais(1, 100.0, 0.0), 70.0)
        traffic.vessels(70.0, (0.0, 0.0), 8)
        traffic.vessels(71.0, (0.0, 0.0), 8)
        heard = [r for r in caplog.records if "first AIS_VESSEL" in r.getMessage()]
        assert len(heard) == 1
