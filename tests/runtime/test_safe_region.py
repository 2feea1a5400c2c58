"""The safe region's half-planes (runtime/control/safe_region.py): each keeps its hazard out
with the margin, the fence's face inwards, unused rows are inert, and a face across the way
is replaced by the tangent that leads round it."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

from seadrone.runtime.control.hazards import NO_HAZARDS, HazardMap
from seadrone.runtime.control.safe_region import INERT, halfplanes, intrusion_m

MARGIN_M = 3.0
H = 4


def _straight(x0: float, x1: float, n: int = 20) -> np.ndarray:
    return np.stack([np.linspace(x0, x1, n + 1), np.zeros(n + 1)], axis=1)


def _satisfied_by(row: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ row[:2] >= row[2] - 1e-9


def test_no_hazards_give_only_inert_rows():
    hp = halfplanes(NO_HAZARDS, _straight(0, 10), np.array([10.0, 0.0]), H, MARGIN_M)
    assert hp.shape == (20, H, 3)
    assert np.all(hp == np.array(INERT))


def test_the_rows_of_a_node_keep_its_hazards_out_by_the_margin():
    """Beside the way (no tangents): the rows of a node together exclude every hazard grown
    by the margin that is within reach, and all hold at the node (3 m and more from both);
    a node between the two has a row from each, one row each since both are convex."""
    pier = box(10.0, 6.0, 30.0, 9.0)
    buoy = shapely.Point(20.0, -7.0).buffer(1.5, quad_segs=8)
    hz = HazardMap(keep_out=(pier, buoy), clearance_m=1.0)
    path = _straight(0, 40)
    hp = halfplanes(hz, path, path[-1], H, MARGIN_M)
    grown = [np.asarray(p.buffer(MARGIN_M - 1e-6).exterior.coords) for p in (pier, buoy)]
    checked = 0
    for k in range(hp.shape[0]):
        rows = hp[k][(hp[k, :, 0] != 0) | (hp[k, :, 1] != 0)]
        assert all(_satisfied_by(r, path[k + 1][None]).all() for r in rows)
        for poly, g in zip((pier, buoy), grown, strict=True):
            if poly.distance(shapely.Point(*path[k + 1])) > MARGIN_M + 10.0:
                continue
            checked += 1
            kept_out = np.zeros(len(g), dtype=bool)
            for r in rows:
                kept_out |= ~_satisfied_by(r, g)
            assert kept_out.all(), (k, rows)
    assert checked > 20
    k = 10  # x = 20, between the pier and the buoy
    assert np.count_nonzero((hp[k, :, 0] != 0) | (hp[k, :, 1] != 0)) == 2


def test_unused_rows_are_inert_and_far_hazards_get_none():
    far = box(100.0, 100.0, 110.0, 110.0)
    hz = HazardMap(keep_out=(far,), clearance_m=1.0)
    path = _straight(0, 10)
    hp = halfplanes(hz, path, path[-1], H, MARGIN_M)
    assert np.all(hp == np.array(INERT))


def test_the_fence_edges_face_inwards():
    fence = Polygon([(-10, -5), (50, -5), (50, 5), (-10, 5)])
    hz = HazardMap(keep_in=fence, clearance_m=0.5)
    path = _straight(0, 40)
    hp = halfplanes(hz, path, path[-1], H, MARGIN_M)
    k = 10
    rows = {tuple(np.round(r, 9)) for r in hp[k] if r[0] != 0 or r[1] != 0}
    # y >= -5 + 3 and -y >= -(5 - 3): the two long edges, pointing in
    assert (0.0, 1.0, -2.0) in rows and (0.0, -1.0, -2.0) in rows


def test_a_node_inside_a_hazard_gets_one_way_out():
    """With the boat itself too close to use a tangent (inside the grown box), a node inside
    the box gets only its nearest way out: the others point elsewhere and together are
    empty."""
    hz = HazardMap(keep_out=(box(10.0, -2.0, 16.0, 6.0),), clearance_m=1.0)
    path = _straight(12, 20)  # node 9 at x = 15.6: inside, 0.4 m from the far edge
    hp = halfplanes(hz, path, path[-1], H, MARGIN_M)
    k = 8
    assert path[k + 1][0] == pytest.approx(15.6)
    rows = hp[k][(hp[k, :, 0] != 0) | (hp[k, :, 1] != 0)]
    assert len(rows) == 1
    np.testing.assert_allclose(rows[0], [1.0, 0.0, 16.0 + MARGIN_M], atol=1e-12)


def test_a_face_across_the_way_is_replaced_by_the_tangent_on_the_shorter_side():
    """A box across the path, reaching 2 m to the right of it and 4 m to the left: each node
    in reach gets one row, the tangent from it to the grown box on the right, through the
    node and tilted away from the face's normal (-1, 0), which would stop the plan."""
    box_ = box(15.0, -2.0, 21.0, 4.0)
    hz = HazardMap(keep_out=(box_,), clearance_m=1.0)
    path = _straight(0, 10)
    hp = halfplanes(hz, path, np.array([40.0, 0.0]), H, MARGIN_M)
    grown = np.asarray(box_.buffer(MARGIN_M - 1e-6).exterior.coords)
    in_reach = 0
    for k in range(hp.shape[0]):
        rows = hp[k][(hp[k, :, 0] != 0) | (hp[k, :, 1] != 0)]
        if box_.distance(shapely.Point(*path[k + 1])) > MARGIN_M + 10.0:
            assert len(rows) == 0
            continue
        in_reach += 1
        assert len(rows) == 1
        n, offset = rows[0][:2], rows[0][2]
        assert n[1] < -0.1  # the region lies to the right (south), along the tangent
        assert n @ path[k + 1] == pytest.approx(offset)  # through the node
        assert not _satisfied_by(rows[0], grown).any()
    assert in_reach > 10


def test_a_reference_that_goes_round_the_face_gets_no_tangents_and_the_warm_start_is_inside():
    """The same box, the reference rerouted round its south end (detour.py): the nodes keep
    the nearest-edge rows, none drawn through the node, so the warm start (the plan along the
    reference) is strictly inside every row and not on a boundary it would be pinned to;
    the same reference straight through the box still gets the tangents."""
    box_ = box(15.0, -2.0, 21.0, 4.0)
    hz = HazardMap(keep_out=(box_,), clearance_m=1.0)
    spare = MARGIN_M + 1.5  # the grown box's corners, 1.5 m further out
    way = [(0.0, 0.0), (15.0 - spare, -2.0 - spare), (21.0 + spare, -2.0 - spare), (40.0, 0.0)]
    ref = np.concatenate(
        [np.linspace(a, b, 8)[:-1] for a, b in zip(way, way[1:], strict=False)] + [[way[-1]]]
    )
    hp = halfplanes(hz, ref, ref, H, MARGIN_M)
    used = (hp[:, :, 0] != 0) | (hp[:, :, 1] != 0)
    assert used.any()
    slack = np.einsum("nk,nhk->nh", ref[1:], hp[:, :, :2]) - hp[:, :, 2]
    assert slack[used].min() > 1.0  # the 1.5 m spare the detour keeps, less the corner
    through = _straight(0, 40)
    hp = halfplanes(hz, through, through, H, MARGIN_M)
    used = (hp[:, :, 0] != 0) | (hp[:, :, 1] != 0)
    slack = np.einsum("nk,nhk->nh", through[1:], hp[:, :, :2]) - hp[:, :, 2]
    assert np.isclose(slack[used], 0.0).any()  # the tangents, through their nodes


def test_intrusion_measures_the_declared_clearance_from_the_hull():
    hz = HazardMap(keep_out=(box(0.0, 0.0, 1.0, 1.0),), clearance_m=1.0)
    got = intrusion_m(hz, np.array([[4.0, 0.5], [2.5, 0.5], [0.5, 0.5]]), hull_radius_m=2.0)
    np.testing.assert_allclose(got, [0.0, 1.5, 3.0])


@pytest.mark.parametrize("count", [1, 2])
def test_no_more_rows_than_the_ocp_holds(count):
    hz = HazardMap(
        keep_out=tuple(box(x, 4.0, x + 1.0, 5.0) for x in range(0, 20, 2)), clearance_m=0.5
    )
    path = _straight(0, 20)
    hp = halfplanes(hz, path, path[-1], count, MARGIN_M)
    assert hp.shape == (20, count, 3)
    assert np.all((hp[:, :, 0] != 0) | (hp[:, :, 1] != 0))
