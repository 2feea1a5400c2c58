"""A perception computer's view of the scenario's world: the sensor model behind the
detections the SITL stub sends and ``simulate`` folds in (issue 15 item 4).

One model, seeded, for both, so that ``simulate`` and HIL meet the same sensor: a sector
ahead of the bow (``fov_deg`` wide, ``range_m`` deep, measured to the object's hull), scanned
at ``rate_hz``; each object inside it is detected with probability ``p_detect`` at its
position plus Gaussian noise (``position_sigma_m`` per axis, body frame); false alarms arrive
as a Poisson process at ``false_alarm_per_min``, each at a uniformly random point of the
sector, each with its own sensor id (a one-off, as a spurious track of a camera tracker is).

Frames: the model measures in the boat's body frame, FRD (x forward, y to starboard), as a
bow-mounted sensor does and as ``OBSTACLE_DISTANCE_3D`` with ``MAV_FRAME_BODY_FRD`` carries
it (docs/perception.md); the world it looks at is ENU. :func:`obstacle_distance_3d` makes
the messages: one per point, the object's centre and its two extreme points across the line
of sight, so the receiver can tell the object's size from the spread of the points of one
``obstacle_id`` (the message has no size field).

Scan mode (``message = "obstacle_distance"``): the sensor reports as a lidar or sonar does,
one ``OBSTACLE_DISTANCE`` per scan (:func:`obstacle_distance`): ``sector_deg`` wide sectors
over the field of view (at most 72), sector 0 at ``angle_offset`` from the bow, clockwise,
``MAV_FRAME_BODY_FRD`` (what ``AP_Proximity_MAV`` assumes); each sector's range is the near
edge of the nearest sensed object (its noisy centre and hull radius) that the sector's wedge
meets, in cm; ``max_distance + 1`` where there is none and ``UINT16_MAX`` for the sectors
not used (common.xml's meanings). Detection, noise and false alarms are the
same draws in both modes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from seadrone.firmware_bridge.mavlink.codec import Message, mavlink2
from seadrone.firmware_bridge.vessel.frames import body_frd_from_enu_offset, wrap_pi

#: The sensor ids of false alarms start here (a tracker's ids of real objects are below).
FALSE_ALARM_ID_BASE = 40_000
#: OBSTACLE_DISTANCE_3D.obstacle_id is uint16; UINT16_MAX means "unknown".
_ID_SPAN = 65_535 - FALSE_ALARM_ID_BASE
#: The messages a sensor can report with (the scenario's ``[perception] message``).
MESSAGES = ("obstacle_distance_3d", "obstacle_distance")
#: OBSTACLE_DISTANCE: no obstacle in a sector; the array's length; the least range sent.
NO_OBSTACLE_CM = 65_535
MAX_SECTORS = 72
MIN_DISTANCE_CM = 10


@dataclass(frozen=True)
class PerceptionModel:
    """A scenario's ``[perception]`` table (the README's scenario contract).

    fov_deg: width of the field of view, centred on the bow.
    range_m: how far it sees (to an object's hull).
    position_sigma_m: 1-sigma noise of a detected position, per body axis.
    p_detect: probability that an object in view is detected in one scan.
    false_alarm_per_min: mean rate of false detections (Poisson), anywhere in view.
    rate_hz: scans per second (a camera tracker's output rate).
    false_alarm_radius_m: the size a false alarm is reported with.
    seed: the model's own random stream (with the run's seed).
    message: what a scan is sent as: "obstacle_distance_3d" (tracked objects, the default)
        or "obstacle_distance" (a sector scan, one message per scan).
    sector_deg: the width of one sector in scan mode (>= 5: at most 72 cover a circle).
    """

    fov_deg: float = 120.0
    range_m: float = 80.0
    position_sigma_m: float = 1.0
    p_detect: float = 0.9
    false_alarm_per_min: float = 0.0
    rate_hz: float = 2.0
    false_alarm_radius_m: float = 1.0
    seed: int = 0
    message: str = "obstacle_distance_3d"
    sector_deg: float = 5.0

    def __post_init__(self) -> None:
        if self.message not in MESSAGES:
            raise ValueError(f"message: must be one of {', '.join(MESSAGES)}, got {self.message!r}")
        if not (math.isfinite(self.sector_deg) and 360.0 / MAX_SECTORS <= self.sector_deg <= 90.0):
            raise ValueError(f"sector_deg: must be in [5, 90], got {self.sector_deg!r}")
        if not 0.0 < self.fov_deg <= 360.0:
            raise ValueError(f"fov_deg: must be in (0, 360], got {self.fov_deg!r}")
        if not 0.0 <= self.p_detect <= 1.0:
            raise ValueError(f"p_detect: must be in [0, 1], got {self.p_detect!r}")
        for name in ("range_m", "rate_hz"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0.0):
                raise ValueError(f"{name}: must be finite and > 0, got {getattr(self, name)!r}")
        for name in ("position_sigma_m", "false_alarm_per_min", "false_alarm_radius_m"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0.0):
                raise ValueError(f"{name}: must be finite and >= 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class SeenObject:
    """What the world holds for the sensor: an object's ENU centre and hull radius."""

    x_m: float
    y_m: float
    radius_m: float


@dataclass(frozen=True)
class SensedObject:
    """One detection in the body frame (FRD: x forward, y to starboard), metres."""

    sensor_id: int
    x_fwd_m: float
    y_right_m: float
    radius_m: float
    false_alarm: bool = False


class PerceptionSensor:
    """The model run over time: :meth:`scan` when :meth:`due`, seeded once."""

    def __init__(self, model: PerceptionModel, seed: int = 0) -> None:
        self.model = model
        self._rng = np.random.default_rng([model.seed, seed, 330])
        self._next_scan_s = 0.0
        self._false_alarms = 0
        self.scans = 0

    @property
    def false_alarms(self) -> int:
        """False detections made so far."""
        return self._false_alarms

    def due(self, time_s: float) -> bool:
        return time_s + 1e-9 >= self._next_scan_s

    def scan(
        self,
        time_s: float,
        own_xy_m: tuple[float, float],
        own_yaw_rad: float,
        objects: Sequence[SeenObject],
    ) -> list[SensedObject]:
        """One scan at ``time_s`` from the own ship's ENU pose; schedules the next."""
        m = self.model
        self._next_scan_s = max(self._next_scan_s + 1.0 / m.rate_hz, time_s)
        self.scans += 1
        half_fov_rad = math.radians(m.fov_deg) / 2.0
        out: list[SensedObject] = []
        for index, ob in enumerate(objects):
            fwd, right = body_frd_from_enu_offset(
                ob.x_m - own_xy_m[0], ob.y_m - own_xy_m[1], own_yaw_rad
            )
            # The draws happen for every object, seen or not, so one object's visibility
            # does not shift the random stream of the others.
            hit = self._rng.random() < m.p_detect
            noise = self._rng.normal(0.0, m.position_sigma_m, 2) if m.position_sigma_m else (0, 0)
            in_range = math.hypot(fwd, right) - ob.radius_m <= m.range_m
            in_view = abs(wrap_pi(math.atan2(right, fwd))) <= half_fov_rad
            if hit and in_range and in_view:
                out.append(
                    SensedObject(
                        index + 1, fwd + float(noise[0]), right + float(noise[1]), ob.radius_m
                    )
                )
        count = int(self._rng.poisson(m.false_alarm_per_min / 60.0 / m.rate_hz))
        for _ in range(count):
            bearing = float(self._rng.uniform(-half_fov_rad, half_fov_rad))
            # Uniform over the sector's area: the range goes as the root of a uniform draw.
            range_m = m.range_m * math.sqrt(float(self._rng.uniform(0.0, 1.0)))
            self._false_alarms += 1
            out.append(
                SensedObject(
                    FALSE_ALARM_ID_BASE + self._false_alarms % _ID_SPAN,
                    range_m * math.cos(bearing),
                    range_m * math.sin(bearing),
                    m.false_alarm_radius_m,
                    false_alarm=True,
                )
            )
        return out


def obstacle_distance_3d(
    sensed: Sequence[SensedObject], time_boot_ms: int, range_m: float
) -> list[Message]:
    """The OBSTACLE_DISTANCE_3D messages of one scan (``MAV_FRAME_BODY_FRD``): per object its
    centre and the two points ``radius_m`` either side of it across the line of sight (their
    spread about the centre is the object's radius; docs/perception.md)."""
    out: list[Message] = []
    for s in sensed:
        dist = math.hypot(s.x_fwd_m, s.y_right_m)
        # Unit vector across the line of sight (to the right of it), FRD.
        ax, ay = (-s.y_right_m / dist, s.x_fwd_m / dist) if dist > 0.0 else (0.0, 1.0)
        for k in (0.0, -1.0, 1.0):
            out.append(
                mavlink2.MAVLink_obstacle_distance_3d_message(
                    time_boot_ms & 0xFFFFFFFF,
                    mavlink2.MAV_DISTANCE_SENSOR_UNKNOWN,
                    mavlink2.MAV_FRAME_BODY_FRD,
                    s.sensor_id,
                    s.x_fwd_m + k * s.radius_m * ax,
                    s.y_right_m + k * s.radius_m * ay,
                    0.0,
                    0.0,
                    range_m,
                )
            )
    return out


def _sector_range_m(s: SensedObject, lo_rad: float, hi_rad: float) -> float | None:
    """The nearest point of ``s``'s hull (a circle) inside the wedge of bearings [lo, hi]
    (clockwise from the bow), or None when the wedge misses it."""
    dist = math.hypot(s.x_fwd_m, s.y_right_m)
    if dist <= s.radius_m:
        return 0.0  # the sensor is inside it
    bearing = math.atan2(s.y_right_m, s.x_fwd_m)
    half = math.asin(s.radius_m / dist)
    mid = (lo_rad + hi_rad) / 2.0
    off = wrap_pi(bearing - mid)  # the object's bearing from the sector's middle
    width = (hi_rad - lo_rad) / 2.0
    if abs(off) <= width:
        return dist - s.radius_m  # its nearest point is in the wedge
    if abs(off) - width > half:
        return None
    # The wedge's edge nearest it crosses the hull: the range along that edge.
    a = abs(off) - width
    along = dist * math.cos(a)
    return along - math.sqrt(max(0.0, s.radius_m**2 - (dist * math.sin(a)) ** 2))


def sector_layout(model: PerceptionModel) -> tuple[int, float]:
    """(sectors, angle_offset_deg) of a scan: the field of view in ``sector_deg`` sectors,
    centred on the bow (sector 0 at angle_offset, the middles clockwise from it)."""
    n = min(MAX_SECTORS, max(1, round(model.fov_deg / model.sector_deg)))
    return n, -(n - 1) * model.sector_deg / 2.0


def obstacle_distance(
    sensed: Sequence[SensedObject], time_boot_ms: int, model: PerceptionModel
) -> Message:
    """One scan as one OBSTACLE_DISTANCE (``MAV_FRAME_BODY_FRD``; module docstring): each
    sector the near edge of the nearest object its wedge meets, max_distance + 1 where none."""
    n, offset_deg = sector_layout(model)
    inc = model.sector_deg
    max_cm = min(NO_OBSTACLE_CM - 2, int(math.ceil(model.range_m * 100.0)))
    # common.xml: max_distance + 1 is "no obstacle", UINT16_MAX "unknown/not used" (the
    # sectors beyond the field of view); ArduPilot and the bridge skip both.
    distances = [max_cm + 1] * n + [NO_OBSTACLE_CM] * (MAX_SECTORS - n)
    for j in range(n):
        mid_deg = offset_deg + j * inc
        lo, hi = math.radians(mid_deg - inc / 2.0), math.radians(mid_deg + inc / 2.0)
        ranges = [r for r in (_sector_range_m(s, lo, hi) for s in sensed) if r is not None]
        if ranges:
            cm = int(round(min(ranges) * 100.0))
            distances[j] = min(max_cm, max(MIN_DISTANCE_CM, cm))
    return mavlink2.MAVLink_obstacle_distance_message(
        (time_boot_ms * 1000) & 0xFFFFFFFFFFFFFFFF,  # time_usec
        mavlink2.MAV_DISTANCE_SENSOR_LASER,
        distances,
        max(1, min(255, int(round(inc)))),  # increment (uint8); increment_f is the one read
        MIN_DISTANCE_CM,
        max_cm,
        float(inc),
        float(offset_deg),
        mavlink2.MAV_FRAME_BODY_FRD,
    )


def scan_messages(
    sensed: Sequence[SensedObject], time_boot_ms: int, model: PerceptionModel
) -> list[Message]:
    """The messages of one scan, as the model's ``message`` says."""
    if model.message == "obstacle_distance":
        return [obstacle_distance(sensed, time_boot_ms, model)]
    return obstacle_distance_3d(sensed, time_boot_ms, model.range_m)
