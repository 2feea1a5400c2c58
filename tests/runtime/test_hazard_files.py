"""Hazard map files (GeoJSON, QGroundControl .plan geoFence, scenario [[hazards]]) -> the
HazardMap in ENU, and bad input: one error naming the file and the feature, exit 2."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from shapely.geometry import Point

from seadrone.firmware_bridge.vessel.frames import SIMULATION_ORIGIN, enu_to_geodetic
from seadrone.firmware_bridge.vessel.settings import MAX_MAP_BYTES, SettingsError
from seadrone.runtime.control.hazard_files import (
    circle_polygon,
    hazard_map,
    load_geojson,
)
from seadrone.runtime.control.route import hazard_conflict
from seadrone.runtime.evaluation.scenario import load_scenario
from seadrone.runtime.service.world import load_hazard_file

ORIGIN = SIMULATION_ORIGIN


def _lonlat(x_m: float, y_m: float) -> list[float]:
    lat, lon, _ = enu_to_geodetic(x_m, y_m, 0.0, ORIGIN)
    return [lon, lat]


def _feature(geometry: dict[str, Any], **props: Any) -> dict[str, Any]:
    return {"type": "Feature", "properties": props, "geometry": geometry}


def _polygon(*xy: tuple[float, float]) -> dict[str, Any]:
    ring = [_lonlat(x, y) for x, y in xy]
    return {"type": "Polygon", "coordinates": [ring + [ring[0]]]}


def _write(tmp_path: Path, features: list[dict[str, Any]], name: str = "map.geojson") -> Path:
    f = tmp_path / name
    f.write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    return f


def test_geojson_polygon_line_and_point_land_in_enu_where_pymap3d_puts_them(tmp_path):
    f = _write(
        tmp_path,
        [
            _feature(_polygon((10, 0), (20, 0), (20, 5), (10, 5)), name="pier"),
            _feature(
                {"type": "LineString", "coordinates": [_lonlat(0, 30), _lonlat(40, 30)]},
                name="breakwater",
                width_m=4.0,
            ),
            _feature(
                {"type": "Point", "coordinates": _lonlat(-10, -10)}, name="moored", radius_m=3
            ),
            _feature(_polygon((-50, -50), (80, -50), (80, 80), (-50, 80)), kind="keep_in"),
        ],
    )
    features = load_geojson(f, ORIGIN)
    hm = hazard_map(features, 2.0, f)
    assert [n.split(": ")[1] for n in hm.names] == ["pier", "breakwater", "moored"]
    pier, wall, boat = hm.keep_out
    # Round-trip through lat/lon: the pier's corners are where they were drawn (mm).
    assert pier.bounds == pytest.approx((10, 0, 20, 5), abs=1e-3)
    # The line is buffered by half its width on each side, round caps at the ends.
    assert wall.bounds == pytest.approx((-2, 28, 42, 32), abs=1e-3)
    assert wall.contains(Point(20, 31.9)) and not wall.contains(Point(20, 32.1))
    assert boat.contains(Point(-10, -7.01)) and hm.keep_in is not None
    assert hm.keep_in.bounds == pytest.approx((-50, -50, 80, 80), abs=1e-3)
    assert hm.clearance_m == 2.0


def test_a_keep_out_circle_polygon_holds_the_circle_and_a_keep_in_one_is_inside_it():
    r = 5.0
    out, inside = circle_polygon(0, 0, r, keep_in=False), circle_polygon(0, 0, r, keep_in=True)
    # The 32-gon's edges: tangent-outside the circle for keep_out, chords inside for keep_in.
    assert out.exterior.distance(Point(0, 0)) == pytest.approx(r, rel=1e-9)
    assert out.contains(Point(0, 0).buffer(r * 0.9999, quad_segs=64))
    assert Point(0, 0).buffer(r * 1.0001, quad_segs=64).contains(inside)
    assert inside.exterior.distance(Point(0, 0)) == pytest.approx(r * math.cos(math.pi / 32))


def test_several_inclusion_areas_are_intersected_as_ardupilot_does(tmp_path):
    f = _write(
        tmp_path,
        [
            _feature(_polygon((0, 0), (100, 0), (100, 100), (0, 100)), kind="keep_in"),
            _feature(_polygon((50, 0), (150, 0), (150, 100), (50, 100)), kind="keep_in"),
        ],
    )
    hm = hazard_map(load_geojson(f, ORIGIN), 1.0, f)
    assert hm.keep_in is not None
    assert hm.keep_in.bounds == pytest.approx((50, 0, 100, 100), abs=1e-3)


def test_a_keep_in_polygons_hole_is_an_exclusion_zone(tmp_path):
    shell = [_lonlat(x, y) for x, y in ((0, 0), (100, 0), (100, 100), (0, 100), (0, 0))]
    hole = [_lonlat(x, y) for x, y in ((40, 40), (60, 40), (60, 60), (40, 60), (40, 40))]
    f = _write(
        tmp_path,
        [_feature({"type": "Polygon", "coordinates": [shell, hole]}, kind="keep_in", name="lake")],
    )
    hm = hazard_map(load_geojson(f, ORIGIN), 1.0, f)
    assert len(hm.keep_out) == 1 and hm.keep_out[0].contains(Point(50, 50))
    assert hm.keep_in is not None and hm.keep_in.contains(Point(50, 50))  # the shell only


def _plan_with_fence(tmp_path: Path) -> Path:
    ring = [_lonlat(x, y)[::-1] for x, y in ((-20, -20), (60, -20), (60, 60), (-20, 60))]
    f = tmp_path / "harbour.plan"
    f.write_text(
        json.dumps(
            {
                "fileType": "Plan",
                "version": 1,
                "mission": {"items": []},
                "geoFence": {
                    "version": 2,
                    "polygons": [{"inclusion": True, "polygon": ring, "version": 1}],
                    "circles": [
                        {
                            "inclusion": False,
                            "circle": {"center": _lonlat(30, 30)[::-1], "radius": 5.0},
                            "version": 1,
                        }
                    ],
                },
            }
        )
    )
    return f


def test_a_qgc_plan_geofence_is_an_inclusion_polygon_and_an_exclusion_circle(tmp_path):
    f = _plan_with_fence(tmp_path)
    features = load_hazard_file(f, ORIGIN)
    assert all(x.fence for x in features)  # a .plan's geoFence is the vehicle's fence (HIL)
    hm = hazard_map(features, 1.0, f)
    assert hm.keep_in is not None and hm.keep_in.bounds == pytest.approx(
        (-20, -20, 60, 60), abs=1e-3
    )
    (zone,) = hm.keep_out
    assert zone.contains(Point(30, 34.99)) and "circle exclusion" in hm.names[0]


# --- bad input ------------------------------------------------------------------------------

SELF_INTERSECTING = _polygon((0, 0), (10, 10), (10, 0), (0, 10))  # a bow tie


@pytest.mark.parametrize(
    ("case", "features", "key", "reason"),
    [
        (
            "self_intersecting",
            [_feature(SELF_INTERSECTING, name="bow tie")],
            "features[0] (bow tie).geometry.coordinates",
            "Self-intersection",
        ),
        (
            "unknown_geometry",
            [_feature({"type": "GeometryCollection", "geometries": []}, name="odd")],
            "features[0] (odd).geometry.type",
            "'GeometryCollection' is not supported",
        ),
        (
            "line_without_width",
            [_feature({"type": "LineString", "coordinates": [_lonlat(0, 0), _lonlat(1, 1)]})],
            "features[0].properties.width_m",
            "missing",
        ),
        (
            "point_without_radius",
            [_feature({"type": "Point", "coordinates": _lonlat(0, 0)}, name="buoy 3")],
            "features[0] (buoy 3).properties.radius_m",
            "missing",
        ),
        (
            "lat_lon_swapped",
            [_feature({"type": "Point", "coordinates": [63.4, 100.4]}, radius_m=1.0)],
            "features[0].geometry.coordinates",
            "latitude out of range",
        ),
        (
            "ring_not_closed",
            [
                _feature(
                    {
                        "type": "Polygon",
                        "coordinates": [
                            [_lonlat(0, 0), _lonlat(5, 0), _lonlat(5, 5), _lonlat(0, 6)]
                        ],
                    }
                )
            ],
            "features[0].geometry.coordinates[0]",
            "ring not closed",
        ),
        (
            "unknown_kind",
            [_feature(_polygon((0, 0), (1, 0), (1, 1)), kind="avoid")],
            "features[0].properties.kind",
            "must be one of keep_out, keep_in",
        ),
    ],
)
def test_a_wrong_geojson_feature_is_refused_naming_file_feature_and_reason(
    tmp_path, case, features, key, reason
):
    f = _write(tmp_path, features, f"{case}.geojson")
    with pytest.raises(SettingsError) as e:
        load_geojson(f, ORIGIN)
    msg = str(e.value)
    assert msg.startswith(f"{f}: {key}: ") and reason in msg, msg


@pytest.mark.parametrize(
    ("case", "data", "reason"),
    [
        (
            "not_utf8",
            b'{"type": "FeatureCollection", "features": [], "name": "\xff\xfe"}',
            "not UTF-8",
        ),
        ("invalid_json", b'{"type": "FeatureCollection", "features": [', "not valid JSON"),
        ("nested", b"[" * 100_000 + b"]" * 100_000, "not valid JSON"),
        ("not_geojson", b'{"type": "Topology"}', "must be 'FeatureCollection' or 'Feature'"),
    ],
)
def test_a_map_file_that_is_not_geojson_text_is_refused_naming_the_file(
    tmp_path, case, data, reason
):
    f = tmp_path / f"{case}.geojson"
    f.write_bytes(data)
    with pytest.raises(SettingsError) as e:
        load_geojson(f, ORIGIN)
    assert str(e.value).startswith(f"{f}: ") and reason in str(e.value)


def test_an_oversized_map_file_is_refused_before_it_is_read(tmp_path):
    f = tmp_path / "huge.geojson"
    with f.open("wb") as out:
        out.truncate(MAX_MAP_BYTES + 1)  # sparse: nothing to read, only the size to check
    with pytest.raises(SettingsError, match=f"larger than {MAX_MAP_BYTES} bytes"):
        load_geojson(f, ORIGIN)


# --- scenarios ------------------------------------------------------------------------------

SCENARIO = """
name = "t"
duration_s = 60.0
[start]
x = 0.0
y = 0.0
yaw_deg = 0.0
[goal]
x = 40.0
y = 0.0
[world]
clearance_m = 1.0
"""


def test_scenario_hazards_in_enu_and_from_a_map_file_make_one_map(tmp_path):
    _write(tmp_path, [_feature(_polygon((10, 10), (20, 10), (20, 15)), name="pier")], "h.geojson")
    f = tmp_path / "s.toml"
    f.write_text(
        SCENARIO.replace("[world]\n", '[world]\nhazards = "h.geojson"\n')
        + '[[hazards]]\nname = "buoy"\ncircle = [20.0, -6.0]\nradius_m = 1.0\n'
        + '[[hazards]]\nname = "channel"\nline = [[0.0, -20.0], [40.0, -20.0]]\nwidth_m = 2.0\n'
        + '[[hazards]]\nkind = "keep_in"\npolygon = [[-10, -30], [50, -30], [50, 30], [-10, 30]]\n'
    )
    s = load_scenario(f)
    names = [n.split(": ")[1] for n in s.hazards.names]
    assert names == ["pier", "buoy", "channel"] and s.hazards.clearance_m == 1.0
    assert s.hazards.keep_in is not None and s.hazards.keep_in.contains(Point(0, 0))


@pytest.mark.parametrize(
    ("case", "extra", "key", "reason"),
    [
        (
            "start_outside_fence",
            '[[hazards]]\nname = "fence"\nkind = "keep_in"\n'
            "polygon = [[5, -30], [50, -30], [50, 30], [5, 30]]\n",
            "start",
            "outside the inclusion fence",
        ),
        (
            "goal_at_a_pier",
            '[[hazards]]\nname = "pier B"\npolygon = [[38, -3], [42, -3], [42, 3], [38, 3]]\n',
            "goal",
            "waypoint 1 (40, 0) is 0.0 m from",
        ),
        (
            "no_way_round_inside_the_fence",
            '[[hazards]]\nname = "boom"\npolygon = [[18, -40], [22, -40], [22, 40], [18, 40]]\n'
            '[[hazards]]\nname = "fence"\nkind = "keep_in"\n'
            "polygon = [[-10, -30], [50, -30], [50, 30], [-10, 30]]\n",
            "goal",
            "leg 1 (start -> waypoint 1) crosses",
        ),
        (
            "self_intersecting",
            '[[hazards]]\nname = "bow"\npolygon = [[0, 10], [10, 20], [10, 10], [0, 20]]\n',
            "hazards[0].polygon",
            "Self-intersection",
        ),
        (
            "two_shapes",
            "[[hazards]]\ncircle = [5, 5]\nradius_m = 1\nline = [[0, 0], [1, 1]]\n",
            "hazards[0].polygon",
            "exactly one of",
        ),
    ],
)
def test_a_scenario_whose_world_is_wrong_is_refused(tmp_path, case, extra, key, reason):
    f = tmp_path / f"{case}.toml"
    f.write_text(SCENARIO + extra)
    with pytest.raises(SettingsError) as e:
        load_scenario(f)
    msg = str(e.value)
    assert msg.startswith(f"{f}: {key}: ") and reason in msg, msg


def test_the_command_line_exits_2_on_a_bad_map_naming_file_and_feature(tmp_path):
    _write(tmp_path, [_feature(SELF_INTERSECTING, name="bow tie")], "h.geojson")
    f = tmp_path / "s.toml"
    f.write_text(SCENARIO.replace("[world]\n", '[world]\nhazards = "h.geojson"\n'))
    out = tmp_path / "result.json"
    res = subprocess.run(
        [sys.executable, "-m", "seadrone.cli", "simulate", str(f), "--json", str(out)],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert str(tmp_path / "h.geojson") in res.stderr and "bow tie" in res.stderr
    assert not out.exists()


WORLD = Path(__file__).resolve().parents[2] / "scenarios" / "world"


@pytest.mark.parametrize("path", sorted(WORLD.glob("*.toml")), ids=lambda p: p.stem)
def test_every_world_scenario_loads_with_its_map_and_a_clear_route(path):
    s = load_scenario(path)
    assert s.hazards.keep_out and s.hazard_features
    # Every charted feature is named after its file (GeoJSON) or its [[hazards]] table.
    assert all(": " in n for n in s.hazards.names)


def test_the_harbour_route_through_pier_a_is_rerouted_round_its_head_at_load():
    s = load_scenario(WORLD / "harbour_reroute.toml")
    *detour, goal = s.waypoints
    assert (goal.x_m, goal.y_m) == (-10.0, 50.0) and detour
    assert all(w.x_m > 5.0 for w in detour)  # east of the pier head (x = 5)
    assert hazard_conflict(s.route, s.hazards, s.profile.hull_radius_m) is None
