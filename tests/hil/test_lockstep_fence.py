"""The vehicle's fence on the boat, end to end in lockstep: the runtime (FenceFeed,
ControlLoop) downloads the fence a ground station (a second real ``Link``, system 250)
uploaded to the stub; with ``[world] fence_required = true`` only neutral goes out until there
is one (NeutralReason.NO_FENCE), then control engages with the fence in the hazard map; a
fence whose exclusion zone lies on the route: the route goes round it; on the goal: the route
is refused (ROUTE_THROUGH_HAZARD); a breach
the runtime was not told about takes the stub out of MANUAL as Rover would. Simulated time."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from seadrone.firmware_bridge.mavlink.ardupilot import RoverMode
from seadrone.firmware_bridge.mavlink.fence import (
    Fence,
    FenceCircle,
    FencePolygon,
    fence_client,
    fence_from_items,
    fence_items,
)
from seadrone.firmware_bridge.mavlink.link import Link, LinkSettings
from seadrone.firmware_bridge.mavlink.transport import MemoryTransport
from seadrone.firmware_bridge.sitl.params import RECOMMENDED_BOAT_PARAMS
from seadrone.firmware_bridge.sitl.stub import SitlStub, StubSettings
from seadrone.firmware_bridge.vessel.frames import enu_to_geodetic
from seadrone.runtime.evaluation.hil import (
    recommended_stub_settings,
    runtime_config_for_scenario,
    world_from_scenario,
)
from seadrone.runtime.evaluation.lockstep import (
    DEFAULT_ORIGIN,
    LockstepRig,
    rig_for_scenario,
    socket_pair,
)
from seadrone.runtime.evaluation.scenario import load_scenario
from seadrone.runtime.service.config import parse_runtime_config

pytestmark = pytest.mark.hil

GCS_SYSTEM = 250
SCENARIO = """
name = "fence"
vessel = "wamv"
duration_s = 120.0
[start]
x = 0.0
y = 0.0
yaw_deg = 90.0
[goal]
x = 0.0
y = 30.0
"""


def _geo(x_m: float, y_m: float) -> tuple[float, float]:
    lat, lon, _ = enu_to_geodetic(x_m, y_m, 0.0, DEFAULT_ORIGIN)
    return round(lat, 7), round(lon, 7)


INCLUSION = FencePolygon(
    tuple(_geo(x, y) for x, y in ((-40, -40), (40, -40), (40, 80), (-40, 80))), True
)
FENCE_CLEAR = Fence(polygons=(INCLUSION,), circles=(FenceCircle(*_geo(20, 15), 4.0, False),))
FENCE_ON_ROUTE = Fence(polygons=(INCLUSION,), circles=(FenceCircle(*_geo(0, 15), 4.0, False),))
FENCE_ON_GOAL = Fence(polygons=(INCLUSION,), circles=(FenceCircle(*_geo(0, 30), 4.0, False),))


class FenceRig:
    def __init__(self, rig: LockstepRig, gcs: Link) -> None:
        self.rig, self.gcs = rig, gcs

    def upload(self, fence: Fence) -> None:
        done: list[BaseException | None] = []

        def work() -> None:
            try:
                fence_client(self.gcs).upload(fence_items(fence))
                done.append(None)
            except BaseException as e:  # handed to the test below
                done.append(e)

        self.rig.spawn(work, "gcs-fence-upload")
        assert self.rig.run_until(lambda: bool(done), 30.0), "upload did not finish"
        if done[0] is not None:
            raise done[0]

    def neutral_reasons(self) -> list[str]:
        return [e["reason"] for e in self.rig.events("neutral")]

    def events(self, name: str) -> list[dict[str, Any]]:
        return self.rig.events(name)


@pytest.fixture
def fence_rig(tmp_path) -> Iterator[FenceRig]:
    path = tmp_path / "fence.toml"
    path.write_text(SCENARIO)
    gcs_end, stub_end, close = socket_pair()
    rig = rig_for_scenario(
        load_scenario(path),
        seed=5,
        config_overrides={"world": {"fence_required": True, "fence_poll_period_s": 2.0}},
        log_level=logging.DEBUG,
        extra_stub_transports=[stub_end],
    )
    gcs = Link(
        LinkSettings("gcs", source_system=GCS_SYSTEM, source_component=190),
        gcs_end,
        rig.clock,
        io_thread=False,
    )
    rig.links.append(gcs)
    rig.start()
    gcs.open()
    try:
        yield FenceRig(rig, gcs)
    finally:
        rig.stop()
        close()


def test_a_required_fence_keeps_thrust_neutral_until_the_vehicle_has_one(fence_rig):
    f = fence_rig
    f.rig.run_for(6.0)
    assert "no_fence" in f.neutral_reasons()
    assert f.rig.loop.stats.engaged_steps == 0  # not one step of control without the fence
    f.upload(FENCE_CLEAR)
    assert f.rig.run_until(lambda: f.rig.loop.stats.engaged_steps > 20, 20.0)
    hazards = f.rig.loop.hazards
    assert hazards.keep_in is not None and len(hazards.keep_out) == 1
    assert [e for e in f.events("fence") if e.get("version") == 2]  # the change was seen


def test_a_fence_that_puts_an_exclusion_zone_on_the_route_is_rerouted_round(fence_rig):
    f = fence_rig
    f.upload(FENCE_ON_ROUTE)
    assert f.rig.run_until(lambda: f.rig.loop.stats.engaged_steps > 50, 30.0)
    assert "route_through_hazard" not in f.neutral_reasons()
    rerouted = [e for e in f.events("hazards") if "rerouted" in e["msg"]]
    assert len(rerouted) == 1, f.events("hazards")
    route = f.rig.loop.route
    assert route is not None and len(route.waypoints) > 1  # a way round, then the goal
    assert (route.waypoints[-1].x_m, route.waypoints[-1].y_m) == (0.0, 30.0)
    assert all(abs(w.x_m) > 4.0 for w in route.waypoints[:-1])  # beside the zone, not in it


def test_a_fence_that_puts_an_exclusion_zone_on_the_goal_stops_the_route(fence_rig):
    f = fence_rig
    f.upload(FENCE_ON_GOAL)
    f.rig.run_for(8.0)
    assert "route_through_hazard" in f.neutral_reasons()
    assert f.rig.loop.stats.engaged_steps == 0
    detail = [e["detail"] for e in f.events("neutral") if e["reason"] == "route_through_hazard"]
    assert "vehicle fence: circle exclusion item" in detail[0], detail


def test_a_scenarios_fence_is_the_simulated_vehicles_fence_enabled():
    harbour = Path(__file__).resolve().parents[2] / "scenarios" / "world" / "harbour.toml"
    world = world_from_scenario(load_scenario(harbour), DEFAULT_ORIGIN)
    assert world.fence is not None
    kinds = sorted(p.inclusion for p in world.fence.polygons)
    assert kinds == [False, True]  # the swimming area inside the fence
    stub = SitlStub(world, MemoryTransport(), recommended_stub_settings())
    assert stub.fence.present and stub.param("FENCE_ENABLE") == 1.0
    stored = fence_from_items(stub.on_item_types()[1])
    assert [len(p.vertices) for p in stored.polygons] == [4, 4]
    # The charts (the scenario's map file) are the runtime's [world] map.
    sc = load_scenario(harbour)
    config = parse_runtime_config(runtime_config_for_scenario(sc, "x", 115200, "wamv"), harbour)
    charted = [f.name.split(": ")[1] for f in config.world.static_features(DEFAULT_ORIGIN)]
    assert charted == [
        "west shore",
        "pier A",
        "pier B",
        "moored boat at pier A",
        "moored boat at pier B",
    ]


def test_a_breach_in_hil_takes_the_boat_out_of_manual_as_on_the_water(tmp_path):
    """The runtime told not to use the fence drives out of it; the stub (Rover's fence
    check) switches to RTL, and the runtime sees what it would see on the water: not in
    MANUAL any more (WRONG_MODE), neutral from then on."""
    path = tmp_path / "fence.toml"
    path.write_text(SCENARIO)
    gcs_end, stub_end, close = socket_pair()
    rig = rig_for_scenario(
        load_scenario(path),
        seed=5,
        config_overrides={"world": {"use_vehicle_fence": False}},
        log_level=logging.DEBUG,
        extra_stub_transports=[stub_end],
        stub_settings=StubSettings(params={**RECOMMENDED_BOAT_PARAMS, "FENCE_ENABLE": 1}),
    )
    gcs = Link(
        LinkSettings("gcs", source_system=GCS_SYSTEM, source_component=190),
        gcs_end,
        rig.clock,
        io_thread=False,
    )
    rig.links.append(gcs)
    rig.start()
    gcs.open()
    try:
        f = FenceRig(rig, gcs)
        tight = FencePolygon(
            tuple(_geo(x, y) for x, y in ((-10, -10), (10, -10), (10, 12), (-10, 12))), True
        )
        f.upload(Fence(polygons=(tight,)))
        assert rig.run_until(lambda: rig.stub.mode != RoverMode.MANUAL, 60.0), "no breach"
        rig.run_for(1.0)
        assert rig.stub.mode == RoverMode.RTL  # FENCE_ACTION 1, Rover's default
        assert rig.stub.fence.breach_count == 1
        y = float(rig.stub.plant.state[1])
        assert 12.0 <= y < 13.5  # at the fence line, and stopping
        assert "wrong_mode" in f.neutral_reasons()
    finally:
        rig.stop()
        close()
