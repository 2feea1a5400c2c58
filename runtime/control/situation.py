"""Situation assessment: CPA/TCPA, risk of collision and the COLREG role towards each vessel.

Symbols and angles (ENU frame, metres; radians in code, degrees only where a name says ``_deg``)::

    symbol   code name               unit   meaning
    -------  ----------------------  -----  ------------------------------------------------
    p_o      own_xy                  m      own position (east, north)
    v_o      own_v_enu               m/s    own velocity over ground, ENU
    ψ_o      own_yaw_rad             rad    own heading, ENU yaw (0 = east, counter-clockwise)
    p_t      other_xy                m      other vessel's position
    v_t      other_v_enu             m/s    other vessel's velocity (its course is atan2 of it)
    d        p_t - p_o               m      relative position; range = |d|
    w        v_t - v_o               m/s    relative velocity
    t_cpa    tcpa_s                  s      -d·w / |w|², clipped to >= 0
    d_cpa    cpa_m                   m      |d + w t_cpa|: centre distance at the CPA
    β        relative_bearing_deg    deg    bearing of the other from own bow, clockwise,
                                            [0, 360): 0 ahead, 90 starboard beam, 270 port
    Δχ       relative_course_deg     deg    other's course minus own heading (nautical,
                                            clockwise), wrapped to (-180, 180]

Sectors of own ship (``EncounterConfig``; β clockwise from the bow)::

                         0 (ahead)
              head-on: |β| <= head_on_half_angle_deg (10)
           port (stand-on)   |   starboard (give-way)
        247.5 < β < 360      |      0 <= β < 112.5
     ------------------------+------------------------   beam (90 / 270)
               stern sector: 112.5 < β < 247.5
               (more than 22.5° abaft the beam: stern_sector_from_deg = 112.5)

Encounter of own ship with one vessel, tested in this order (COLREG Rule 13 first, because
an overtaking vessel keeps out of the way "notwithstanding anything contained in" Rules 14-18):

* ``none``: the range is not closing, or the other vessel is slower than
  ``stationary_speed_m_s`` (it has no usable course; avoid it as a static obstacle);
* ``overtaken`` (Rule 13, we stand on): the other is in our stern sector;
* ``overtaking`` (Rule 13, we give way): we are in the other's stern sector, judged from its
  course. When the other is dead ahead this is exactly "courses within 180 - 112.5 = 67.5°",
  so no separate course tolerance is needed, and the test is mutual: if we see ``overtaking``
  the other sees ``overtaken``;
* ``head_on`` (Rule 14): the other is within ``head_on_half_angle_deg`` of our bow and its
  course is reciprocal to our heading within ``reciprocal_course_tolerance_deg``;
* ``crossing_give_way`` (Rules 15, 16): the other is on our starboard side (0 <= β < 112.5;
  dead ahead counts as starboard, the conservative choice);
* ``crossing_stand_on`` (Rules 15, 17): the other is on our port side (247.5 < β < 360).

``classify_encounter`` says which rule would apply; whether it does is the risk of collision
(``risk_of_collision``: the CPA, less both radii, within ``safety_distance_m`` and no later than
``time_window_s``). ``Assessor`` combines both and holds a role once assigned (see there).
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike

Encounter = Literal[
    "head_on", "crossing_give_way", "crossing_stand_on", "overtaking", "overtaken", "none"
]
Side = Literal["port", "starboard"]

_FULL_TURN_DEG = 360.0
_HALF_TURN_DEG = 180.0
_STATE_SIZE = 6  # x, y, yaw, u, v, r


@dataclass(frozen=True)
class EncounterConfig:
    """Sector angles and thresholds of ``classify_encounter`` (degrees are relative bearings).

    head_on_half_angle_deg: the other is "ahead or nearly ahead" (Rule 14) within ± this.
    reciprocal_course_tolerance_deg: courses count as reciprocal within ± this of 180°.
    stern_sector_from_deg: the stern sector is (this, 360 - this): 112.5 = 22.5° abaft the
        beam, the arc of a sternlight (Rule 21(d)) that defines overtaking (Rule 13(b)).
    stationary_speed_m_s: below this speed over ground a vessel's course is noise (AIS SOG
        resolution is 0.1 kn), so it gets no rule role.
    min_closing_speed_m_s: the range must shrink faster than this for an encounter to exist.
    """

    head_on_half_angle_deg: float = 10.0
    reciprocal_course_tolerance_deg: float = 10.0
    stern_sector_from_deg: float = 112.5
    stationary_speed_m_s: float = 0.25
    min_closing_speed_m_s: float = 0.01

    def __post_init__(self) -> None:
        _require(
            0.0 < self.head_on_half_angle_deg < 90.0, "head_on_half_angle_deg", "must be in (0, 90)"
        )
        _require(
            0.0 <= self.reciprocal_course_tolerance_deg < 90.0,
            "reciprocal_course_tolerance_deg",
            "must be in [0, 90)",
        )
        _require(
            90.0 <= self.stern_sector_from_deg < 180.0,
            "stern_sector_from_deg",
            "must be in [90, 180)",
        )
        _require(
            self.head_on_half_angle_deg < self.stern_sector_from_deg,
            "head_on_half_angle_deg",
            "must be smaller than stern_sector_from_deg",
        )
        _require(self.stationary_speed_m_s >= 0.0, "stationary_speed_m_s", "must be >= 0")
        _require(self.min_closing_speed_m_s >= 0.0, "min_closing_speed_m_s", "must be >= 0")


@dataclass(frozen=True)
class RiskConfig:
    """When a vessel poses a risk of collision (Rule 7), from its CPA.

    safety_distance_m: risk when the CPA, less own and other radius, is below this.
    time_window_s: ... and the CPA is no later than this from now.
    """

    safety_distance_m: float = 20.0
    time_window_s: float = 120.0

    def __post_init__(self) -> None:
        _require(self.safety_distance_m > 0.0, "safety_distance_m", "must be > 0")
        _require(self.time_window_s > 0.0, "time_window_s", "must be > 0")


@dataclass(frozen=True)
class AssessorConfig:
    """Parameters of ``Assessor``.

    release_distance_m: a held role is released once the vessel is past and clear by the
        rules' own terms: the CPA is in the past (the range is opening, not closing) and the
        clearance (centre range less both radii) exceeds this, the safe distance of the risk
        test (``risk.safety_distance_m``, 20 m, by default; at least that).
    overtaking_release_s: an overtaking role also ends (without the own ship forward of the
        other's beam) once the range has kept opening this long beyond ``release_distance_m``.
    own_radius_m: own hull's radius, from the vessel profile (0 = clearances centre-to-centre).
    """

    encounter: EncounterConfig = field(default_factory=EncounterConfig)
    risk: RiskConfig = field(default_factory=RiskConfig)
    release_distance_m: float = 20.0
    overtaking_release_s: float = 10.0
    own_radius_m: float = 0.0

    def __post_init__(self) -> None:
        _require(
            self.release_distance_m >= self.risk.safety_distance_m,
            "release_distance_m",
            "must be >= risk.safety_distance_m",
        )
        _require(self.own_radius_m >= 0.0, "own_radius_m", "must be >= 0")


class MovingCircle(Protocol):
    """A vessel as geometry: centre (ENU m), velocity (ENU m/s) and radius (m)."""

    @property
    def x_m(self) -> float: ...
    @property
    def y_m(self) -> float: ...
    @property
    def vx_m_s(self) -> float: ...
    @property
    def vy_m_s(self) -> float: ...
    @property
    def radius_m(self) -> float: ...


class OtherVessel(MovingCircle, Protocol):
    """What the assessor needs of another vessel (``tracks.Track`` has it): also an identity."""

    @property
    def id(self) -> Hashable: ...


@dataclass(frozen=True)
class Assessment:
    """The situation towards one vessel at one step.

    ``role`` is what the planner obeys (held, see ``Assessor``); ``geometry`` is this step's
    ``classify_encounter`` result, which may differ while a role is held.
    """

    vessel_id: Hashable
    role: Encounter
    geometry: Encounter
    risk: bool
    range_m: float
    relative_bearing_deg: float
    cpa_m: float
    tcpa_s: float
    side: Side


def _require(ok: bool, name: str, reason: str) -> None:
    if not ok:
        raise ValueError(f"{name}: {reason}")


def _xy(value: ArrayLike, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    _require(arr.shape == (2,), name, "must have two components (east, north)")
    _require(bool(np.all(np.isfinite(arr))), name, "must be finite")
    return arr


def wrap_deg_360(angle_deg: float) -> float:
    """Angle in [0, 360)."""
    wrapped = angle_deg % _FULL_TURN_DEG
    # -1e-17 % 360 rounds to 360.0 exactly; fold it back so the range is half-open.
    return 0.0 if wrapped >= _FULL_TURN_DEG else wrapped


def wrap_deg_180(angle_deg: float) -> float:
    """Angle in (-180, 180]."""
    wrapped = _HALF_TURN_DEG - wrap_deg_360(_HALF_TURN_DEG - angle_deg)
    return wrapped


def course_deg_from_velocity(v_enu: ArrayLike) -> float:
    """Nautical course (0 north, clockwise, [0, 360)) of an ENU velocity; 0 when at rest."""
    vx, vy = _xy(v_enu, "v_enu")
    return wrap_deg_360(math.degrees(math.atan2(vx, vy)))


def relative_bearing_deg(own_xy: ArrayLike, own_yaw_rad: float, other_xy: ArrayLike) -> float:
    """β: bearing of ``other_xy`` from own bow, clockwise, [0, 360) (0 ahead, 90 starboard)."""
    d = _xy(other_xy, "other_xy") - _xy(own_xy, "own_xy")
    # ENU angles run counter-clockwise; a relative *bearing* runs clockwise, hence the minus.
    ccw_rad = math.atan2(d[1], d[0]) - own_yaw_rad
    return wrap_deg_360(-math.degrees(ccw_rad))


def cpa(
    own_xy: ArrayLike,
    own_v_enu: ArrayLike,
    other_xy: ArrayLike,
    other_v_enu: ArrayLike,
    *,
    min_relative_speed_m_s: float = 1e-6,
) -> tuple[float, float]:
    """Closest point of approach at constant velocities: ``(cpa_m, tcpa_s)``.

    |d + w t|² is a convex quadratic in t with its minimum at t = -d·w / |w|²; TCPA is
    clipped to >= 0 (a CPA in the past means the closest is now). Below
    ``min_relative_speed_m_s`` the vessels keep their range: TCPA 0, CPA = current range.
    """
    d = _xy(other_xy, "other_xy") - _xy(own_xy, "own_xy")
    w = _xy(other_v_enu, "other_v_enu") - _xy(own_v_enu, "own_v_enu")
    w2 = float(w @ w)
    if w2 <= min_relative_speed_m_s**2:
        return float(math.hypot(*d)), 0.0
    tcpa_s = max(0.0, -float(d @ w) / w2)
    at_cpa = d + w * tcpa_s
    return float(math.hypot(*at_cpa)), tcpa_s


def risk_of_collision(
    cpa_m: float, tcpa_s: float, config: RiskConfig | None = None, combined_radius_m: float = 0.0
) -> bool:
    """Risk when the clearance at the CPA is below the safety distance within the window."""
    cfg = config or RiskConfig()
    return (cpa_m - combined_radius_m) < cfg.safety_distance_m and tcpa_s <= cfg.time_window_s


def _in_stern_sector(bearing_deg: float, cfg: EncounterConfig) -> bool:
    return cfg.stern_sector_from_deg < bearing_deg < _FULL_TURN_DEG - cfg.stern_sector_from_deg


def classify_encounter(
    own_xy: ArrayLike,
    own_yaw_rad: float,
    own_speed_m_s: float,
    other_xy: ArrayLike,
    other_velocity_enu: ArrayLike,
    config: EncounterConfig | None = None,
) -> Encounter:
    """COLREG encounter of own ship (moving at ``own_speed_m_s`` along its heading) with another.

    See the module docstring for the sectors and the order of the tests. The result depends
    only on relative geometry: rotating or translating the whole picture does not change it,
    and mirroring it left/right swaps ``crossing_give_way`` and ``crossing_stand_on``.
    """
    v_o = own_speed_m_s * np.array([math.cos(own_yaw_rad), math.sin(own_yaw_rad)])
    return _classify(
        _xy(own_xy, "own_xy"),
        own_yaw_rad,
        v_o,
        _xy(other_xy, "other_xy"),
        _xy(other_velocity_enu, "other_velocity_enu"),
        config or EncounterConfig(),
    )


def _classify(
    p_o: np.ndarray,
    own_yaw_rad: float,
    v_o: np.ndarray,
    p_t: np.ndarray,
    v_t: np.ndarray,
    cfg: EncounterConfig,
) -> Encounter:
    """``classify_encounter`` with own velocity over ground given as a vector."""
    d = p_t - p_o
    range_m = float(math.hypot(*d))
    if range_m == 0.0 or float(math.hypot(*v_t)) < cfg.stationary_speed_m_s:
        return "none"
    range_rate_m_s = float(d @ (v_t - v_o)) / range_m
    if range_rate_m_s >= -cfg.min_closing_speed_m_s:
        return "none"

    bearing_deg = relative_bearing_deg(p_o, own_yaw_rad, p_t)
    if _in_stern_sector(bearing_deg, cfg):
        return "overtaken"
    # The other's heading is unknown from a track; its course over ground stands in for it.
    other_yaw_rad = math.atan2(v_t[1], v_t[0])
    if _in_stern_sector(relative_bearing_deg(p_t, other_yaw_rad, p_o), cfg):
        return "overtaking"
    # Rule 14 compares the other's course with our heading ("end on" seen from the bridge).
    own_heading_deg = wrap_deg_360(90.0 - math.degrees(own_yaw_rad))
    relative_course_deg = wrap_deg_180(course_deg_from_velocity(v_t) - own_heading_deg)
    nearly_ahead = abs(wrap_deg_180(bearing_deg)) <= cfg.head_on_half_angle_deg
    reciprocal = abs(relative_course_deg) >= _HALF_TURN_DEG - cfg.reciprocal_course_tolerance_deg
    if nearly_ahead and reciprocal:
        return "head_on"
    if bearing_deg < cfg.stern_sector_from_deg:
        return "crossing_give_way"
    return "crossing_stand_on"


def _forward_of_beam(
    p_t: np.ndarray, v_t: np.ndarray, p_o: np.ndarray, cfg: EncounterConfig
) -> bool:
    """The own ship is forward of the other's beam: an overtaking vessel is *past* it (Rule
    13(d)). Slowing or turning away while still astern of it opens the range for a moment,
    which is not passing it."""
    if float(math.hypot(*v_t)) < cfg.stationary_speed_m_s:
        return True
    bearing = relative_bearing_deg(p_t, math.atan2(v_t[1], v_t[0]), p_o)
    return bearing <= 90.0 or bearing >= 270.0


def _own_pose(own_state: Sequence[float] | np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Own position, yaw and ENU velocity from the state [x, y, yaw, u, v, r]."""
    s = np.asarray(own_state, dtype=float).reshape(-1)
    _require(s.shape == (_STATE_SIZE,), "own_state", "must be [x, y, yaw, u, v, r]")
    _require(bool(np.all(np.isfinite(s))), "own_state", "must be finite")
    yaw = float(s[2])
    c, si = math.cos(yaw), math.sin(yaw)
    # Body (u forward, v to port) -> ENU: rotate by yaw counter-clockwise.
    v_enu = np.array([c * s[3] - si * s[4], si * s[3] + c * s[4]])
    return s[:2].copy(), yaw, v_enu


def _side_of(own_xy: np.ndarray, own_yaw_rad: float, other_xy: np.ndarray) -> Side:
    d = other_xy - own_xy
    # z of heading × d: positive means the other lies to the left (port). On the centre line
    # (dead ahead or astern) the answer is "starboard", matching the give-way tie-break.
    cross = math.cos(own_yaw_rad) * d[1] - math.sin(own_yaw_rad) * d[0]
    return "port" if cross > 0.0 else "starboard"


def own_side(own_state: Sequence[float] | np.ndarray, other_xy: ArrayLike) -> Side:
    """Side of own ship ("port"/"starboard") on which ``other_xy`` lies now."""
    p_o, yaw, _ = _own_pose(own_state)
    return _side_of(p_o, yaw, _xy(other_xy, "other_xy"))


def side_at_cpa(
    own_xy: ArrayLike,
    own_yaw_rad: float,
    own_v_enu: ArrayLike,
    other_xy: ArrayLike,
    other_v_enu: ArrayLike,
) -> Side:
    """Side of own ship on which the other passes at the CPA, both at constant velocity.

    Own heading is taken as constant (``own_yaw_rad``) until the CPA. For a recorded run,
    call ``own_side`` with the states at the moment of minimum separation instead.
    """
    p_o, v_o = _xy(own_xy, "own_xy"), _xy(own_v_enu, "own_v_enu")
    p_t, v_t = _xy(other_xy, "other_xy"), _xy(other_v_enu, "other_v_enu")
    _, tcpa_s = cpa(p_o, v_o, p_t, v_t)
    return _side_of(p_o + v_o * tcpa_s, own_yaw_rad, p_t + v_t * tcpa_s)


class Assessor:
    """Per-vessel roles with hysteresis: ``assessments = assessor.assess(own_state, tracks)``.

    Hysteresis: a vessel gets a role the first step it poses a risk of collision and its
    geometry is not ``none``. From then on the role is held, whatever the geometry says (it
    jitters at sector boundaries with noisy tracks, and our own avoiding turn changes the
    relative bearing), until the vessel is past and clear: the range is opening (TCPA 0) and
    the clearance exceeds ``release_distance_m``; a vessel we overtake is past only once we
    are forward of its beam (Rule 13(d)). Only then can a new role be assigned, and as
    the range is opening none is until the vessels close again. A vessel absent from a call
    loses its role (its track expired).
    """

    def __init__(self, config: AssessorConfig | None = None) -> None:
        self.config = config or AssessorConfig()
        self._roles: dict[Hashable, Encounter] = {}
        self._opening_since: dict[Hashable, float] = {}  # overtaking: range opening since t

    def role(self, vessel_id: Hashable) -> Encounter:
        """The role currently held towards ``vessel_id`` (``none`` if there is none)."""
        return self._roles.get(vessel_id, "none")

    def assess(
        self,
        own_state: Sequence[float] | np.ndarray,
        vessels: Iterable[OtherVessel],
        t_s: float | None = None,
    ) -> list[Assessment]:
        """Assess every vessel against own state [x, y, yaw, u, v, r]; input order is kept.

        ``t_s`` (the time of the state) lets an overtaking role end on a range that has kept
        opening for ``overtaking_release_s`` (see ``_forward_of_beam``)."""
        cfg = self.config
        p_o, yaw, v_o = _own_pose(own_state)
        # Own velocity over ground (with sway) serves CPA and closing; the sectors are judged
        # from the heading, as a lookout on the bridge would.
        out: list[Assessment] = []
        seen: set[Hashable] = set()
        for vessel in vessels:
            seen.add(vessel.id)
            p_t = np.array([vessel.x_m, vessel.y_m], dtype=float)
            v_t = np.array([vessel.vx_m_s, vessel.vy_m_s], dtype=float)
            combined_radius_m = cfg.own_radius_m + vessel.radius_m
            cpa_m, tcpa_s = cpa(p_o, v_o, p_t, v_t)
            range_m = float(math.hypot(*(p_t - p_o)))
            risk = risk_of_collision(cpa_m, tcpa_s, cfg.risk, combined_radius_m)
            geometry = _classify(p_o, yaw, v_o, p_t, v_t, cfg.encounter)

            held = self._roles.get(vessel.id)
            past_and_clear = tcpa_s <= 0.0 and range_m - combined_radius_m > cfg.release_distance_m
            if held == "overtaking":
                # Past: forward of its beam, or a range that has kept opening for a while (a
                # vessel we do not gain on is not being overtaken any more).
                if not past_and_clear or t_s is None:
                    self._opening_since.pop(vessel.id, None)
                else:
                    self._opening_since.setdefault(vessel.id, t_s)
                opening_s = t_s - self._opening_since.get(vessel.id, t_s) if t_s else 0.0
                past_and_clear = past_and_clear and (
                    _forward_of_beam(p_t, v_t, p_o, cfg.encounter)
                    or opening_s >= cfg.overtaking_release_s
                )
            if held is not None and past_and_clear:
                del self._roles[vessel.id]
                self._opening_since.pop(vessel.id, None)
                held = None
            if held is None and risk and geometry != "none":
                held = geometry
                self._roles[vessel.id] = held
            out.append(
                Assessment(
                    vessel_id=vessel.id,
                    role=held or "none",
                    geometry=geometry,
                    risk=risk,
                    range_m=range_m,
                    relative_bearing_deg=relative_bearing_deg(p_o, yaw, p_t),
                    cpa_m=cpa_m,
                    tcpa_s=tcpa_s,
                    side=_side_of(p_o, yaw, p_t),
                )
            )
        for gone in set(self._roles) - seen:
            del self._roles[gone]
            self._opening_since.pop(gone, None)
        return out
