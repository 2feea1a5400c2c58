"""The convex safe region around the plan: H half-planes per node from a :class:`HazardMap`.

The OCP holds charted hazards and the fence as soft linear constraints, per node k = 1..N and
half-plane i ``n_ki . p_k + Z_k >= offset_ki`` (``design/ocp.py``). This module chooses them
every step from where the previous plan (the warm start) puts node k, ``q_k``:

==============  ==========================================================================
``q_k``         node k's predicted position (ENU m): the last plan shifted to now, or the
                reference when there is no plan yet
``e``           one boundary edge (segment a -> b) of a ``keep_out`` polygon (its outline
                and holes) or of the ``keep_in`` polygon
``c``           the point of ``e`` nearest to ``q_k``; ``d = |q_k - c|``
``n``           unit normal, pointing from ``c`` into the free side: ``(q_k - c) / d`` when
                ``q_k`` is on the free side (outside a ``keep_out``, inside the ``keep_in``),
                ``(c - q_k) / d`` when it is not (the way out), the edge's own normal
                towards the free side when ``d`` = 0
``margin``      the map's ``clearance_m`` + the hull radius + ``[controller]
                planning_margin_m`` (as for vessel slots: the slack's give never eats the
                declared clearance)
``offset``      ``n . c + margin``: the boat's centre keeps ``n . p_k >= offset``
==============  ==========================================================================

Why this keeps the boat out: a segment is convex, so the whole edge lies at
``n . p <= n . c`` and the half-plane excludes it with ``margin`` to spare. To enter a
polygon a path must cross one of its edges, and the edges a node can reach before the rows
are rebuilt (every step) are the nearest ones. Why convex per node: node k's region is the
intersection of its half-planes; the OCP keeps linear hazard rows, and RTI a QP.

Which ones: the edges within ``margin + reach_m`` of ``q_k``; first the nearest edge of each
polygon (a round buoy's many short edges do not crowd out the fence), then the remaining
nearest, skipping an edge whose nearest point a row taken already keeps out by the margin
(every other edge of a convex polygon, the second of two edges at the nearest vertex): they
only matter for non-convex outlines. A node inside a ``keep_out`` (or outside the
``keep_in``) gets only that polygon's nearest way out: ways out through different edges
point apart and together would leave nothing. Unused rows are inert (n = 0, offset = -1).

Behind a ``keep_out`` (the segment from ``q_k`` to the reference's end crosses ``G``, the
polygon's convex hull grown by the margin), the nearest edge's half-plane faces the plan and
nothing in the cost pulls it sideways: the plan stops in front of the face. The tangent from
``q_k`` to ``G`` on the side the boat passes (the one ``G`` reaches less far into from the
line boat -> aim: the shorter way round) takes its place; it keeps ``G`` out and leaves the
way along it open, so the same pull slides the plan round the corner. A node already inside
``G`` gets the boat's own tangent. Only where the reference (``aim_enu_m``, all its nodes)
itself crosses ``G``: a reference that goes round (``detour.py``) needs no tangent, and a
tangent, drawn through its node, would pin the warm start to its boundary. Polygon geometry
(orientation, point in polygon, hulls) is shapely's; the distances to all edges are one
numpy computation.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from seadrone.runtime.control.hazards import HazardMap

#: n_x, n_y, offset of an unused half-plane (``design/ocp.py``'s INERT_HALFPLANE).
INERT = (0.0, 0.0, -1.0)
_SAME_PLANE = 1e-9  # m: a point this close to a half-plane's boundary counts as on it
_ON_EDGE_M = 1e-9  # a node this close to an edge takes the edge's own normal


@dataclass(frozen=True)
class SafeRegionConfig:
    #: Features farther than margin + this from a node's predicted position get no half-plane:
    #: a node moves well under this between two steps (0.1 s at a few m/s), and an unused
    #: row costs the solvers nothing.
    reach_m: float = 10.0


@dataclass(frozen=True)
class _Edges:
    a: np.ndarray  # (M, 2) start points
    b: np.ndarray  # (M, 2) end points
    free_normal: np.ndarray  # (M, 2) unit normal towards the free side
    source: np.ndarray  # (M,) index of the polygon the edge belongs to
    polygons: tuple[Polygon, ...]
    keep_in: np.ndarray  # (sources,) True for the inclusion polygon


@functools.lru_cache(maxsize=8)
def _edges(hazards: HazardMap) -> _Edges:
    """The map's edges, built once per map (the controller's map changes only with a new
    fence)."""
    a, b, nrm, src = [], [], [], []
    polys: list[Polygon] = list(hazards.keep_out)
    if hazards.keep_in is not None:
        polys.append(hazards.keep_in)
    keep_in = np.zeros(len(polys), dtype=bool)
    if hazards.keep_in is not None:
        keep_in[-1] = True
    for i, poly in enumerate(polys):
        # Oriented: the outline counter-clockwise, holes clockwise, so the polygon's inside
        # is on the left of every edge and its right-hand normal points out of it.
        oriented = orient(poly, sign=1.0)
        for ring in (oriented.exterior, *oriented.interiors):
            xy = np.asarray(ring.coords, dtype=float)
            seg_a, seg_b = xy[:-1], xy[1:]
            d = seg_b - seg_a
            length = np.hypot(d[:, 0], d[:, 1])
            keep = length > 0.0
            right = np.stack([d[:, 1], -d[:, 0]], axis=1) / np.where(keep, length, 1.0)[:, None]
            a.append(seg_a[keep])
            b.append(seg_b[keep])
            nrm.append(-right[keep] if keep_in[i] else right[keep])
            src.append(np.full(int(keep.sum()), i))
    if not a:
        empty = np.zeros((0, 2))
        return _Edges(empty, empty, empty, np.zeros(0, dtype=int), (), keep_in)
    return _Edges(
        np.concatenate(a),
        np.concatenate(b),
        np.concatenate(nrm),
        np.concatenate(src),
        tuple(polys),
        keep_in,
    )


def halfplanes(
    hazards: HazardMap,
    path_enu_m: np.ndarray,
    aim_enu_m: np.ndarray,
    count: int,
    margin_m: float,
    config: SafeRegionConfig | None = None,
) -> np.ndarray:
    """(N, count, 3) half-planes ``n_x, n_y, offset`` for nodes 1..N of the predicted path
    ``path_enu_m`` (N+1, 2; node 0 is the boat now). ``aim_enu_m`` is where the plan is
    pulled to: the reference's positions (N+1, 2), or only its end (2,); rows not needed
    are :data:`INERT`."""
    cfg = config or SafeRegionConfig()
    path = np.asarray(path_enu_m, dtype=float).reshape(-1, 2)
    reference = np.asarray(aim_enu_m, dtype=float).reshape(-1, 2)
    q = path[1:]
    out = np.tile(np.asarray(INERT), (q.shape[0], count, 1))
    if hazards.empty or count == 0:
        return out
    e = _edges(hazards)
    # Nearest point of every edge to every node: (N, M).
    ab = e.b - e.a
    t = np.einsum("nmk,mk->nm", q[:, None, :] - e.a[None], ab) / np.einsum("mk,mk->m", ab, ab)
    c = e.a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
    d = q[:, None, :] - c
    dist = np.hypot(d[..., 0], d[..., 1])
    # Which nodes are on the free side of each polygon (outside a keep_out, inside keep_in).
    inside = np.stack([shapely.contains_xy(p, q[:, 0], q[:, 1]) for p in e.polygons], axis=1)
    free = inside == e.keep_in[None, :]  # (N, sources)
    free_e = free[:, e.source]  # (N, M)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.where(free_e[..., None], d, -d) / dist[..., None]
    on_edge = dist <= _ON_EDGE_M
    n = np.where(on_edge[..., None], e.free_normal[None], n)
    offset = np.einsum("nmk,nmk->nm", n, c) + margin_m
    rows_nm = np.concatenate([n, offset[..., None]], axis=2)
    within = dist <= margin_m + cfg.reach_m
    order = np.argsort(np.where(within, dist, np.inf), axis=1, kind="stable")
    n_near = within.sum(axis=1).tolist()
    source = e.source.tolist()
    free_l = free.tolist()
    tangents = _tangents(hazards, path, reference, margin_m)
    for k in range(q.shape[0]):
        # Only the edges in reach, as plain floats (fast to scan; converting all N x M rows
        # was most of this function's time with a harbour's few hundred edges).
        near = order[k, : n_near[k]]
        rows = rows_nm[k, near].tolist()
        near_pt = c[k, near].tolist()
        seen: set[int] = set()
        lead: list[list[float]] = []
        rest: list[int] = []
        for j, m in enumerate(near.tolist()):
            i = source[m]
            if i in seen:
                # Inside a keep_out (or outside the keep_in) only the nearest way out counts:
                # the ways out through other edges point elsewhere and together are empty.
                # Behind a keep_out the tangent alone stands for it.
                if free_l[k][i] and (k, i) not in tangents:
                    rest.append(j)
                continue
            seen.add(i)
            lead.append(tangents.get((k, i), rows[j]))
        chosen = lead[:count]
        for j in rest:
            if len(chosen) == count:
                break
            # An edge whose nearest point a row already keeps out by the margin adds nothing
            # (every other edge of a convex polygon, two edges meeting at the nearest vertex).
            cx, cy = near_pt[j]
            if any(r[0] * cx + r[1] * cy <= r[2] - margin_m + _SAME_PLANE for r in chosen):
                continue
            chosen.append(rows[j])
        if chosen:
            out[k, : len(chosen)] = chosen
    return out


def _tangents(
    hazards: HazardMap, path: np.ndarray, reference: np.ndarray, margin_m: float
) -> dict[tuple[int, int], list[float]]:
    """Half-planes for the nodes a ``keep_out`` stands between and the aim: the tangent from
    the node to the polygon's convex hull grown by the margin, on the side the boat passes.

    The nearest edge's half-plane of a face across the way is normal to the way: the
    reference pulls the plan straight into it and nothing pulls it sideways, so the plan
    stops in front of the face. The tangent through the node keeps the hull on one side and
    leaves the way along the tangent open, so the same pull slides the node round the
    corner. The side is the one the hull reaches less far into from the line boat -> aim
    (the shorter way round); it is recomputed every step, and once the plan is on its way
    round, that side only gets shorter.

    Only where the reference itself runs into the grown hull: a reference that goes round
    the hazard (a rerouted route, ``detour.py``) pulls the plan round it already, and a
    tangent through the node would put the warm start on a row's boundary every step (the
    solvers then need several iterations where they need two)."""
    out: dict[tuple[int, int], list[float]] = {}
    boat, q = path[0], path[1:]
    aim = reference[-1]
    ref_line = shapely.linestrings(reference) if len(reference) > 1 else shapely.points(aim)
    for i, poly in enumerate(hazards.keep_out):
        hull, v = _grown_hull(poly, margin_m)
        if len(reference) > 1 and not shapely.intersects(hull, ref_line):
            continue
        way = aim - boat
        length = float(np.hypot(*way))
        if length == 0.0:
            continue
        left = np.array([-way[1], way[0]]) / length
        s = (v - boat) @ left
        pass_left = float(s.max()) < float(-s.min())
        lines = shapely.linestrings(
            np.stack([q, np.broadcast_to(aim, q.shape)], axis=1)  # (N, 2 points, 2)
        )
        blocked = shapely.intersects(hull, lines)
        within = shapely.contains_xy(hull, q[:, 0], q[:, 1])
        boat_row = None
        if not shapely.contains_xy(hull, boat[0], boat[1]):
            boat_row = _tangent(v, boat, aim, pass_left)
        for k in np.flatnonzero(blocked).tolist():
            if not within[k]:
                out[(k, i)] = _tangent(v, q[k], aim, pass_left)
            elif boat_row is not None:
                # Already in the grown hull: back out to the boat's own line of sight
                # past the corner, which leads round it too.
                out[(k, i)] = boat_row
    return out


@functools.lru_cache(maxsize=64)
def _grown_hull(poly: Polygon, margin_m: float) -> tuple[Polygon, np.ndarray]:
    """The polygon's convex hull grown by the margin, mitred (so it contains the true grown
    hull's rounded corners: a tangent to it never cuts a corner of the margin), and its
    vertices; once per polygon and margin."""
    hull = poly.convex_hull.buffer(margin_m, join_style="mitre")
    shapely.prepare(hull)
    return hull, np.asarray(hull.exterior.coords, dtype=float)[:-1]


def _tangent(v: np.ndarray, q: np.ndarray, aim: np.ndarray, pass_left: bool) -> list[float]:
    """The half-plane bounded by the tangent from ``q`` to the convex polygon with vertices
    ``v`` on the passing side, the polygon outside it: ``n . p >= n . q``."""
    rel = v - q
    u = aim - q
    ang = np.arctan2(u[0] * rel[:, 1] - u[1] * rel[:, 0], rel @ u)
    j = int(np.argmax(ang)) if pass_left else int(np.argmin(ang))
    tdir = rel[j] / np.hypot(*rel[j])
    normal = np.array([-tdir[1], tdir[0]]) if pass_left else np.array([tdir[1], -tdir[0]])
    return [float(normal[0]), float(normal[1]), float(normal @ q)]


def intrusion_m(
    hazards: HazardMap, positions_enu_m: np.ndarray, hull_radius_m: float
) -> np.ndarray:
    """Per centre position: how far the hull is inside the declared clearance (m, 0 when
    clear): clearance + hull radius minus the distance to the nearest ``keep_out`` (0 inside
    one) and minus the depth inside the ``keep_in`` (negative outside). The measure the
    half-planes are meant to keep at zero, for tests and reports."""
    pts = np.asarray(positions_enu_m, dtype=float).reshape(-1, 2)
    need = hazards.clearance_m + hull_radius_m
    worst = np.zeros(pts.shape[0])
    geoms = shapely.points(pts[:, 0], pts[:, 1])
    for poly in hazards.keep_out:
        worst = np.maximum(worst, need - shapely.distance(poly, geoms))
    if hazards.keep_in is not None:
        inside = shapely.contains_xy(hazards.keep_in, pts[:, 0], pts[:, 1])
        depth = np.where(inside, 1.0, -1.0) * shapely.distance(hazards.keep_in.boundary, geoms)
        worst = np.maximum(worst, need - depth)
    return worst
