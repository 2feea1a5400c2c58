"""What the loop reads besides the own ship's state, each kept off the loop's thread or
cheap enough for it: the vehicle's mission, AIS traffic as tracks, the water current."""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from seadrone.firmware_bridge.mavlink.link import Link
from seadrone.firmware_bridge.mavlink.mission import (
    MISSION_TYPE_MISSION,
    MissionClient,
    MissionItem,
    MissionSettings,
)
from seadrone.firmware_bridge.mavlink.perception import PerceptionInput, PoseSource
from seadrone.firmware_bridge.mavlink.telemetry import StaleTelemetry, Telemetry, VesselState
from seadrone.firmware_bridge.vessel.profile import VesselProfile
from seadrone.runtime.control.controller import Vessel
from seadrone.runtime.control.estimator import CurrentEstimator, EstimatorConfig, NavMeasurement
from seadrone.runtime.control.fusion import DetectionFusion, FusionConfig, PointDetection
from seadrone.runtime.control.tracks import EnuObservation, Tracker, TrackerConfig
from seadrone.runtime.service.config import CurrentConfig, RuntimeConfig
from seadrone.runtime.service.list_feed import ListFeed
from seadrone.runtime.service.log import emit

# --- missions from the vehicle ----------------------------------------------------------------


class MissionFeed(ListFeed[tuple[MissionItem, ...]]):
    """Keeps the vehicle's mission (runtime/service/list_feed.py).

    ``snapshot()`` -> ``(version, items)``: version 0 and no items until the first download,
    then +1 for every download whose items differ from the previous one.
    """

    event = "mission"
    noun = "mission"
    mission_type = MISSION_TYPE_MISSION

    def __init__(self, link: Link, config: RuntimeConfig) -> None:
        m = config.mission
        super().__init__(link, m.poll_period_s)
        self.client = MissionClient(link, MissionSettings(m.item_timeout_s, m.retries))

    def snapshot(self) -> tuple[int, tuple[MissionItem, ...]]:
        version, items = self._snapshot()
        return version, items or ()

    def _download(self) -> tuple[tuple[MissionItem, ...], tuple[MissionItem, ...]]:
        items = tuple(self.client.download())
        return items, items

    def _describe(self, version: int, value: tuple[MissionItem, ...]) -> str:
        return f"vehicle mission v{version}: {len(value)} items"


# --- obstacles -------------------------------------------------------------------------


#: No AIS_VESSEL this long after the first traffic request is worth a log line: Rover sends
#: one only with AIS_TYPE set and an AIS receiver that hears something; an unchanged vessel
#: is re-sent every 30 s.
AIS_SILENCE_S = 60.0


class Traffic:
    """AIS contacts (``Telemetry.traffic``) → :class:`Tracker` → controller :class:`Vessel`s.

    Each contact is dated by its report (``tslc``); a track's radius handed to the planner is
    :attr:`~seadrone.runtime.control.tracks.Track.clearance_radius_m` (the hull plus the
    uncertainty grown since that report). When no AIS_VESSEL has come ``AIS_SILENCE_S``
    after the first call it says so once in the log (``ais`` event): the vehicle has no AIS
    configured (AIS_TYPE 0), no receiver, or nothing in range.

    With a ``perception`` input the detections of the perception computer are folded in
    after the AIS reports (``runtime/control/fusion.py``; docs/perception.md): a vessel seen
    by both stays its AIS track, an object only perception sees is a track once confirmed."""

    def __init__(
        self,
        telemetry: Telemetry,
        max_age_s: float,
        perception: PerceptionInput | None = None,
        fusion: FusionConfig | None = None,
    ) -> None:
        self.telemetry = telemetry
        self.max_age_s = max_age_s
        self.tracker = Tracker(TrackerConfig(max_age_s=max_age_s))
        self.perception = perception
        self.fusion = DetectionFusion(self.tracker, fusion)
        self._ingested_s: dict[int, float] = {}
        self._first_s: float | None = None
        self._said_silent = False
        self._said_heard = False

    def _say_ais_state(self, now_s: float) -> None:
        if self._first_s is None:
            self._first_s = now_s
        heard = self.telemetry.ais_messages > 0
        if heard and not self._said_heard:
            self._said_heard = True
            emit(logging.INFO, "ais", "AIS traffic: first AIS_VESSEL received", ok=True)
        elif not heard and not self._said_silent and now_s - self._first_s >= AIS_SILENCE_S:
            self._said_silent = True
            emit(
                logging.WARNING,
                "ais",
                f"no AIS_VESSEL in {AIS_SILENCE_S:g} s: the vehicle has no AIS configured "
                "(AIS_TYPE 0), no AIS receiver, or nothing in range; the COLREG layer sees no "
                "traffic",
                ok=False,
            )

    def vessels(
        self,
        now_s: float,
        own_xy: tuple[float, float],
        slots: int,
        own_yaw_rad: float | None = None,
    ) -> list[Vessel]:
        """The nearest ``slots`` vessels; ``own_yaw_rad`` (with ``own_xy``) says where the
        perception sensor looks, which a stationary track's expiry needs (fusion.py).
        Bounded work per step, whatever arrives (issue 13):
        the telemetry holds at most ``2 x TelemetrySettings.max_ais_contacts`` contacts, the
        tracker is pruned to its nearest ``TrackerConfig.max_tracks`` within ``max_range_m``
        every step, and only reports not yet folded in are ingested."""
        if not self._said_heard:
            self._say_ais_state(now_s)
        ingested: dict[int, float] = {}
        for c in self.telemetry.traffic(now_s, self.max_age_s):
            seen_s = self._ingested_s.get(c.mmsi, -math.inf)
            ingested[c.mmsi] = max(seen_s, c.received_s)
            if seen_s >= c.received_s:
                continue  # the same report again: fold each one in once
            vx, vy = c.speed_m_s * math.cos(c.yaw_rad), c.speed_m_s * math.sin(c.yaw_rad)
            # The hull's circle, placed from the antenna offsets (AisContact).
            cx, cy = c.centre_xy_m
            self.tracker.ingest(
                EnuObservation(c.mmsi, c.received_s, cx, cy, vx, vy, c.radius_m, "ais")
            )
        # Only contacts still held by the telemetry are remembered (bounded like them).
        self._ingested_s = ingested
        if self.perception is not None:
            self.fusion.fold(
                [
                    PointDetection(d.time_s, d.x_m, d.y_m, d.radius_m, d.sigma_m)
                    for d in self.perception.take()
                ]
            )
            pose = None if own_yaw_rad is None else (own_xy[0], own_xy[1], own_yaw_rad)
            self.fusion.expire(now_s, pose)
        self.tracker.prune(now_s, own_xy)
        tracks = self.tracker.tracks(now_s, own_xy, order="distance")[:slots]
        return self.fusion.planner_vessels(tracks)


def telemetry_pose(telemetry: Telemetry) -> PoseSource:
    """The own ship's ENU pose from the telemetry, None while it is stale: what places a
    detection (the perception input's pose source)."""

    def pose(now_s: float) -> tuple[float, float, float] | None:
        try:
            s = telemetry.state(now_s)
        except StaleTelemetry:
            return None
        return s.x_m, s.y_m, s.yaw_rad

    return pose


def perception_summary(traffic: Traffic) -> dict[str, Any]:
    """What the perception input and the fusion did (the loop's summary)."""
    p, f = traffic.perception, traffic.fusion.stats
    return {
        "messages": 0 if p is None else p.messages,
        "refused": 0 if p is None else p.refused,
        "associated": f.associated,
        "associated_ais": f.associated_ais,
        "confirmed": f.confirmed,
        "rejected": f.rejected,
        "expired": f.expired,
        "merged": f.merged,
        "kept_out_of_view": f.kept_out_of_view,
    }


class CurrentFeed:
    """The water current for the MPC (``[current]``): the on-line estimate once it is valid,
    the configured prior before that or without estimation.

    The estimator takes each position fix once, with the thrust that was on the wire since
    the previous one (zero while neutral), as ``runtime/estimator.py`` asks."""

    def __init__(self, config: CurrentConfig, profile: VesselProfile) -> None:
        self.prior_enu_m_s = np.asarray(config.prior_enu_m_s, dtype=float)
        self.estimator = (
            CurrentEstimator(profile, EstimatorConfig(initial_current_m_s=config.prior_enu_m_s))
            if config.estimate
            else None
        )
        self.valid = False
        self._fix_s = -math.inf
        self._thrust_n = np.zeros(2)

    def applied(self, thrust_n: Sequence[float] | np.ndarray) -> None:
        self._thrust_n = np.asarray(thrust_n, dtype=float).copy()

    def update(
        self,
        state: VesselState,
        xy_m: tuple[float, float] | None,
        ground_enu_m_s: np.ndarray,
        fix_s: float,
    ) -> np.ndarray:
        """The current for this step; ``xy_m`` None: no plausible fix (the plausibility gate
        rejected it), so nothing is folded in and the estimate stays as it is."""
        if self.estimator is None:
            return self.prior_enu_m_s
        if xy_m is not None and fix_s > self._fix_s:
            self._fix_s = fix_s
            m = NavMeasurement(
                fix_s,
                xy_m[0],
                xy_m[1],
                state.yaw_rad,
                state.r_rad_s,
                float(ground_enu_m_s[0]),
                float(ground_enu_m_s[1]),
            )
            est = self.estimator.update(m, self._thrust_n)
            if est.valid != self.valid:
                emit(
                    logging.INFO,
                    "current",
                    "current estimate valid" if est.valid else "current estimate not valid",
                    current_enu_m_s=[round(c, 3) for c in est.current_enu_m_s],
                    sigma_m_s=round(est.current_sigma_m_s, 4),
                )
            self.valid = est.valid
        last = self.estimator.estimate
        if self.valid and last is not None:
            return np.asarray(last.current_enu_m_s, dtype=float)
        return self.prior_enu_m_s

    def summary(self) -> dict[str, Any]:
        est = self.estimator.estimate if self.estimator is not None else None
        return {
            "estimated": self.estimator is not None,
            "valid": self.valid,
            "enu_m_s": (
                [round(c, 4) for c in est.current_enu_m_s]
                if est is not None and self.valid
                else [round(float(c), 4) for c in self.prior_enu_m_s]
            ),
        }
