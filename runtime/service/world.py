"""The boat's static world: map files and the vehicle's fence -> one :class:`HazardMap`.

- :func:`load_hazard_file`: a GeoJSON file (runtime/control/hazard_files.py) or a
  QGroundControl ``.plan``'s ``geoFence`` (firmware_bridge/mavlink/fence.py);
- :func:`fence_features`: a :class:`~seadrone.firmware_bridge.mavlink.fence.Fence` (downloaded
  or from a ``.plan``) in ENU;
- :class:`FenceFeed`: keeps the vehicle's fence, downloaded in its own thread.

Re-download as for the mission (runtime/service/list_feed.py): MISSION_CURRENT carries no
fence id in ArduPilot and FENCE_STATUS says only whether the boat is in breach, so the feed
polls (a harbour fence is tens of items: a few hundred bytes) and looks at once after a ground
station's fence upload. A download that fails (no answer, or DENIED while someone is
uploading) keeps the fence held before.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Protocol

from seadrone.firmware_bridge.mavlink.fence import (
    MISSION_TYPE_FENCE,
    Fence,
    FenceError,
    fence_client,
    fence_from_items,
    load_plan_fence,
)
from seadrone.firmware_bridge.mavlink.link import Link
from seadrone.firmware_bridge.mavlink.mission import MissionItem
from seadrone.firmware_bridge.vessel.frames import GeodeticOrigin
from seadrone.runtime.control.hazard_files import (
    HazardFeature,
    geodetic_circle_feature,
    geodetic_polygon_feature,
    load_geojson,
)
from seadrone.runtime.service.list_feed import ListFeed


class WorldSettings(Protocol):
    """What the feed reads of the runtime config's ``[world]`` (config.WorldConfig)."""

    @property
    def use_vehicle_fence(self) -> bool: ...
    @property
    def fence_poll_period_s(self) -> float: ...


#: How often the vehicle's fence is read again when nothing says it changed.
FENCE_POLL_PERIOD_S = 10.0


def fence_features(fence: Fence, origin: GeodeticOrigin, source: str) -> list[HazardFeature]:
    """A fence in ENU about ``origin``; ``source`` names it in messages (``vehicle fence``,
    a file). Every feature is marked ``fence`` (HIL puts a ``.plan``'s on the stub)."""
    out: list[HazardFeature] = []
    for poly in fence.polygons:
        kind = "inclusion" if poly.inclusion else "exclusion"
        name = f"polygon {kind} from item {poly.first_seq}"
        out += geodetic_polygon_feature(name, poly.vertices, poly.inclusion, origin, source)
    for c in fence.circles:
        kind = "inclusion" if c.inclusion else "exclusion"
        out.append(
            geodetic_circle_feature(
                f"circle {kind} item {c.seq}",
                c.latitude_deg,
                c.longitude_deg,
                c.radius_m,
                c.inclusion,
                origin,
                source,
            )
        )
    return [replace(f, fence=True) for f in out]


def load_hazard_file(path: str | Path, origin: GeodeticOrigin) -> list[HazardFeature]:
    """A map file by its suffix: ``.plan`` (the geoFence), else GeoJSON."""
    p = Path(path)
    if p.suffix == ".plan":
        return fence_features(load_plan_fence(p), origin, str(p))
    return load_geojson(p, origin)


class FenceFeed(ListFeed[Fence]):
    """Keeps the vehicle's fence (runtime/service/list_feed.py).

    ``snapshot()`` -> ``(version, fence)``: version 0 and None until the first good download,
    then +1 for every download that differs from the previous one. ``error`` is why the
    last download failed (None after a good one)."""

    event = "fence"
    noun = "vehicle fence"
    mission_type = MISSION_TYPE_FENCE
    parse_errors = (FenceError,)

    def __init__(
        self,
        link: Link,
        poll_period_s: float = FENCE_POLL_PERIOD_S,
        item_timeout_s: float = 1.0,
        retries: int = 3,
    ) -> None:
        super().__init__(link, poll_period_s)
        self.client = fence_client(link, item_timeout_s, retries)

    @staticmethod
    def for_config(link: Link, world: WorldSettings) -> FenceFeed | None:
        """The feed a ``[world]`` asks for (None: the vehicle's fence is not used)."""
        if not world.use_vehicle_fence:
            return None
        return FenceFeed(link, world.fence_poll_period_s)

    def snapshot(self) -> tuple[int, Fence | None]:
        return self._snapshot()

    def _download(self) -> tuple[tuple[MissionItem, ...], Fence]:
        items = tuple(self.client.download())
        return items, fence_from_items(items)

    def _describe(self, version: int, value: Fence) -> str:
        return (
            f"vehicle fence v{version}: {len(value.polygons)} polygons, "
            f"{len(value.circles)} circles"
        )


__all__ = ["FENCE_POLL_PERIOD_S", "FenceFeed", "fence_features", "load_hazard_file"]
