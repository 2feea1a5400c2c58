"""The LOS + PID baseline on the truth plant, and the path scenarios it is compared on.

Measured on this machine (defaults; mean on straight legs / mean overall / max, m):
lawn-mower 0.53 / 0.77 / 3.6, with 0.3 m/s cross current 0.57 / 0.89 / 3.7; sharp 150 deg turn
0.54 / 0.67 / 3.8, with current 0.90 / 1.12 / 5.2; all reach the last waypoint.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from seadrone.runtime.control.estimator import NavMeasurement
from seadrone.runtime.evaluation.baseline import (
    BaselineConfig,
    LosBaseline,
    path_following_metrics,
    route_guidance,
    simulate_baseline,
)
from seadrone.runtime.evaluation.scenario import load_scenario

PATHS = Path(__file__).resolve().parents[2] / "scenarios" / "paths"
EXPECTED = [
    "figure_eight",
    "figure_eight_current",
    "lawnmower",
    "lawnmower_current",
    "sharp_turn",
    "sharp_turn_current",
]


def test_every_path_scenario_exists_and_loads():
    assert sorted(p.stem for p in PATHS.glob("*.toml")) == EXPECTED
    for stem in EXPECTED:
        sc = load_scenario(PATHS / f"{stem}.toml")
        assert sc.waypoints and all(w.speed_m_s == 1.5 for w in sc.waypoints)
        speed = math.hypot(*sc.current_enu_m_s)
        assert speed == pytest.approx(0.3 if stem.endswith("_current") else 0.0)


@pytest.mark.parametrize("stem", ["figure_eight", "lawnmower", "sharp_turn"])
def test_current_variant_is_the_same_route_with_a_cross_current(stem):
    calm = load_scenario(PATHS / f"{stem}.toml")
    wet = load_scenario(PATHS / f"{stem}_current.toml")
    assert calm.waypoints == wet.waypoints and calm.start_state == wet.start_state
    pts = np.array([(w.x_m, w.y_m) for w in wet.waypoints])
    if stem == "figure_eight":
        # Across the eight's long (east-west) axis.
        extent = pts.max(axis=0) - pts.min(axis=0)
        axis = np.array([1.0, 0.0]) if extent[0] > extent[1] else np.array([0.0, 1.0])
    else:
        # Across the first leg: a cross current, not a head or following one.
        axis = pts[0] - np.array(wet.start_state[:2])
    assert abs(float(np.dot(axis, wet.current_enu_m_s))) <= 1e-9 * np.linalg.norm(axis)


def test_lawnmower_is_four_100m_legs_20m_apart():
    sc = load_scenario(PATHS / "lawnmower.toml")
    pts = np.array([sc.start_state[:2]] + [(w.x_m, w.y_m) for w in sc.waypoints])
    legs = np.hypot(*np.diff(pts, axis=0).T)
    assert list(legs) == [100.0, 20.0, 100.0, 20.0, 100.0, 20.0, 100.0]


def test_sharp_turn_route_turns_by_150_degrees():
    sc = load_scenario(PATHS / "sharp_turn.toml")
    pts = np.array([sc.start_state[:2]] + [(w.x_m, w.y_m) for w in sc.waypoints])
    d = np.diff(pts, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    assert abs(math.degrees(math.remainder(h[1] - h[0], 2 * math.pi))) == pytest.approx(
        150.0, abs=0.1
    )


def test_allocation_keeps_thrust_in_limits_and_gives_steering_priority(wamv):
    sc = load_scenario(PATHS / "sharp_turn.toml")
    ctrl = LosBaseline.for_scenario(sc, BaselineConfig())
    lo, hi = wamv.thrust_limits_n
    # Full surge demand and a large turn demand: the turn must survive, surge gives way.
    thrust, surge_sat, yaw_sat = ctrl._allocate(1000.0, 150.0)
    assert lo <= thrust.min() and thrust.max() <= hi
    assert surge_sat and not yaw_sat
    assert wamv.arm_m * (thrust[1] - thrust[0]) == pytest.approx(150.0)
    # Within the limits it is exactly T = (X -+ N / arm) / 2.
    thrust, surge_sat, yaw_sat = ctrl._allocate(100.0, 20.0)
    assert not surge_sat and not yaw_sat
    assert thrust[0] == pytest.approx((100.0 - 20.0 / wamv.arm_m) / 2)
    assert thrust[1] == pytest.approx((100.0 + 20.0 / wamv.arm_m) / 2)


def test_non_finite_measurement_gives_neutral_thrust():
    sc = load_scenario(PATHS / "sharp_turn.toml")
    ctrl = LosBaseline.for_scenario(sc, BaselineConfig())
    cmd = ctrl.step(NavMeasurement(0.0, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert np.array_equal(cmd.thrust_n, np.zeros(2))


@pytest.mark.parametrize(
    ("stem", "mean_straight_max_m", "max_m"),
    [
        ("lawnmower", 0.7, 4.5),
        ("lawnmower_current", 0.8, 4.5),
        ("sharp_turn", 0.7, 4.5),
        ("sharp_turn_current", 1.1, 6.0),
    ],
)
def test_baseline_follows_the_route_to_the_end_as_a_decent_los_does(
    stem, mean_straight_max_m, max_m
):
    sc = load_scenario(PATHS / f"{stem}.toml")
    r = simulate_baseline(sc)
    route_m = route_guidance(sc, BaselineConfig().guidance()).length_m
    assert r["reached"]
    assert r["mean_cross_track_straight_m"] <= mean_straight_max_m
    assert r["mean_cross_track_m"] <= r["max_cross_track_m"] <= max_m
    assert r["path_length_m"] == pytest.approx(route_m, rel=0.05)
    # Same speed as the MPC is asked for: within 10 % of 1.5 m/s over ground on the legs.
    assert r["mean_speed_over_ground_straight_m_s"] == pytest.approx(1.5, rel=0.1)
    assert r["time_s"] <= sc.duration_s and r["mode"] == "baseline"


def test_baseline_flies_the_whole_figure_of_eight():
    sc = load_scenario(PATHS / "figure_eight.toml")
    r = simulate_baseline(sc)
    route_m = route_guidance(sc, BaselineConfig().guidance()).length_m
    assert r["reached"] and r["path_length_m"] >= 0.95 * route_m


def test_metrics_replay_gives_the_cross_track_the_loop_recorded():
    """path_following_metrics re-derives cross-track with RouteGuidance from the states
    alone, so it scores an MPC History exactly as it scores the baseline's."""
    from seadrone.firmware_bridge.vessel.plant import Plant
    from seadrone.runtime.evaluation.baseline import measure
    from seadrone.runtime.evaluation.results import History

    sc = load_scenario(PATHS / "sharp_turn_current.toml")
    cfg = BaselineConfig()
    ctrl = LosBaseline.for_scenario(sc, cfg)
    plant = Plant(sc.profile, np.array(sc.start_state), np.array(sc.current_enu_m_s))
    history = History()
    for k in range(600):
        cmd = ctrl.step(measure(plant.state, sc.current_enu_m_s, k * 0.1))
        s = plant.step(cmd.thrust_n, 0.1)
        cross = ctrl.guidance.progress(s[0], s[1]).cross_track_m
        history.add((k + 1) * 0.1, s, cmd.thrust_n, 0.0, "pid", 0, cross, np.zeros((0, 2)))
    m = path_following_metrics(sc, history, cfg.guidance())
    recorded = np.abs(history.cross_track_m)
    assert m["max_cross_track_m"] == pytest.approx(recorded.max(), abs=1e-3)
    assert m["mean_cross_track_m"] == pytest.approx(recorded.mean(), abs=1e-3)
    assert 0.0 < m["straight_fraction"] < 1.0
