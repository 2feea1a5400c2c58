"""A route through a hazard, rerouted: the shortest way round the charted hazards and inside
the fence, as a few waypoints inserted into the leg that crossed them.

=====================  ====================================================================
``offset_m``           how far the detour's legs keep from every ``keep_out`` and inside the
                       ``keep_in``: hull radius + the map's ``clearance_m`` +
                       :attr:`DetourConfig.extra_m`
``blocked``            the ``keep_out`` polygons grown by ``offset_m`` (mitred corners, so
                       the detour turns at few points), united
``free``               the ``keep_in`` shrunk by ``offset_m`` (or the whole plane), less
                       ``blocked``: where a detour's leg may run
=====================  ====================================================================

How: the shortest path in a polygonal free region bends only at the region's own corners,
so the path is the shortest one in the visibility graph over the corners of ``free`` and the
leg's two ends (an edge wherever the straight segment stays in ``free``; Dijkstra over the
edge lengths). This is what ArduPilot Rover's own object avoidance does with the fence
(``OA_TYPE`` 2, ``libraries/AC_Avoidance/AP_OADijkstra.cpp``: the fence's polygons grown by
``OA_MARGIN_MAX``, a visibility graph over their corners, Dijkstra), done here once at route
load over the charts and the fence together. Why ``extra_m`` beyond the route check's hull
radius + clearance: the guidance rounds each corner with an arc (``corner_radius_m``) that
cuts inside it, and the MPC keeps its own planning margin; with a metre or two to spare the
reference stays where the OCP's half-planes are not pressed and the solve stays warm.

A leg that keeps clear is left alone; a waypoint or goal inside ``blocked`` is not moved
(the user put it there): the route is refused with one sentence, as when no way round
exists inside the fence. Geometry is shapely's; the graph is small (the corners of the
hazards near one leg) and built only for legs that need it.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, replace

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon, box
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from seadrone.runtime.control.hazards import HazardMap
from seadrone.runtime.control.route import Route, Waypoint

_COVER_TOL_M = 1e-6  # a segment along free's own boundary counts as inside it
#: Mitred corners no farther out than this many times the offset (shapely's mitre_limit):
#: a sharp corner gets a short bevel instead of a long spike.
_MITRE_LIMIT = 2.0


@dataclass(frozen=True)
class DetourConfig:
    #: Metres beyond hull radius + clearance that the detour's legs keep (see the module doc).
    extra_m: float = 1.5
    #: Hazard corners farther than this from the leg's ends (beyond the leg's length) are
    #: left out of the graph: a detour does not go the long way round a harbour.
    search_m: float = 200.0


class NoDetour(ValueError):
    """No way round: the message names the leg or waypoint and the hazard."""


@dataclass(frozen=True)
class Rerouted:
    route: Route
    #: Per rerouted leg: (leg number, waypoints inserted, extra length m), for the log.
    legs: tuple[tuple[int, int, float], ...]
    #: Where each of the original waypoints is in ``route.waypoints``.
    index: tuple[int, ...]

    def arc_lengths_m(self) -> list[float]:
        """Arc length along the new route from its start to each original waypoint."""
        xy = [(self.route.start_state[0], self.route.start_state[1])]
        xy += [(w.x_m, w.y_m) for w in self.route.waypoints]
        seg = [math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(xy, xy[1:], strict=False)]
        cum = np.cumsum(seg).tolist()
        return [cum[i] for i in self.index]

    def describe(self) -> str:
        parts = [f"leg {i}: {n} waypoint(s) round, +{extra:.1f} m" for i, n, extra in self.legs]
        return "; ".join(parts)


def reroute(
    route: Route,
    hazards: HazardMap,
    hull_radius_m: float,
    config: DetourConfig | None = None,
) -> Rerouted:
    """``route`` with every leg that comes within hull radius + clearance of a ``keep_out``
    (or leaves the ``keep_in`` shrunk by as much) replaced by the shortest way round.
    Raises :class:`NoDetour` when a waypoint lies in a hazard's margin or no way exists."""
    cfg = config or DetourConfig()
    if hazards.empty:
        return Rerouted(route, (), tuple(range(len(route.waypoints))))
    need_m = hull_radius_m + hazards.clearance_m
    offset_m = need_m + cfg.extra_m
    start = (route.start_state[0], route.start_state[1])
    if hazards.keep_in is not None and not hazards.keep_in.contains(Point(start)):
        raise NoDetour(f"the start {_xy(start)} is outside the inclusion fence")
    for k, poly in enumerate(hazards.keep_out):
        if poly.contains(Point(start)):
            raise NoDetour(f"the start {_xy(start)} is inside {_name(hazards, k)}")
    points = [start] + [(w.x_m, w.y_m) for w in route.waypoints]
    strict = _free_region(hazards, need_m)
    free = _free_region(hazards, offset_m)
    out: list[Waypoint] = []
    index: list[int] = []
    legs: list[tuple[int, int, float]] = []
    for i, w in enumerate(route.waypoints, start=1):
        a, b = points[i - 1], points[i]
        if not strict.covers(Point(b)):
            raise NoDetour(f"waypoint {i} {_xy(b)} is {_near(hazards, b, need_m)}")
        leg = LineString([a, b])
        # The first leg starts where the boat is, perhaps nearer the fence than the margin.
        region = strict.union(Point(a).buffer(need_m)) if i == 1 else strict
        if region.covers(leg):
            index.append(len(out))
            out.append(w)
            continue
        path = _shortest(free, a, b, cfg.search_m + leg.length, first=i == 1, start_m=offset_m)
        if path is None:
            raise NoDetour(
                f"leg {i} ({'start' if i == 1 else f'waypoint {i - 1}'} -> waypoint {i}) "
                f"crosses {_crossed(hazards, leg, need_m)} and there is no way round it "
                f"{offset_m:g} m clear (hull radius, clearance, {cfg.extra_m:g} m spare)"
                + (" inside the fence" if hazards.keep_in is not None else "")
            )
        out.extend(Waypoint(x, y, w.speed_m_s) for x, y in path[1:-1])
        index.append(len(out))
        out.append(w)
        legs.append((i, len(path) - 2, LineString(path).length - leg.length))
    return Rerouted(replace(route, waypoints=tuple(out)), tuple(legs), tuple(index))


def _free_region(hazards: HazardMap, offset_m: float) -> BaseGeometry:
    blocked = unary_union(
        [p.buffer(offset_m, join_style="mitre", mitre_limit=_MITRE_LIMIT) for p in hazards.keep_out]
    )
    if hazards.keep_in is not None:
        inside: BaseGeometry = hazards.keep_in.buffer(
            -offset_m, join_style="mitre", mitre_limit=_MITRE_LIMIT
        )
    else:
        x0, y0, x1, y1 = blocked.bounds
        pad = 1e4
        inside = box(x0 - pad, y0 - pad, x1 + pad, y1 + pad)
    free = inside.difference(blocked)
    shapely.prepare(free)
    return free


def _corners(free: BaseGeometry) -> np.ndarray:
    """The corners of ``free`` where a shortest path can bend: its reflex ones (a corner of
    a grown hazard, a corner of the fence pointing in)."""
    polys = list(getattr(free, "geoms", [free]))
    pts: list[np.ndarray] = []
    for poly in polys:
        if not isinstance(poly, Polygon) or poly.is_empty:
            continue
        oriented = shapely.geometry.polygon.orient(poly, sign=1.0)
        for ring in (oriented.exterior, *oriented.interiors):
            xy = np.asarray(ring.coords, dtype=float)[:-1]
            prev, nxt = np.roll(xy, 1, axis=0), np.roll(xy, -1, axis=0)
            u, v = xy - prev, nxt - xy
            cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
            # The free side is on the left of every oriented edge: a right turn is reflex.
            pts.append(xy[cross < 0.0])
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def _shortest(
    free: BaseGeometry,
    a: tuple[float, float],
    b: tuple[float, float],
    search_m: float,
    first: bool,
    start_m: float,
) -> list[tuple[float, float]] | None:
    corners = _corners(free)
    ends = np.array([a, b], dtype=float)
    if corners.size:
        reach = np.minimum(np.hypot(*(corners - ends[0]).T), np.hypot(*(corners - ends[1]).T))
        corners = corners[reach <= search_m]
    nodes = np.concatenate([ends, corners])
    n = nodes.shape[0]
    i, j = np.triu_indices(n, k=1)
    segs = shapely.linestrings(np.stack([nodes[i], nodes[j]], axis=1))
    ok = shapely.covers(free.buffer(_COVER_TOL_M), segs)
    if first:
        # The boat may start nearer a hazard or the fence than the offset: edges from the
        # start may pass through the part of its own neighbourhood that is not free.
        near = free.union(Point(a).buffer(start_m)).buffer(_COVER_TOL_M)
        from_a = i == 0
        ok[from_a] = shapely.covers(near, segs[from_a])
    length = np.hypot(*(nodes[i] - nodes[j]).T)
    adj: list[list[tuple[int, float]]] = [[] for _ in range(n)]
    for p, q, d in zip(i[ok].tolist(), j[ok].tolist(), length[ok].tolist(), strict=True):
        adj[p].append((q, d))
        adj[q].append((p, d))
    dist = [math.inf] * n
    prev = [-1] * n
    dist[0] = 0.0
    heap = [(0.0, 0)]
    while heap:
        d, u = heapq.heappop(heap)
        if u == 1:
            break
        if d > dist[u]:
            continue
        for v, w in adj[u]:
            if d + w < dist[v]:
                dist[v], prev[v] = d + w, u
                heapq.heappush(heap, (d + w, v))
    if not math.isfinite(dist[1]):
        return None
    path = [1]
    while path[-1] != 0:
        path.append(prev[path[-1]])
    return [(float(nodes[k][0]), float(nodes[k][1])) for k in reversed(path)]


def _xy(p: tuple[float, float]) -> str:
    return f"({p[0]:g}, {p[1]:g})"


def _name(hazards: HazardMap, k: int) -> str:
    return hazards.names[k] if hazards.names else f"keep_out[{k}]"


def _near(hazards: HazardMap, p: tuple[float, float], need_m: float) -> str:
    for k, poly in enumerate(hazards.keep_out):
        gap_m = poly.distance(Point(p))
        if gap_m < need_m:
            return (
                f"{gap_m:.1f} m from {_name(hazards, k)}, within the {need_m:g} m of hull "
                "radius and clearance"
            )
    return f"within {need_m:g} m (hull radius and clearance) of the inclusion fence's edge"


def _crossed(hazards: HazardMap, leg: LineString, need_m: float) -> str:
    names = [_name(hazards, k) for k, p in enumerate(hazards.keep_out) if leg.distance(p) < need_m]
    return ", ".join(names) if names else "the inclusion fence's margin"
