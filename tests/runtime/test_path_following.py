"""Path following with the MPC (issue 5: the route's corners rounded, the speed profile from
the curvature, lawn-mower survey bounds, current rejection, and the comparison with the
line-of-sight baseline), scored by the same code as the baseline."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from seadrone.firmware_bridge.vessel.settings import SettingsError
from seadrone.runtime.control.controller import parse_controller_config
from seadrone.runtime.control.guidance import GuidanceConfig, RouteGuidance
from seadrone.runtime.evaluation.baseline import (
    path_following_metrics,
    route_guidance,
    simulate_baseline,
)
from seadrone.runtime.evaluation.scenario import load_scenario
from seadrone.runtime.evaluation.simulate import simulate

PATHS = Path(__file__).resolve().parents[2] / "scenarios" / "paths"
CFG = GuidanceConfig()


def _route(points: list[tuple[float, float]], config: GuidanceConfig = CFG) -> RouteGuidance:
    return RouteGuidance.from_goal(points[0], [(x, y, 1.5) for x, y in points[1:]], None, config)


def _yaw_steps_rad(g: RouteGuidance, step_m: float) -> np.ndarray:
    s = np.arange(0.0, g.length_m, step_m)
    yaw = np.array([g.point_at(v)[2] for v in s])
    return np.abs(np.remainder(np.diff(yaw) + math.pi, 2.0 * math.pi) - math.pi)


# --- the path: corners rounded --------------------------------------------------------


def test_a_corner_is_rounded_by_an_arc_tangent_to_both_legs():
    g = _route([(0.0, 0.0), (50.0, 0.0), (50.0, 50.0)])
    (corner,) = g.path.corners
    r = CFG.corner_radius_m
    assert corner.radius_m == pytest.approx(r)
    assert math.degrees(corner.turn_rad) == pytest.approx(90.0)
    # The arc leaves the first leg r tan(45 deg) = r before the corner, heading east, and
    # joins the second r after it, heading north; every point on it is r from the centre.
    assert corner.start_m == pytest.approx(50.0 - r)
    x, y, yaw = g.point_at(corner.start_m)
    assert (x, y, yaw) == pytest.approx((50.0 - r, 0.0, 0.0), abs=1e-9)
    x, y, yaw = g.point_at(corner.end_m)
    assert (x, y, yaw) == pytest.approx((50.0, r, math.pi / 2), abs=1e-9)
    assert corner.end_m - corner.start_m == pytest.approx(r * math.pi / 2, rel=1e-3)
    for s in np.linspace(corner.start_m, corner.end_m, 50):
        x, y, _ = g.point_at(s)
        assert math.hypot(x - (50.0 - r), y - r) == pytest.approx(r, abs=2e-3)
    # The path is shorter than the route by what the arc cuts off: 2r - r pi / 2.
    assert g.length_m == pytest.approx(100.0 - (2.0 - math.pi / 2) * r, rel=1e-4)
    # It passes r (sqrt 2 - 1) inside the waypoint, at the arc's middle.
    mid = g.point_at(float(g.path.waypoint_along_m[1]))
    assert math.hypot(mid[0] - 50.0, mid[1]) == pytest.approx(r * (math.sqrt(2) - 1), abs=1e-3)


def test_the_reference_heading_is_continuous_along_the_path():
    g = _route([(0.0, 0.0), (100.0, 0.0), (100.0, 20.0), (0.0, 20.0), (10.0, 40.0)])
    # The heading turns at 1/r rad per metre on an arc, never in a step.
    assert _yaw_steps_rad(g, 0.05).max() <= 0.05 / CFG.corner_radius_m + 1e-6
    sharp = _route([(0.0, 0.0), (100.0, 0.0), (100.0, 20.0)], GuidanceConfig(corner_radius_m=0.0))
    assert math.degrees(_yaw_steps_rad(sharp, 0.05).max()) == pytest.approx(90.0, abs=1e-6)
    ref = g.reference(np.array([60.0, 0.0, 0.0, 1.5, 0.0, 0.0]), 40, 0.5)
    node_steps = np.abs(np.remainder(np.diff(ref[:, 2]) + math.pi, 2.0 * math.pi) - math.pi)
    assert node_steps.max() <= 1.5 * 0.5 / CFG.corner_radius_m + 1e-6


def test_fillets_on_short_legs_shrink_and_never_overlap():
    # The 20 m leg between two 90-degree turns leaves 10 m for each: a 5 m fillet fits;
    # the 4 m leg leaves 2 m, so both of its fillets shrink to r = 2 m (tan 45 = 1).
    g = _route([(0.0, 0.0), (50.0, 0.0), (50.0, 20.0), (46.0, 20.0), (46.0, 60.0)])
    radii = [c.radius_m for c in g.path.corners]
    assert radii == pytest.approx([CFG.corner_radius_m, 2.0, 2.0])
    for a, b in zip(g.path.corners, g.path.corners[1:], strict=False):
        assert a.end_m <= b.start_m + 1e-9
    # A 150-degree turn needs r tan 75 = 3.7 r of each leg: on 10 m legs r = 5 / 3.73.
    g = _route([(0.0, 0.0), (10.0, 0.0), (10.0 - 10.0 * math.cos(math.radians(30)), 5.0)])
    (corner,) = g.path.corners
    assert corner.radius_m == pytest.approx(5.0 / math.tan(math.radians(75.0)))
    assert g.path.points[0] == pytest.approx([0.0, 0.0]) and g.length_m > 0.0


def test_without_a_corner_radius_the_path_is_the_route():
    pts = [(0.0, 0.0), (50.0, 0.0), (50.0, 20.0), (0.0, 20.0)]
    g = _route(pts, GuidanceConfig(corner_radius_m=0.0))
    assert g.points == pytest.approx(np.array(pts))
    assert [c.radius_m for c in g.path.corners] == [0.0, 0.0]
    # A reversal has no fillet that fits: it stays a sharp corner whatever the radius.
    g = _route([(0.0, 0.0), (50.0, 0.0), (20.0, 0.0)])
    assert g.path.corners[0].radius_m == 0.0 and g.length_m == pytest.approx(80.0)


def test_the_speed_profile_follows_the_curvature():
    cfg = GuidanceConfig(corner_radius_m=10.0)
    g = _route([(0.0, 0.0), (100.0, 0.0), (100.0, 100.0)], cfg)
    (corner,) = g.path.corners
    mid = 0.5 * (corner.start_m + corner.end_m)
    # On the arc, lateral acceleration v^2 / r is the configured limit ...
    assert g.speed_at(mid) == pytest.approx(math.sqrt(cfg.lateral_accel_m_s2 * 10.0), rel=1e-3)
    # ... a tighter fillet is slower; on the legs it is the leg speed, 0 at the goal.
    tight = _route([(0.0, 0.0), (100.0, 0.0), (100.0, 100.0)], GuidanceConfig())
    assert tight.speed_at(tight.length_m / 2) < g.speed_at(mid)
    assert g.speed_at(20.0) == pytest.approx(1.5) and g.speed_at(g.length_m) == 0.0
    # Slowing starts before the arc, within the deceleration limit.
    v_in = g.speed_at(corner.start_m)
    assert v_in < 1.5
    s = np.linspace(0.0, corner.start_m, 400)
    v = np.array([g.speed_at(x) for x in s])
    dv2 = np.diff(v**2) / np.diff(s)
    assert dv2.min() >= -2.0 * cfg.decel_m_s2 - 1e-6
    # A densely sampled gentle curve (the figure of eight: 64 points, radius >= 10 m) is slowed
    # by its curvature, not by the small fillets at each of its points.
    eight = route_guidance(load_scenario(PATHS / "figure_eight.toml"), CFG)
    v8 = eight._vmax[eight._grid < eight.length_m - 10.0]
    assert v8.min() >= 0.9 and v8.max() == pytest.approx(1.5)


def test_the_speed_profile_is_the_backward_deceleration_recursion():
    """The profile's deceleration pass (a reversed running minimum) against its definition,
    v_i = min(v_i, sqrt(v_{i+1}^2 + 2 a ds_i)) from the goal backwards, on a seeded route of
    random legs, turns and speeds."""
    rng = np.random.default_rng(11)
    xy = np.cumsum(rng.uniform(-40.0, 40.0, (30, 2)), axis=0)
    speeds = rng.uniform(0.5, 2.5, 30)
    wps = [(float(x), float(y), float(v)) for (x, y), v in zip(xy, speeds, strict=True)]
    g = RouteGuidance.from_goal((0.0, 0.0), wps, None, CFG)
    half = 0.5 * CFG.curvature_window_m
    lo, hi = np.clip(g._grid - half, 0.0, g.length_m), np.clip(g._grid + half, 0.0, g.length_m)
    turned = np.abs(g._yaw_unwrapped(hi) - g._yaw_unwrapped(lo))
    with np.errstate(divide="ignore"):
        v_turn = np.sqrt(CFG.lateral_accel_m_s2 / (turned / np.maximum(hi - lo, CFG.grid_m)))
    v_leg = g.leg_speeds_m_s[g._segment(g._grid)]
    v = np.minimum(v_leg, np.maximum(v_turn, CFG.corner_speed_ratio_min * v_leg))
    v[-1] = 0.0
    for i in range(len(v) - 2, -1, -1):
        ds = g._grid[i + 1] - g._grid[i]
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2.0 * CFG.decel_m_s2 * ds))
    assert np.max(np.abs(g._vmax - v)) < 1e-9


def test_the_first_node_starts_from_the_speed_over_ground_in_a_following_current():
    g = _route([(0.0, 0.0), (0.0, 100.0)])
    at_rest = np.array([0.0, 10.0, math.pi / 2, 0.0, 0.0, 0.0])
    still = g.reference(at_rest, 4, 0.5)
    carried = g.reference(at_rest, 4, 0.5, (0.0, 0.3))
    assert still[0, 3] == pytest.approx(CFG.accel_m_s2 * 0.5)
    assert carried[0, 3] == pytest.approx(0.3 + CFG.accel_m_s2 * 0.5)


def test_progress_through_a_figure_of_eight_stays_on_its_own_pass():
    sc = load_scenario(PATHS / "figure_eight.toml")
    g = route_guidance(sc, CFG)
    along = []
    for s in np.arange(0.0, g.length_m, 0.5):
        x, y, yaw = g.point_at(s)
        # 0.4 m to the right of the path: at the crossing the other pass is as close.
        boat = np.array([x + 0.4 * math.sin(yaw), y - 0.4 * math.cos(yaw), yaw, 1.5, 0.0, 0.0])
        g.reference(boat, 0, 0.0)  # advances the progress, as the controller does each step
        prog = g.progress(boat[0], boat[1])
        along.append(prog.along_m)
        assert prog.along_m == pytest.approx(s, abs=0.6)
        assert prog.cross_track_m == pytest.approx(-0.4, abs=0.05)
    assert np.all(np.diff(along) >= 0.0)


def test_progress_never_runs_ahead_of_the_boat_nor_back():
    g = _route([(0.0, 0.0), (50.0, 0.0), (50.0, 50.0)])
    g.reference(np.array([30.0, 1.0, 0.0, 1.0, 0.0, 0.0]), 0, 0.0)
    assert g.progress(30.0, 1.0).along_m == pytest.approx(30.0)
    # A boat that drifts back is not followed backwards; one that stands still is not left.
    assert g.progress(20.0, 1.0).along_m == pytest.approx(30.0)
    g.reference(np.array([30.0, 1.0, 0.0, 0.0, 0.0, 0.0]), 0, 0.0)
    assert g.progress(30.0, 1.0).along_m == pytest.approx(30.0)


def test_guidance_keys_are_controller_keys_with_one_definition():
    cfg = parse_controller_config(
        {"corner_radius_m": 0.0, "lateral_accel_m_s2": 0.2, "cruise_speed_m_s": 1.2}, "x.toml"
    )
    g = cfg.guidance()
    assert (g.corner_radius_m, g.lateral_accel_m_s2, g.cruise_speed_m_s) == (0.0, 0.2, 1.2)
    assert cfg.arrival_radius_m == g.arrival_radius_m == GuidanceConfig().arrival_radius_m
    for bad in ({"corner_radius_m": -1.0}, {"lateral_accel_m_s2": 0.0}, {"corner_raduis_m": 5}):
        with pytest.raises(SettingsError, match="corner|lateral"):
            parse_controller_config(bad, "x.toml")


def test_survey_metrics_score_the_legs_against_the_route_and_report_the_cut():
    """On a straight leg the path is the survey line itself; the fillets' cut shows only in
    max_route_deviation_m. A boat that flies the path exactly scores 0 cross-track."""
    from seadrone.runtime.evaluation.results import History

    sc = load_scenario(PATHS / "lawnmower.toml")
    g = route_guidance(sc, CFG)
    history = History()
    for i, s in enumerate(np.arange(0.0, g.length_m, 0.5)):
        x, y, yaw = g.point_at(s)
        history.add(
            i * 0.3,
            np.array([x, y, yaw, 1.5, 0.0, 0.0]),
            np.zeros(2),
            0.0,
            "",
            0,
            0.0,
            np.zeros((0, 2)),
        )
    m = path_following_metrics(sc, history)
    assert m["max_cross_track_m"] <= 2e-3
    r = CFG.corner_radius_m
    assert m["max_route_deviation_m"] == pytest.approx(r * (1.0 - 1.0 / math.sqrt(2)), abs=0.02)
    assert 0.5 <= m["straight_fraction"] <= 0.8


# --- closed loop ------------------------------------------------------------------------


#: The closed loops run the fast library (same OCP, same-step Ipopt fallback; held to Ipopt's
#: closed loop in test_fast_solver.py): `seadrone bench` path_following has the Ipopt figures.
BACKEND = "sqp"


@pytest.fixture(scope="module")
def mpc_runs():
    cache: dict = {}

    def run(name: str):
        if name not in cache:
            sc = load_scenario(PATHS / f"{name}.toml")
            r = simulate(sc, backend=BACKEND)
            cache[name] = (sc, r, path_following_metrics(sc, r.history))
        return cache[name]

    return run


@pytest.mark.slow
def test_lawnmower_survey_tracks_its_legs_within_bounds_without_current(mpc_runs):
    sc, run, m = mpc_runs("lawnmower")
    assert run.result["reached"]
    assert m["mean_cross_track_straight_m"] <= 0.3
    assert m["max_cross_track_m"] <= 1.5
    assert abs(m["mean_speed_over_ground_straight_m_s"] - 1.5) <= 0.15


@pytest.mark.slow
def test_lawnmower_survey_in_a_cross_current_is_held_by_the_current_estimate(mpc_runs):
    sc, run, m = mpc_runs("lawnmower_current")
    assert run.result["reached"]
    assert m["mean_cross_track_m"] <= 0.5
    assert run.result["current_estimate_error_m_s"] <= 0.05
    est = np.array(run.result["current_estimate_enu_m_s"])
    np.testing.assert_allclose(est, sc.current_enu_m_s, atol=0.05)


@pytest.mark.slow
def test_without_the_estimate_the_current_leaves_a_larger_error(mpc_runs):
    """The estimate is what makes the bound possible: switch it off and the error grows."""
    sc, run, m = mpc_runs("sharp_turn_current")
    blind = simulate(sc, backend=BACKEND, estimate_current=False)
    m_blind = path_following_metrics(sc, blind.history)
    assert m_blind["mean_cross_track_m"] > 1.5 * m["mean_cross_track_m"]


@pytest.mark.slow
@pytest.mark.parametrize(
    "name",
    [
        "lawnmower",
        "lawnmower_current",
        "sharp_turn",
        "sharp_turn_current",
        "figure_eight",
        "figure_eight_current",
    ],
)
def test_mpc_cross_track_is_at_least_twice_better_than_line_of_sight(mpc_runs, name):
    """Both fly the same rounded path at the same speeds (the scenario's guidance settings)
    and are scored by the same code."""
    sc, run, m = mpc_runs(name)
    base = simulate_baseline(sc)
    assert run.result["reached"] and base["reached"]
    assert base["mean_cross_track_m"] >= 2.0 * m["mean_cross_track_m"]


@pytest.mark.slow
def test_a_closed_route_is_not_reached_at_its_start(mpc_runs):
    sc, run, _ = mpc_runs("figure_eight")
    assert run.result["reached"] and run.result["time_to_goal_s"] > 100.0
    assert run.result["path_length_m"] > 200.0
