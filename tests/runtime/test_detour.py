"""A route through a charted hazard is rerouted round it (runtime/control/detour.py): the
shortest way inside the fence with hull radius + clearance + the spare kept, legs that keep
clear left alone; a waypoint in a hazard or no way round is refused with one sentence."""

from __future__ import annotations

import math

import pytest
from shapely.geometry import LineString, Point, box

from seadrone.runtime.control.detour import DetourConfig, NoDetour, reroute
from seadrone.runtime.control.hazards import HazardMap
from seadrone.runtime.control.route import Pose, Route, Waypoint, hazard_conflict

HULL_M = 2.5
PIER = box(18.0, -6.0, 24.0, 3.0)  # across the way (0, 0) -> (40, 0), more of it to the south
FENCE = box(-10.0, -30.0, 50.0, 30.0)


def _route(*xy: tuple[float, float]) -> Route:
    wps = tuple(Waypoint(x, y) for x, y in xy)
    return Route(
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), Pose(xy[-1][0], xy[-1][1], None), wps, 3.0, 0.5, 5.0
    )


def _map(*keep_out, keep_in=FENCE, clearance_m=1.0) -> HazardMap:
    names = tuple(f"h{i}" for i in range(len(keep_out)))
    return HazardMap(tuple(keep_out), keep_in, clearance_m, names)


def test_a_leg_through_a_pier_goes_round_its_nearer_end_keeping_the_offset():
    hz = _map(PIER)
    got = reroute(_route((40.0, 0.0)), hz, HULL_M)
    wps = got.route.waypoints
    assert (wps[-1].x_m, wps[-1].y_m) == (40.0, 0.0)  # the goal is still the last waypoint
    assert len(wps) == 3 and all(w.y_m > 3.0 for w in wps[:-1])  # round the north end: shorter
    offset = HULL_M + hz.clearance_m + DetourConfig().extra_m
    path = LineString([(0.0, 0.0)] + [(w.x_m, w.y_m) for w in wps])
    assert path.distance(PIER) == pytest.approx(offset, abs=1e-6)
    assert hazard_conflict(got.route, hz, HULL_M) is None
    ((leg, inserted, extra_m),) = got.legs
    assert (leg, inserted) == (1, 2) and extra_m == pytest.approx(path.length - 40.0)
    # Shortest: no longer than going round the pier's grown box by its two north corners.
    x0, x1, y1 = 18.0 - offset, 24.0 + offset, 3.0 + offset
    round_box = math.hypot(x0, y1) + (x1 - x0) + math.hypot(40.0 - x1, y1)
    assert path.length <= round_box + 1e-9


def test_legs_that_keep_clear_are_left_alone():
    hz = _map(box(18.0, 20.0, 24.0, 25.0))
    route = _route((20.0, 0.0), (40.0, 0.0))
    got = reroute(route, hz, HULL_M)
    assert got.route == route and got.legs == ()


def test_only_the_leg_that_crosses_is_rerouted_and_speeds_are_kept():
    hz = _map(PIER)
    route = _route((10.0, 0.0), (40.0, 0.0))
    route = Route(
        route.start_state,
        route.goal,
        (Waypoint(10.0, 0.0, 1.0), Waypoint(40.0, 0.0, 2.0)),
        3.0,
        0.5,
        5.0,
    )
    got = reroute(route, hz, HULL_M)
    assert got.route.waypoints[0] == Waypoint(10.0, 0.0, 1.0)
    assert [leg for leg, _, _ in got.legs] == [2]
    assert all(w.speed_m_s == 2.0 for w in got.route.waypoints[1:])


def test_a_waypoint_in_a_hazards_margin_is_refused_not_moved():
    with pytest.raises(NoDetour, match=r"waypoint 1 \(22, 0\) is 0.0 m from h0"):
        reroute(_route((22.0, 0.0)), _map(PIER), HULL_M)


def test_no_way_round_inside_the_fence_is_refused_naming_the_leg_and_hazard():
    boom = box(18.0, -40.0, 22.0, 40.0)  # from fence to fence
    with pytest.raises(
        NoDetour, match=r"leg 1 \(start -> waypoint 1\) crosses h0 .*inside the fence"
    ):
        reroute(_route((40.0, 0.0)), _map(boom), HULL_M)


def test_the_fences_own_corner_is_cut_round_inside_it():
    """An L-shaped fence: the way to the far arm bends at the fence's inner corner."""
    ell = FENCE.difference(box(10.0, -35.0, 55.0, 10.0))  # keep_in: the west and north arms
    hz = HazardMap((), ell, 1.0)
    route = Route(
        (0.0, -20.0, 0.0, 0.0, 0.0, 0.0),
        Pose(40.0, 20.0, None),
        (Waypoint(40.0, 20.0),),
        3.0,
        0.5,
        5.0,
    )
    got = reroute(route, hz, HULL_M)
    assert len(got.route.waypoints) == 2
    bend = got.route.waypoints[0]
    assert bend.x_m < 10.0 and bend.y_m > 10.0  # inside the corner, offset into the fence
    assert hazard_conflict(got.route, hz, HULL_M) is None
    assert ell.contains(Point(bend.x_m, bend.y_m))


def test_the_original_waypoints_keep_their_arc_length_along_the_new_route():
    got = reroute(_route((10.0, 0.0), (40.0, 0.0)), _map(PIER), HULL_M)
    assert got.route.waypoints[got.index[0]] == Waypoint(10.0, 0.0)
    assert got.route.waypoints[got.index[1]] == Waypoint(40.0, 0.0)
    xy = [(0.0, 0.0)] + [(w.x_m, w.y_m) for w in got.route.waypoints]
    assert got.arc_lengths_m() == pytest.approx([10.0, LineString(xy).length])


def test_a_start_outside_the_fence_or_in_a_hazard_is_refused_as_such():
    outside = Route(
        (60.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        Pose(40.0, 0.0, None),
        (Waypoint(40.0, 0.0),),
        3.0,
        0.5,
        5.0,
    )
    with pytest.raises(NoDetour, match=r"the start \(60, 0\) is outside the inclusion fence"):
        reroute(outside, _map(PIER), HULL_M)
    inside = Route(
        (20.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        Pose(40.0, 0.0, None),
        (Waypoint(40.0, 0.0),),
        3.0,
        0.5,
        5.0,
    )
    with pytest.raises(NoDetour, match=r"the start \(20, 0\) is inside h0"):
        reroute(inside, _map(PIER), HULL_M)
