"""Contacts pruned and capped (issue 13, item 2): a flood of new MMSIs cannot grow the
tracker or the per-step work, and one absurd AIS report (radius 62 km, 40 m away) does not
make the MPC's solve slow."""

from __future__ import annotations

import time

import numpy as np

from seadrone.firmware_bridge.mavlink.codec import mavlink2
from seadrone.firmware_bridge.mavlink.telemetry import Telemetry, TelemetrySettings
from seadrone.firmware_bridge.vessel.frames import GeodeticOrigin, enu_to_geodetic
from seadrone.firmware_bridge.vessel.profile import load_profile
from seadrone.runtime.control.controller import Controller, ControllerConfig
from seadrone.runtime.control.route import Pose, Route, Waypoint
from seadrone.runtime.control.solver import MpcSolver
from seadrone.runtime.control.tracks import EnuObservation, Tracker, TrackerConfig
from seadrone.runtime.service.feeds import Traffic

ORIGIN = GeodeticOrigin(63.4389, 10.3995, 0.0)
FLAGS = (
    mavlink2.AIS_FLAGS_VALID_COG
    | mavlink2.AIS_FLAGS_VALID_VELOCITY
    | mavlink2.AIS_FLAGS_VALID_DIMENSIONS
)


def ais(mmsi: int, x_m: float, y_m: float, dims=(10, 10, 3, 3)):
    lat, lon, _ = enu_to_geodetic(x_m, y_m, 0.0, ORIGIN)
    return mavlink2.MAVLink_ais_vessel_message(
        mmsi, round(lat * 1e7), round(lon * 1e7), 9000, 9000, 300, 0, 0, 0,
        *dims, b"", b"FLOOD", 0, FLAGS,
    )  # fmt: skip


def test_tracker_prune_keeps_the_nearest_n_within_range():
    tr = Tracker(TrackerConfig(max_tracks=4, max_range_m=100.0))
    for i, x in enumerate([5.0, 50.0, 20.0, 99.0, 150.0, 10.0, 30.0]):
        tr.ingest(EnuObservation(i, 0.0, x, 0.0, 0.0, 0.0, 1.0))
    gone = tr.prune(0.0, (0.0, 0.0))
    assert sorted(t.x_m for t in tr) == [5.0, 10.0, 20.0, 30.0]
    assert sorted(gone) == [1, 3, 4] and tr.pruned == 3


def test_a_flood_of_500_new_mmsis_per_second_keeps_tracker_and_step_work_bounded():
    """500 new MMSIs/s for 30 simulated seconds (15,000 vessels, seeded positions within
    3 km), stepped at 10 Hz through Telemetry -> Traffic -> Tracker as the loop does."""
    rng = np.random.default_rng(500)
    tel = Telemetry(TelemetrySettings(origin=ORIGIN))
    traffic = Traffic(tel, max_age_s=10.0)
    cap_tracks = traffic.tracker.config.max_tracks
    cap_contacts = 2 * tel.settings.max_ais_contacts
    sizes, sorted_counts, contacts, step_ms = [], [], [], []
    mmsi = 200_000_000
    for k in range(300):
        t = 0.1 * k
        for _ in range(50):  # 500 per second
            x, y = rng.uniform(-3000.0, 3000.0, 2)
            tel.update(ais(mmsi, x, y), t)
            mmsi += 1
        start = time.perf_counter()
        vessels = traffic.vessels(t, (0.0, 0.0), 8)
        step_ms.append((time.perf_counter() - start) * 1e3)
        sizes.append(len(traffic.tracker))
        sorted_counts.append(traffic.tracker.last_sorted)
        contacts.append(len(tel._contacts))
        assert len(vessels) == 8
    assert max(sizes) <= cap_tracks
    assert max(sorted_counts) <= cap_tracks + 50  # the survivors plus one step's arrivals
    assert max(contacts) <= cap_contacts + 1
    assert tel.trimmed_ais > 10_000
    # The work per step does not grow with the flood's length (last 10 s vs 2nd second).
    assert np.median(step_ms[-100:]) < 3.0 * np.median(step_ms[10:20]) + 1.0
    # After the flood stops, everything expires.
    for k in range(300, 500):
        traffic.vessels(0.1 * k, (0.0, 0.0), 8)
    assert len(traffic.tracker) == 0 and len(tel._contacts) == 0


def test_an_absurd_ais_report_40_m_away_is_bounded_and_the_solve_stays_fast():
    tel = Telemetry(TelemetrySettings(origin=ORIGIN))
    traffic = Traffic(tel, max_age_s=10.0)
    tel.update(ais(366_000_001, 40.0, 0.0, dims=(65535, 65535, 255, 255)), 0.0)
    assert tel.implausible_ais == 1
    (v,) = traffic.vessels(0.0, (0.0, 0.0), 8)
    assert v.radius_m == traffic.tracker.config.default_radius_m  # not 65 km
    profile = load_profile("wamv")
    solver = MpcSolver.load(profile)
    route = Route(
        (0.0, 0.0, 0.0, 1.0, 0.0, 0.0),
        Pose(80.0, 0.0, None),
        (Waypoint(80.0, 0.0, 1.5),),
        3.0,
        0.5,
        5.0,
    )
    ctrl = Controller.for_route(route, profile, solver, ControllerConfig())
    state = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0])
    solve_ms = []
    for k in range(20):
        plan = ctrl.step(state, 0.1 * k, traffic.vessels(0.1 * k, (0.0, 0.0), 8), np.zeros(2))
        ctrl.prepare()
        solve_ms.append(plan.solve_ms)
        assert plan.ok
    assert np.median(solve_ms) < 100.0  # inside the 0.1 s control period
