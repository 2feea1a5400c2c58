"""Stationary objects seen only by perception (issue 15 item 5, a buoy channel): a track whose
velocity is consistent with rest is predicted at rest, has no COLREG role, and is kept while
the sensor cannot see it; it expires only for what the sensor should see and does not
(runtime/control/fusion.py, docs/perception.md). A slow vessel that really moves stays a
vessel."""

from __future__ import annotations

import math

import numpy as np

from seadrone.runtime.control.colreg import ColregAction, ColregConfig, ColregPlanner
from seadrone.runtime.control.controller import Vessel
from seadrone.runtime.control.fusion import DetectionFusion, FusionConfig, PointDetection
from seadrone.runtime.control.guidance import GuidanceConfig, RouteGuidance
from seadrone.runtime.control.solver import Obstacle
from seadrone.runtime.control.tracks import Tracker

# The sensor of the perception scenarios: 120 deg x 80 m, 1 m noise, 2 deg of own heading.
FOV_DEG, RANGE_M, NOISE_M, HEADING_SIGMA_DEG = 120.0, 80.0, 1.0, 2.0
P_DETECT, SCAN_S = 0.9, 0.5
BUOY_XY, BUOY_RADIUS_M = (30.0, 5.0), 0.6
EAST, NORTH = 0.0, math.pi / 2.0  # own headings (ENU yaw)


def _fusion() -> tuple[Tracker, DetectionFusion]:
    tracker = Tracker()
    cfg = FusionConfig(sensor_fov_deg=FOV_DEG, sensor_range_m=RANGE_M)
    return tracker, DetectionFusion(tracker, cfg)


def _sigma_m(range_m: float) -> float:
    """The detection's 1-sigma as the bridge gives it (perception.detection_sigma_m)."""
    return math.hypot(NOISE_M, range_m * math.radians(HEADING_SIGMA_DEG))


def _detect(rng: np.random.Generator, t_s: float, xy: tuple[float, float]) -> list[PointDetection]:
    """One scan of an object from the origin: missed with 1 - P_DETECT, else noisy."""
    hit = rng.random() < P_DETECT
    nx, ny = rng.normal(0.0, _sigma_m(math.hypot(*xy)), 2)
    if not hit:
        return []
    sigma = _sigma_m(math.hypot(*xy))
    return [PointDetection(t_s, xy[0] + float(nx), xy[1] + float(ny), BUOY_RADIUS_M, sigma)]


def _watch_buoy(fusion: DetectionFusion, rng: np.random.Generator, until_s: float) -> float:
    """Scans of the buoy from the origin facing east (it is 10 deg off the bow) until
    ``until_s``; returns the time of the last scan."""
    t = 0.0
    while t <= until_s:
        fusion.fold(_detect(rng, t, BUOY_XY))
        fusion.expire(t, (0.0, 0.0, EAST))
        t += SCAN_S
    return t - SCAN_S


def _the_track(tracker: Tracker):
    (track,) = list(tracker)
    return track


def test_a_buoy_seen_for_a_while_is_a_stationary_track_predicted_at_rest():
    tracker, fusion = _fusion()
    _watch_buoy(fusion, np.random.default_rng(5), 30.0)
    track = _the_track(tracker)
    assert track.stationary and track.vx_m_s == 0.0 and track.vy_m_s == 0.0
    assert math.hypot(track.x_m - BUOY_XY[0], track.y_m - BUOY_XY[1]) < 1.5
    (vessel,) = tracker.tracks(30.0)
    assert vessel.stationary and vessel.speed_m_s == 0.0


def test_a_stationary_track_out_of_the_field_of_view_is_kept():
    tracker, fusion = _fusion()
    last = _watch_buoy(fusion, np.random.default_rng(6), 30.0)
    assert _the_track(tracker).stationary
    # The boat turns north: the buoy is 80 deg to starboard, outside the 120 deg field of
    # view. Two minutes without a detection, far beyond max_age_s (3 s).
    t = last
    while t < last + 120.0:
        t += 0.1
        fusion.fold([])
        assert not fusion.expire(t, (0.0, 0.0, NORTH)), t
    track = _the_track(tracker)
    assert track.stationary and math.hypot(track.x_m - 30.0, track.y_m - 5.0) < 1.5
    assert fusion.stats.expired == 0 and fusion.stats.kept_out_of_view == 1
    # ... and it still reaches the planner, at rest, with no more uncertainty than it had
    (vessel,) = tracker.tracks(t, (0.0, 0.0))
    assert vessel.speed_m_s == 0.0 and vessel.uncertainty_m == 0.0


def test_a_stationary_track_in_the_field_of_view_that_is_missed_long_enough_expires():
    tracker, fusion = _fusion()
    last = _watch_buoy(fusion, np.random.default_rng(7), 30.0)
    assert _the_track(tracker).stationary
    max_age_s = fusion.config.max_age_s
    # Still facing it (10 deg off the bow, 30 m: well inside the coverage), nothing seen.
    fusion.expire(last + max_age_s - 0.1, (0.0, 0.0, EAST))
    assert len(tracker) == 1
    assert fusion.expire(last + max_age_s + 0.1, (0.0, 0.0, EAST)) and len(tracker) == 0
    assert fusion.stats.expired == 1


def test_a_stationary_track_back_in_view_has_max_age_s_to_be_seen_again():
    tracker, fusion = _fusion()
    last = _watch_buoy(fusion, np.random.default_rng(8), 30.0)
    max_age_s = fusion.config.max_age_s
    t = last
    for _ in range(300):  # 30 s looking north: out of view, kept
        t += 0.1
        fusion.expire(t, (0.0, 0.0, NORTH))
    back = t
    # Facing it again but it is not there (it was towed away): it counts from now, not
    # from its last detection 30 s ago.
    while t < back + max_age_s - 0.15:
        t += 0.1
        fusion.expire(t, (0.0, 0.0, EAST))
    assert len(tracker) == 1
    for _ in range(3):
        t += 0.1
        fusion.expire(t, (0.0, 0.0, EAST))
    assert len(tracker) == 0 and fusion.stats.expired == 1


def test_a_stationary_track_beyond_the_sensors_range_is_kept():
    tracker, fusion = _fusion()
    last = _watch_buoy(fusion, np.random.default_rng(9), 30.0)
    # The boat has gone 60 m west (the buoy 90 m ahead, the range is 80 m), looking at it.
    for k in range(1, 200):
        assert not fusion.expire(last + 0.1 * k, (-60.0, 0.0, EAST))
    assert len(tracker) == 1


def test_a_track_just_confirmed_is_not_yet_called_stationary():
    # Three hits in a second, even exactly on the buoy, give a velocity consistent with rest
    # and with 2 m/s alike: it stays a moving track until its velocity is known (the test's
    # resolution, stationary_test_max_speed_m_s).
    tracker, fusion = _fusion()
    for k in range(3):
        fusion.fold([PointDetection(0.5 * k, *BUOY_XY, BUOY_RADIUS_M, _sigma_m(30.0))])
    assert fusion.stats.confirmed == 1 and not _the_track(tracker).stationary


def _kayak_at(t_s: float) -> tuple[float, float]:
    """A kayak paddling slowly (1 m/s, 2 kn) north across the own ship's bow, 40 m ahead."""
    return 40.0, -30.0 + 1.0 * t_s


def test_a_slow_but_really_moving_vessel_is_not_made_stationary_and_keeps_its_colreg_role():
    tracker, fusion = _fusion()
    rng = np.random.default_rng(11)
    updates = 0
    for k in range(121):  # 60 s at 2 Hz
        t = SCAN_S * k
        fusion.fold(_detect(rng, t, _kayak_at(t)))
        fusion.expire(t, (0.0, 0.0, EAST))
        if len(tracker):
            track = _the_track(tracker)
            assert not track.stationary, t  # at no update
            updates += 1
    assert updates > 100 and fusion.stats.confirmed == 1
    (track,) = tracker.tracks(60.0)
    assert abs(track.vy_m_s - 1.0) < 0.4 and abs(track.vx_m_s) < 0.4

    # The COLREG planner gives it a role (crossing from starboard: the own ship going east
    # at 1.5 m/s would meet it 30 s on), and none to the same object marked stationary.
    own = np.array([track.x_m - 45.0, track.y_m + 30.0, EAST, 1.5, 0.0, 0.0])
    kayak = Vessel(track.x_m, track.y_m, track.vx_m_s, track.vy_m_s, 2.0, id="p1")
    buoy = Vessel(track.x_m, track.y_m, track.vx_m_s, track.vy_m_s, 2.0, id="p1", stationary=True)
    assert _decision(own, kayak).role == "crossing_give_way"
    assert _decision(own, kayak).action == ColregAction.GIVE_WAY
    assert _decision(own, buoy).role == "none"
    assert _decision(own, buoy).action == ColregAction.STATIONARY


def _decision(own: np.ndarray, vessel: Vessel):
    goal = (own[0] + 200.0 * math.cos(own[2]), own[1] + 200.0 * math.sin(own[2]))
    guidance = RouteGuidance.from_goal(
        (own[0], own[1]), [(goal[0], goal[1], 1.5)], None, GuidanceConfig(cruise_speed_m_s=1.5)
    )
    planner = ColregPlanner(ColregConfig(), 2.5, 2.0)
    ref = guidance.reference(own, 20, 0.5)
    slot = Obstacle(vessel.x_m, vessel.y_m, vessel.vx_m_s, vessel.vy_m_s, 5.0 + vessel.radius_m)
    (d,) = planner.decide(own, 0.0, ref, guidance, [vessel], [slot], 0.5).decisions
    return d
