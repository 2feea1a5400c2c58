"""A crossing vessel without AIS and a buoy channel without AIS or chart, seen only by the
perception computer, flown by the real runtime in lockstep (issue 15 items 4 and 5): the
stub's sensor model sends OBSTACLE_DISTANCE_3D from its own component, with missed
detections and 1 false alarm a minute; the runtime confirms the vessel and gives way to it,
and follows the channel keeping each mark while it is out of view, as ``simulate`` does
(tests/runtime/test_perception_scenarios.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from seadrone.runtime.evaluation.hil import HilOptions
from seadrone.runtime.evaluation.lockstep import run_lockstep
from seadrone.runtime.evaluation.scenario import load_scenario

pytestmark = pytest.mark.hil

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios" / "perception"


@pytest.mark.parametrize(
    ("stem", "message"),
    [
        ("crossing_no_ais", "obstacle_distance_3d"),
        # The same crossing, the sensor reporting as a lidar does: one OBSTACLE_DISTANCE of
        # 5 deg sectors per scan, clustered into objects by the runtime's decoder.
        ("crossing_no_ais_scan", "obstacle_distance"),
    ],
)
def test_a_crossing_vessel_without_ais_is_avoided_in_lockstep_hil(stem, message):
    sc = load_scenario(SCENARIOS / f"{stem}.toml")
    assert sc.perception is not None and sc.perception.message == message
    run = run_lockstep(sc, HilOptions(solver_backend="rti", seed=0))
    r = run.result
    assert r["reached"] and r["collisions"] == 0, r
    assert r["min_separation_m"] >= sc.min_separation_m
    (ob,) = r["obstacles"]
    assert ob["encounter"] == "crossing_give_way" and ob["colreg"]["violations"] == 0
    p = run.summary["perception"]
    # the stub's detections came over the link from the perception component, all placed
    assert p["messages"] > 0 and p["refused"] == 0
    # the vessel was confirmed and tracked (no AIS track to join)
    assert p["confirmed"] >= 1 and p["associated"] > 50 and p["associated_ais"] == 0


@pytest.mark.full  # make test follows the channel in simulate (test_perception_scenarios.py)
def test_a_buoy_channel_seen_only_by_perception_is_followed_in_lockstep_hil():
    # The runtime knows the sensor's coverage from its config (the harness writes the stub's
    # 120 deg x 80 m into [perception]) and keeps each mark while it is out of view.
    sc = load_scenario(SCENARIOS / "buoy_channel_no_ais.toml")
    run = run_lockstep(sc, HilOptions(solver_backend="rti", seed=0))
    r = run.result
    assert r["reached"] and r["collisions"] == 0, r
    assert r["min_separation_m"] >= sc.min_separation_m
    assert all(ob["encounter"] == "none" for ob in r["obstacles"])
    p = run.summary["perception"]
    assert p["refused"] == 0 and p["confirmed"] == 10 and p["expired"] == 0
    assert p["kept_out_of_view"] == 10
