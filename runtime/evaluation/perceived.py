"""The traffic ``simulate`` gives the controller when a scenario has a perception model or a
vessel without AIS (issue 15 item 4): the same sensor model as the SITL stub
(``firmware_bridge/sitl/perception.py``, seeded), its messages decoded by the bridge's own
decoder (``firmware_bridge/mavlink/perception.py``) and fused with the AIS vessels by the
runtime's :class:`~seadrone.runtime.control.fusion.DetectionFusion`, so ``simulate`` and HIL
see the same objects through the same code. AIS vessels are reported exactly every step (as
``simulate`` always gave them); a vessel with ``ais = false`` is seen only by perception.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from seadrone.firmware_bridge.mavlink.perception import PerceptionInput, PerceptionSettings
from seadrone.firmware_bridge.sitl.perception import (
    PerceptionModel,
    PerceptionSensor,
    SeenObject,
    scan_messages,
)
from seadrone.runtime.control.controller import Vessel
from seadrone.runtime.control.fusion import DetectionFusion, FusionConfig, PointDetection
from seadrone.runtime.control.tracks import EnuObservation, Tracker
from seadrone.runtime.evaluation.scenario import Scenario


def needs_perception(scenario: Scenario) -> bool:
    """Whether the scenario's traffic goes through sensors rather than exactly to the MPC."""
    return scenario.perception is not None or any(not o.ais for o in scenario.obstacles)


def settings_for(model: PerceptionModel | None) -> PerceptionSettings:
    """The bridge's defaults with the sensor's own noise, as the boat's ``[perception]
    position_sigma_m`` would declare it (a noiseless model keeps the default)."""
    if model is None or model.position_sigma_m <= 0.0:
        return PerceptionSettings()
    return PerceptionSettings(position_sigma_m=model.position_sigma_m)


def fusion_config_for(model: PerceptionModel | None) -> FusionConfig:
    """The fusion's defaults with the sensor's coverage (field of view, range) of ``model``."""
    if model is None:
        return FusionConfig()
    return FusionConfig(sensor_fov_deg=model.fov_deg, sensor_range_m=model.range_m)


class PerceivedTraffic:
    """``vessels(t_s, state)``: the tracks the controller gets at ``t_s`` (own ship's truth
    ``state``: the sensor is on the boat)."""

    def __init__(
        self, scenario: Scenario, seed: int = 0, settings: PerceptionSettings | None = None
    ) -> None:
        self.scenario = scenario
        model = scenario.perception
        self.sensor = PerceptionSensor(model, seed) if model is not None else None
        self._pose: tuple[float, float, float] | None = None
        self.input = PerceptionInput(lambda _t: self._pose, settings or settings_for(model))
        self.tracker = Tracker()
        # The runtime knows its sensor's coverage from its config; here from the model (HIL
        # writes the same into the runtime's [perception]: evaluation/hil.py).
        self.fusion = DetectionFusion(self.tracker, fusion_config_for(model))

    def vessels(self, t_s: float, state: Sequence[float] | np.ndarray) -> list[Vessel]:
        own_xy = (float(state[0]), float(state[1]))
        for i, o in enumerate(self.scenario.obstacles):
            if o.ais:
                x, y = o.position_at(t_s)
                vx, vy = o.velocity_at(t_s)
                self.tracker.ingest(EnuObservation(i, t_s, x, y, vx, vy, o.radius_m, "ais"))
        if self.sensor is not None and self.sensor.due(t_s):
            seen = [SeenObject(*o.position_at(t_s), o.radius_m) for o in self.scenario.obstacles]
            sensed = self.sensor.scan(t_s, own_xy, float(state[2]), seen)
            self._pose = (own_xy[0], own_xy[1], float(state[2]))
            for msg in scan_messages(sensed, int(t_s * 1000.0), self.sensor.model):
                self.input.update(msg, t_s)
            self.fusion.fold(
                [
                    PointDetection(d.time_s, d.x_m, d.y_m, d.radius_m, d.sigma_m)
                    for d in self.input.take()
                ]
            )
        self.fusion.expire(t_s, (own_xy[0], own_xy[1], float(state[2])))
        self.tracker.prune(t_s, own_xy)
        return self.fusion.planner_vessels(self.tracker.tracks(t_s, own_xy, order="distance"))

    def summary(self) -> dict[str, int]:
        """What the sensor made and the fusion did (the result JSON's ``perception``)."""
        f = self.fusion.stats
        return {
            "scans": 0 if self.sensor is None else self.sensor.scans,
            "false_alarms": 0 if self.sensor is None else self.sensor.false_alarms,
            "associated": f.associated,
            "associated_ais": f.associated_ais,
            "confirmed": f.confirmed,
            "rejected": f.rejected,
            "expired": f.expired,
            "merged": f.merged,
            "kept_out_of_view": f.kept_out_of_view,
        }
