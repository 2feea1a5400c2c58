"""The motion of other vessels: piecewise-constant velocity with one scripted manoeuvre.

Shared by the scenario files (``runtime/evaluation/scenario.py``) and the SITL stub's AIS traffic
(``stub.py``), so that ``simulate`` and ``hil`` meet the same vessels. Frames: ENU position
(m) and direction of motion (``yaw_rad``, 0 = east, counter-clockwise); AIS and the stub
speak nautical course (0 = north, clockwise), converted here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Maneuver:
    """A scripted change of a vessel's velocity at ``at_s`` (instantaneous, then constant).

    It stands in for another vessel's own avoiding action (e.g. the give-way vessel of a
    crossing that alters course); ``None`` keeps that part of the velocity unchanged. Scenario
    files (``maneuver_*`` keys) and the stub's AIS traffic share this definition, so that a
    HIL run meets the same traffic as ``simulate``.
    """

    at_s: float
    yaw_rad: float | None = None  # new direction of motion, ENU
    speed_m_s: float | None = None


@dataclass(frozen=True)
class TrafficMotion:
    """A vessel's motion from (x, y) at t = 0: piecewise-constant velocity.

    The initial velocity holds until ``maneuver.at_s``, the manoeuvre's after it. At
    ``at_s`` itself the position is still on the initial leg and the velocity is already the
    new one (the turn is instantaneous; both sides give the same position there).
    """

    x_m: float
    y_m: float
    speed_m_s: float
    yaw_rad: float  # initial direction of motion, ENU
    maneuver: Maneuver | None = None

    @property
    def initial_velocity_enu_m_s(self) -> tuple[float, float]:
        return self.speed_m_s * math.cos(self.yaw_rad), self.speed_m_s * math.sin(self.yaw_rad)

    def speed_yaw_at(self, t_s: float) -> tuple[float, float]:
        """Speed (m/s) and ENU direction of motion (rad) at ``t_s``."""
        m = self.maneuver
        if m is None or t_s < m.at_s:
            return self.speed_m_s, self.yaw_rad
        return (
            self.speed_m_s if m.speed_m_s is None else m.speed_m_s,
            self.yaw_rad if m.yaw_rad is None else m.yaw_rad,
        )

    def velocity_at(self, t_s: float) -> tuple[float, float]:
        """ENU velocity (m/s) at ``t_s``."""
        if self.maneuver is None or t_s < self.maneuver.at_s:
            return self.initial_velocity_enu_m_s
        speed, yaw = self.speed_yaw_at(t_s)
        return speed * math.cos(yaw), speed * math.sin(yaw)

    def position_at(self, t_s: float) -> tuple[float, float]:
        """ENU position (m) at ``t_s``."""
        vx, vy = self.initial_velocity_enu_m_s
        if self.maneuver is None or t_s <= self.maneuver.at_s:
            return self.x_m + vx * t_s, self.y_m + vy * t_s
        t_m = self.maneuver.at_s
        wx, wy = self.velocity_at(t_s)
        return self.x_m + vx * t_m + wx * (t_s - t_m), self.y_m + vy * t_m + wy * (t_s - t_m)
