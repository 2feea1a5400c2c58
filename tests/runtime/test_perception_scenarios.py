"""The perception scenarios in ``simulate`` (issue 15 items 4 and 5): false alarms at 1 per
minute leave the mission as it is without perception, a crossing vessel without AIS is
seen, confirmed and given way to, and a buoy channel without AIS or chart is followed."""

from __future__ import annotations

from pathlib import Path

import pytest

from seadrone.firmware_bridge.vessel.settings import SettingsError
from seadrone.runtime.evaluation.results import TrafficFreeTimes
from seadrone.runtime.evaluation.scenario import load_scenario
from seadrone.runtime.evaluation.simulate import simulate, traffic_free_times

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios" / "perception"


@pytest.fixture(scope="module")
def twins() -> TrafficFreeTimes:
    """Both scenarios fly the same route: one traffic-free (and sensor-free) twin."""
    return traffic_free_times()


def test_one_false_alarm_a_minute_does_not_stop_or_move_the_mission(twins):
    sc = load_scenario(SCENARIOS / "false_alarms.toml")
    assert sc.perception is not None and sc.perception.false_alarm_per_min == 1.0
    r = simulate(sc, backend="sqp", traffic_free=twins).result
    p = r["perception"]
    assert p["false_alarms"] >= 2  # they happened (seeded) ...
    assert p["confirmed"] == 0  # ... and none became an obstacle
    # the twin is the same route without the sensor: not one second lost
    assert r["reached"] and r["time_lost_s"] == 0.0


def test_a_crossing_vessel_without_ais_is_confirmed_and_given_way_to(twins):
    sc = load_scenario(SCENARIOS / "crossing_no_ais.toml")
    assert not sc.obstacles[0].ais
    r = simulate(sc, backend="sqp", traffic_free=twins).result
    assert r["reached"] and r["collisions"] == 0, r
    assert r["min_separation_m"] >= sc.min_separation_m
    p = r["perception"]
    # confirmed again each time it comes back into view after the give-way turn
    assert p["confirmed"] >= 1 and p["false_alarms"] >= 1
    (ob,) = r["obstacles"]
    assert ob["encounter"] == "crossing_give_way" and ob["colreg"]["violations"] == 0


def test_a_buoy_channel_seen_only_by_perception_is_followed_on_its_centre_line(twins):
    # Ten 0.6 m marks without AIS and no chart (issue 15 item 5): each is a stationary track,
    # kept while it is abeam or astern (out of the 120 deg field of view), none a vessel to
    # give way to. The boat runs the centre line as with the charted marks
    # (scenarios/world/buoy_channel.toml: 91.0 s, 6.1 m from starboard buoy 4).
    sc = load_scenario(SCENARIOS / "buoy_channel_no_ais.toml")
    assert sc.perception is not None and sc.perception.p_detect < 1.0
    assert len(sc.obstacles) == 10 and not any(o.ais for o in sc.obstacles)
    assert sc.hazards.empty  # no chart: only the sensor sees them
    r = simulate(sc, backend="sqp", traffic_free=twins).result
    assert r["reached"] and r["collisions"] == 0, r
    assert r["min_separation_m"] >= sc.min_separation_m
    assert r["max_cross_track_m"] < 1.0 and r["time_lost_s"] < 2.0  # not pushed off the line
    p = r["perception"]
    assert p["confirmed"] == 10 and p["expired"] == 0  # one track per mark, none lost abeam
    assert p["kept_out_of_view"] == 10 and p["false_alarms"] >= 1
    assert all(ob["encounter"] == "none" for ob in r["obstacles"])


@pytest.mark.parametrize(
    ("edit", "key", "reason"),
    [
        ("", "perception", "ais = false is seen by nothing else"),
        ("[perception]\np_detect = 1.5\n", "perception.p_detect", "must be <= 1"),
        ("[perception]\nfov_deg = 0.0\n", "perception.fov_deg", "must be > 0"),
        ("[perception]\nrange = 80.0\n", "perception.range", "unknown key"),
        (
            '[perception]\nmessage = "lidar"\n',
            "perception.message",
            "must be one of obstacle_distance_3d, obstacle_distance",
        ),
        ("[perception]\nsector_deg = 2.0\n", "perception.sector_deg", "must be >= 5"),
    ],
)
def test_a_bad_perception_contract_is_refused_naming_file_and_key(tmp_path, edit, key, reason):
    text = (SCENARIOS / "crossing_no_ais.toml").read_text()
    text = text[: text.index("[perception]")] + edit + "[safety]\nmin_separation_m = 5.0\n"
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SettingsError) as e:
        load_scenario(path)
    assert str(path) in str(e.value) and key in str(e.value) and reason in str(e.value)
