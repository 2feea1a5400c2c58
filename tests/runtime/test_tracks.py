"""Tracker of other vessels: smoothing, prediction, expiry, AIS ingestion and ordering."""

from __future__ import annotations

import math

import numpy as np
import pytest

from seadrone.runtime.control.situation import Assessor
from seadrone.runtime.control.tracks import (
    AisRecord,
    EnuObservation,
    Tracker,
    TrackerConfig,
    predict,
    predict_all,
    radius_from_dimensions,
)

METRES_PER_DEG = 111_320.0  # flat-earth stand-in for the real geodetic converter


def flat_earth(lat_deg: float, lon_deg: float) -> tuple[float, float]:
    return lon_deg * METRES_PER_DEG, lat_deg * METRES_PER_DEG


def test_five_vessels_smoothed_velocity_converges_to_truth_with_seeded_noise() -> None:
    rng = np.random.default_rng(42)
    sigma_m = 2.0
    tracker = Tracker(TrackerConfig(position_sigma_m=sigma_m))
    truths = [(rng.uniform(-300, 300, 2), rng.uniform(-3, 3, 2)) for _ in range(5)]
    errors: dict[int, list[float]] = {i: [] for i in range(5)}
    raw_errors: dict[int, list[float]] = {i: [] for i in range(5)}
    last_fix: dict[int, np.ndarray] = {}
    for t in range(121):
        for i, (p0, v) in enumerate(truths):
            fix = p0 + v * t + rng.normal(0.0, sigma_m, 2)
            track = tracker.ingest(EnuObservation(i, float(t), *fix))
            if t >= 60:
                errors[i].append(float(np.hypot(*(track.v_enu - v))))
                raw_errors[i].append(float(np.hypot(*(fix - last_fix[i] - v))))
            last_fix[i] = fix
    assert len(tracker) == 5
    for i in range(5):
        rms = math.sqrt(np.mean(np.square(errors[i])))
        raw_rms = math.sqrt(np.mean(np.square(raw_errors[i])))
        assert rms < 0.3, (i, rms)
        assert rms < raw_rms / 10.0  # far better than differencing fixes


def test_velocity_observations_make_convergence_fast() -> None:
    rng = np.random.default_rng(1)
    tracker = Tracker()
    cfg = tracker.config
    v = np.array([1.5, -0.8])
    for t in range(31):
        fix = v * t + rng.normal(0.0, cfg.position_sigma_m, 2)
        vel = v + rng.normal(0.0, cfg.velocity_sigma_m_s, 2)
        track = tracker.ingest(EnuObservation("boat", float(t), *fix, *vel))
    assert np.hypot(*(track.v_enu - v)) < 0.3
    assert track.updates == 31


def test_prediction_matches_constant_velocity_truth() -> None:
    tracker = Tracker()
    p0, v = np.array([100.0, -50.0]), np.array([-1.2, 2.5])
    for t in range(10):
        tracker.ingest(EnuObservation(7, float(t), *(p0 + v * t), *v))
    track = tracker.get(7)
    assert track is not None
    times_s = 9.0 + np.arange(0.0, 60.0, 0.5)
    predicted = predict(track, times_s)
    assert predicted.shape == (times_s.size, 2)
    np.testing.assert_allclose(predicted, p0 + np.outer(times_s, v), atol=1e-9)
    horizon = predict_all([track, track.at(20.0)], times_s)
    assert horizon.shape == (2, times_s.size, 2)
    np.testing.assert_allclose(horizon[0], horizon[1], atol=1e-9)


def test_stale_tracks_expire_after_max_age() -> None:
    # (a vessel at rest would live stationary_max_age_s: test_ais_age.py)
    tracker = Tracker(TrackerConfig(max_age_s=10.0, stationary_max_age_s=10.0))
    for t in range(6):
        tracker.ingest(EnuObservation("quiet", float(t), 0.0, 0.0))
    for t in range(21):
        tracker.ingest(EnuObservation("chatty", float(t), 50.0, 0.0))
    assert [tr.id for tr in tracker.tracks(15.0)] == ["chatty", "quiet"]  # 10 s old: alive
    assert [tr.id for tr in tracker.tracks(20.0)] == ["chatty"]  # 15 s old: skipped
    assert len(tracker) == 2  # ... but only expire() removes
    assert tracker.expire(20.0) == ["quiet"]
    assert len(tracker) == 1 and tracker.get("quiet") is None


def test_vessel_heard_again_after_expiry_starts_a_fresh_track() -> None:
    tracker = Tracker(TrackerConfig(max_age_s=10.0))
    tracker.ingest(EnuObservation(1, 0.0, 0.0, 0.0, 1.0, 0.0))
    track = tracker.ingest(EnuObservation(1, 100.0, 500.0, 500.0))
    assert (track.x_m, track.y_m, track.updates) == (500.0, 500.0, 1)


def test_out_of_order_observation_is_ignored() -> None:
    tracker = Tracker()
    tracker.ingest(EnuObservation(1, 10.0, 5.0, 5.0))
    track = tracker.ingest(EnuObservation(1, 9.0, 500.0, 500.0))
    assert (track.x_m, track.y_m, track.time_s) == (5.0, 5.0, 10.0)


def test_tracks_are_extrapolated_to_now() -> None:
    tracker = Tracker()
    tracker.ingest(EnuObservation(1, 0.0, 0.0, 0.0, 2.0, 1.0))
    (track,) = tracker.tracks(5.0)
    assert (track.x_m, track.y_m, track.time_s, track.last_update_s) == (10.0, 5.0, 5.0, 0.0)
    assert track.speed_m_s == pytest.approx(math.hypot(2.0, 1.0))
    assert track.course_deg == pytest.approx(math.degrees(math.atan2(2.0, 1.0)))


def test_ais_record_goes_through_the_injected_converter() -> None:
    tracker = Tracker(geodetic_to_enu=flat_earth)
    rec = AisRecord(
        mmsi=244_123_456,
        time_s=3.0,
        lat_deg=0.001,
        lon_deg=-0.002,
        cog_deg=90.0,
        sog_m_s=2.0,
        to_bow_m=30.0,
        to_stern_m=10.0,
        to_port_m=4.0,
        to_starboard_m=6.0,
    )
    track = tracker.ingest_ais(rec)
    assert track.id == 244_123_456 and track.source == "ais"
    expected_xy = (-0.002 * METRES_PER_DEG, 0.001 * METRES_PER_DEG)
    assert (track.x_m, track.y_m) == pytest.approx(expected_xy)
    assert (track.vx_m_s, track.vy_m_s) == pytest.approx((2.0, 0.0), abs=1e-12)  # COG 090 = east
    assert track.course_deg == pytest.approx(90.0)
    assert track.radius_m == pytest.approx(math.hypot(30.0, 6.0))
    # A later position report without static data keeps the radius; COG 180 = south.
    later = AisRecord(
        mmsi=244_123_456, time_s=4.0, lat_deg=0.001, lon_deg=-0.002, cog_deg=180.0, sog_m_s=1.0
    )
    assert tracker.ingest_ais(later).radius_m == pytest.approx(math.hypot(30.0, 6.0))


def test_ais_needs_a_converter() -> None:
    rec = AisRecord(mmsi=1, time_s=0.0, lat_deg=0.0, lon_deg=0.0)
    with pytest.raises(ValueError, match="geodetic_to_enu"):
        Tracker().ingest_ais(rec)
    assert Tracker().ingest_ais(rec, geodetic_to_enu=flat_earth).radius_m == 5.0


def test_radius_is_half_diagonal_for_a_centred_antenna_and_default_when_unknown() -> None:
    assert radius_from_dimensions(10.0, 10.0, 3.0, 3.0, 5.0) == pytest.approx(math.hypot(10, 3))
    assert radius_from_dimensions(None, 0.0, None, 0.0, 5.0) == 5.0
    assert radius_from_dimensions(20.0, None, 2.0, None, 5.0) == pytest.approx(math.hypot(20, 2))


def test_tracks_sorted_by_distance_or_by_risk() -> None:
    tracker = Tracker()
    # "near" is close but moving away; "threat" is further but on a collision course;
    # "far" is far and passing wide.
    tracker.ingest(EnuObservation("near", 0.0, 0.0, -40.0, 0.0, -2.0))
    tracker.ingest(EnuObservation("threat", 0.0, 100.0, 100.0, -2.0, 0.0))
    tracker.ingest(EnuObservation("far", 0.0, -500.0, 800.0, 0.0, 1.0))
    tracker.ingest(EnuObservation("mid", 0.0, 300.0, 0.0, 0.0, 0.0, radius_m=250.0))
    tracker.ingest(EnuObservation("calm", 0.0, -200.0, -200.0))
    own_xy, own_v = (0.0, 0.0), (0.0, 2.0)
    by_distance = [t.id for t in tracker.tracks(0.0, own_xy, own_v, order="distance")]
    by_risk = [t.id for t in tracker.tracks(0.0, own_xy, own_v, order="risk")]
    assert by_distance == ["near", "mid", "threat", "calm", "far"]
    assert by_risk[0] == "threat"
    assert by_risk.index("near") < by_risk.index("far")
    assert [t.id for t in tracker.tracks(0.0)] == sorted(["near", "threat", "far", "mid", "calm"])


def test_bad_input_is_refused_with_the_field_name() -> None:
    with pytest.raises(ValueError, match="max_age_s"):
        TrackerConfig(max_age_s=0.0)
    with pytest.raises(ValueError, match="x_m"):
        Tracker().ingest(EnuObservation(1, 0.0, math.nan, 0.0))
    with pytest.raises(ValueError, match="radius_m"):
        Tracker().ingest(EnuObservation(1, 0.0, 0.0, 0.0, radius_m=-1.0))


def test_tracks_feed_the_assessor() -> None:
    tracker = Tracker()
    tracker.ingest(EnuObservation(9, 0.0, 60.0, 60.0, -2.0, 0.0, radius_m=1.0))
    own_state = [0.0, 0.0, math.pi / 2, 2.0, 0.0, 0.0]
    (a,) = Assessor().assess(own_state, tracker.tracks(0.0, (0.0, 0.0), (0.0, 2.0), "risk"))
    assert (a.vessel_id, a.role, a.risk) == (9, "crossing_give_way", True)
