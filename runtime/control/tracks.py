"""Tracks of other vessels: ingest observations, smooth them, predict them, forget stale ones.

``tracker.ingest(obs)`` / ``tracker.ingest_ais(record)`` → ``tracker.tracks(now_s, own_xy)`` →
``predict(track, times_s)``.

Filter: one constant-velocity Kalman filter per vessel. The state is position and velocity on
each ENU axis; both axes share one 2×2 covariance because the noise below is isotropic::

    symbol  code name                     unit    meaning
    ------  ----------------------------  ------  ------------------------------------------
    X       state[:, 0|1]                 m, m/s  [p, v] on the east | north axis
    P       cov                           -       covariance of [p, v] (same for both axes)
    F       [[1, dt], [0, 1]]             -       constant-velocity transition over dt
    Q       q [[dt³/3, dt²/2], [dt²/2, dt]]       white-noise acceleration, q =
                                                  accel_noise_m2_s3 (how hard vessels turn)
    R       diag(σp², σv²)                        σp = position_sigma_m, σv = velocity_sigma_m_s

Observations give a position and, when known, a velocity (ENU from a scenario, or AIS course
and speed over ground); without a velocity only the position row of H is used and the filter
infers the velocity from successive fixes. A new track starts at the observed position with
the observed velocity, or at rest with ``initial_velocity_sigma_m_s`` when none is given.

Age (issue 12 item 3). A report's time is when the vessel made it (the bridge dates an
AIS_VESSEL by its ``tslc``). Between reports a track is extrapolated at constant velocity and
its position uncertainty grows (``F P Fᵀ + Q`` from the last update); once the next report
is overdue (the vessel's Class A interval plus ``report_grace_s``), ``uncertainty_sigmas`` of
the growth since then is added to the vessel's radius wherever clearance counts
(:attr:`Track.clearance_radius_m`: the ``distance``/``risk`` orders, ``prune``, and what the
service hands the planner). A track lives ``max_age_s`` without a report, a vessel at anchor
``stationary_max_age_s``.

Stationary objects (issue 15 item 5). A caller that has decided an object does not move
(``runtime/control/fusion.py``: a perception track whose velocity is consistent with zero)
marks its track with :meth:`Tracker.set_stationary`. Such a track is predicted at rest (its
velocity reads 0 wherever it is used: the planner, the COLREG roles, gating), its position
uncertainty does not grow with time (a constant-position model: ``P_pp``), and it lives
``stationary_max_age_s`` without an update, as a vessel at anchor does. The filter behind it
keeps running as a constant-velocity filter, so that it is ready when the caller finds the
object moving again.

Bounded work (issue 13, item 2). ``prune(now_s, own_xy)`` expires stale tracks (older than
``max_age_s``), drops those whose clearance from the own ship exceeds ``max_range_m`` and
keeps the nearest ``max_tracks`` (defaults 30 s, 2 km, 32; :class:`TrackerConfig`), so the
tracker never holds more than ``max_tracks`` after a prune, however many MMSIs arrive, and
``tracks()`` sorts at most that many plus what arrived since. A pruned vessel that reports
again starts a new track.

AIS conventions (ITU-R M.1371): COG is nautical (0 north, clockwise); dimensions are measured
from the position reference point (the GNSS antenna), 0 = unknown. The radius is that of the
circle about the reported position that encloses the hull:
``hypot(max(to_bow, to_stern), max(to_port, to_starboard))`` (half the diagonal when the
antenna is amidships); ``default_radius_m`` when all four are unknown. Converting knots,
centidegrees and "not available" values is the bridge's job: ``AisRecord`` takes m/s, degrees
and ``None``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from seadrone.runtime.control.situation import cpa

TrackId = int | str
GeodeticToEnu = Callable[[float, float], tuple[float, float]]
"""(lat_deg, lon_deg) -> (east_m, north_m) in the local frame; supplied by the caller."""
SortOrder = Literal["distance", "risk", "id"]

_FULL_TURN_DEG = 360.0


@dataclass(frozen=True)
class TrackerConfig:
    """Parameters of ``Tracker`` (1-sigma noises).

    position_sigma_m: noise of an observed position (AIS/GNSS fix).
    velocity_sigma_m_s: noise of an observed velocity (per ENU axis).
    accel_noise_m2_s3: q, spectral density of the white-noise acceleration; larger follows
        manoeuvres faster, smaller smooths more.
    initial_velocity_sigma_m_s: uncertainty of a new track's velocity when none is observed.
    max_age_s: a track without an update for longer than this is stale and expires.
    default_radius_m: a vessel's radius when its dimensions are unknown.
    risk_horizon_s: ``order="risk"`` ranks by the closest approach within this time.
    max_range_m: :meth:`Tracker.prune` drops tracks whose clearance from the own ship is
        beyond this. 2 km: at a 10 m/s closing speed (20 kn, a fast ferry against us) that is
        200 s of warning, beyond the MPC's 10 s horizon and the COLREG planner's look-ahead.
    max_tracks: :meth:`Tracker.prune` keeps only the nearest this many (by clearance now),
        so that a flood of new MMSIs cannot grow the per-step work. 32: four times the
        MPC's obstacle slots; a harbour with more vessels within 2 km keeps its nearest 32.
    stationary_max_age_s: the age limit of a track slower than ``stationary_speed_m_s``
        (0.5 kn): at anchor a vessel reports every 3 min (ITU-R M.1371 Class A) and ArduPilot
        re-sends its last report every 30 s, so 240 s.
    uncertainty_sigmas: how many sigmas of the position uncertainty grown since the next
        report was due (the filter's ``F P Fᵀ + Q``) go into the clearance
        (:attr:`Track.uncertainty_m`, :attr:`Track.clearance_radius_m`); 0 turns it off.
    max_uncertainty_m: the cap on that growth (a vessel at anchor swings, it does not sail).
    report_grace_s: a report is due the vessel's Class A interval
        (:func:`class_a_report_interval_s`: 10 s under way to 14 kn) plus this after the last
        one (tslc is whole seconds; the autopilot sends one vessel per message).
    """

    position_sigma_m: float = 3.0
    velocity_sigma_m_s: float = 0.3
    accel_noise_m2_s3: float = 0.01
    initial_velocity_sigma_m_s: float = 5.0
    max_age_s: float = 30.0
    default_radius_m: float = 5.0
    risk_horizon_s: float = 300.0
    max_range_m: float = 2000.0
    max_tracks: int = 32
    stationary_max_age_s: float = 240.0
    stationary_speed_m_s: float = 0.5 * 1852.0 / 3600.0
    uncertainty_sigmas: float = 1.0
    max_uncertainty_m: float = 25.0
    report_grace_s: float = 2.0

    def max_age_for(self, speed_m_s: float) -> float:
        """A vessel at anchor (slower than ``stationary_speed_m_s``) reports every 3 min:
        its track lives ``stationary_max_age_s``; a moving one ``max_age_s``."""
        if speed_m_s < self.stationary_speed_m_s:
            return max(self.max_age_s, self.stationary_max_age_s)
        return self.max_age_s

    def __post_init__(self) -> None:
        if self.max_tracks < 1:
            raise ValueError(f"max_tracks: must be >= 1, got {self.max_tracks!r}")
        for name in (
            "position_sigma_m",
            "velocity_sigma_m_s",
            "initial_velocity_sigma_m_s",
            "max_age_s",
            "default_radius_m",
            "risk_horizon_s",
            "max_range_m",
            "stationary_max_age_s",
            "stationary_speed_m_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: must be finite and > 0, got {value!r}")
        for name in ("uncertainty_sigmas", "max_uncertainty_m", "report_grace_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name}: must be finite and >= 0, got {value!r}")
        if not (math.isfinite(self.accel_noise_m2_s3) and self.accel_noise_m2_s3 >= 0.0):
            raise ValueError(
                f"accel_noise_m2_s3: must be finite and >= 0, got {self.accel_noise_m2_s3!r}"
            )


@dataclass(frozen=True)
class EnuObservation:
    """A fix already in the local frame (scenario traffic, simulator); ``None`` = not known."""

    id: TrackId
    time_s: float
    x_m: float
    y_m: float
    vx_m_s: float | None = None
    vy_m_s: float | None = None
    radius_m: float | None = None
    source: str = "scenario"
    #: This fix's own 1-sigma position noise (a perception detection's); None: the tracker's
    #: ``position_sigma_m``.
    position_sigma_m: float | None = None


@dataclass(frozen=True)
class AisRecord:
    """An AIS position report with the vessel's static dimensions; ``None`` = not available."""

    mmsi: int
    time_s: float
    lat_deg: float
    lon_deg: float
    cog_deg: float | None = None
    sog_m_s: float | None = None
    to_bow_m: float | None = None
    to_stern_m: float | None = None
    to_port_m: float | None = None
    to_starboard_m: float | None = None
    source: str = "ais"


@dataclass(frozen=True)
class Track:
    """Estimate of one vessel at ``time_s``; ``last_update_s`` is its latest observation."""

    id: TrackId
    time_s: float
    last_update_s: float
    x_m: float
    y_m: float
    vx_m_s: float
    vy_m_s: float
    radius_m: float
    source: str
    updates: int
    #: How far the vessel may be from the extrapolated position beyond what it was at its
    #: last report (``uncertainty_sigmas`` x the growth of the filter's position sigma since
    #: then, at most ``max_uncertainty_m``); 0 at an update. It enters the clearance.
    uncertainty_m: float = 0.0
    #: Marked at rest (:meth:`Tracker.set_stationary`): predicted with zero velocity.
    stationary: bool = False

    @property
    def age_s(self) -> float:
        """Seconds since the last observation."""
        return self.time_s - self.last_update_s

    @property
    def clearance_radius_m(self) -> float:
        """The radius to keep clear of: the hull's plus the uncertainty grown since the last
        report."""
        return self.radius_m + self.uncertainty_m

    @property
    def speed_m_s(self) -> float:
        return math.hypot(self.vx_m_s, self.vy_m_s)

    @property
    def course_deg(self) -> float:
        """Nautical course over ground, [0, 360); 0 for a vessel at rest."""
        return math.degrees(math.atan2(self.vx_m_s, self.vy_m_s)) % _FULL_TURN_DEG

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m])

    @property
    def v_enu(self) -> np.ndarray:
        return np.array([self.vx_m_s, self.vy_m_s])

    def at(self, time_s: float) -> Track:
        """This track extrapolated at constant velocity to ``time_s``."""
        x, y = predict(self, [time_s])[0]
        return replace(self, time_s=float(time_s), x_m=float(x), y_m=float(y))


def class_a_report_interval_s(speed_m_s: float) -> float:
    """ITU-R M.1371 Class A reporting interval for a vessel at ``speed_m_s`` (not turning):
    3 min at anchor (< 0.5 kn here), 10 s to 14 kn, 6 s to 23 kn, 2 s faster."""
    knots = speed_m_s * 3600.0 / 1852.0
    if knots < 0.5:
        return 180.0
    if knots <= 14.0:
        return 10.0
    if knots <= 23.0:
        return 6.0
    return 2.0


def predict(track: Track, times_s: ArrayLike) -> np.ndarray:
    """Positions (n, 2) at absolute ``times_s`` (the tracker's clock), constant velocity."""
    t = np.asarray(times_s, dtype=float).reshape(-1, 1)
    return track.xy + (t - track.time_s) * track.v_enu


def radius_from_dimensions(
    to_bow_m: float | None,
    to_stern_m: float | None,
    to_port_m: float | None,
    to_starboard_m: float | None,
    default_radius_m: float,
) -> float:
    """Radius of the circle about the antenna that encloses the hull (see module docstring)."""
    dims = [
        0.0 if d is None or not math.isfinite(d) or d < 0.0 else float(d)
        for d in (to_bow_m, to_stern_m, to_port_m, to_starboard_m)
    ]
    bow, stern, port, starboard = dims
    if not any(dims):
        return default_radius_m
    return math.hypot(max(bow, stern), max(port, starboard))


def _finite(name: str, *values: float) -> None:
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"{name}: must be finite, got {v!r}")


class _Filter:
    """The mutable Kalman state behind one track."""

    def __init__(
        self,
        time_s: float,
        pos: np.ndarray,
        vel: np.ndarray | None,
        cfg: TrackerConfig,
        position_sigma_m: float | None = None,
    ) -> None:
        self.time_s = time_s
        self.state = np.vstack([pos, np.zeros(2) if vel is None else vel])  # rows p, v
        vel_sigma = cfg.initial_velocity_sigma_m_s if vel is None else cfg.velocity_sigma_m_s
        pos_sigma = cfg.position_sigma_m if position_sigma_m is None else position_sigma_m
        self.cov = np.diag([pos_sigma**2, vel_sigma**2])
        #: At rest (``Tracker.set_stationary``): zero velocity out, no growth of P_pp.
        self.stationary = False

    def speed_m_s(self) -> float:
        """The speed the track is taken to have (0 when marked stationary)."""
        if self.stationary:
            return 0.0
        return float(math.hypot(self.state[1, 0], self.state[1, 1]))

    def velocity(self) -> np.ndarray:
        """The velocity the track is predicted with: the filter's, 0 when stationary."""
        return np.zeros(2) if self.stationary else self.state[1]

    def _sigma_at(self, dt: float, cfg: TrackerConfig) -> float:
        """Position sigma predicted ``dt`` after the last update (``F P Fᵀ + Q``; ``P_pp``
        for a stationary track: a fixed object's position does not spread)."""
        p_pp, p_pv, p_vv = self.cov[0, 0], self.cov[0, 1], self.cov[1, 1]
        if self.stationary:
            return math.sqrt(max(0.0, p_pp))
        var = p_pp + 2.0 * dt * p_pv + dt * dt * p_vv + cfg.accel_noise_m2_s3 * dt**3 / 3.0
        return math.sqrt(max(0.0, var))

    def uncertainty_m(self, time_s: float, cfg: TrackerConfig) -> float:
        """``uncertainty_sigmas`` x how much the position sigma has grown since the next
        report was due (the vessel's Class A interval plus ``report_grace_s``), capped: 0
        while reports come as they should, growing once one is overdue (a vessel re-sent
        unchanged by the autopilot every 30 s, one out of the receiver's range)."""
        dt = max(0.0, time_s - self.time_s)
        due_s = class_a_report_interval_s(self.speed_m_s()) + cfg.report_grace_s
        if dt <= due_s or cfg.uncertainty_sigmas == 0.0:
            return 0.0
        grown = self._sigma_at(dt, cfg) - self._sigma_at(due_s, cfg)
        return min(cfg.max_uncertainty_m, cfg.uncertainty_sigmas * max(0.0, grown))

    def position_variance_m2(self, time_s: float, cfg: TrackerConfig) -> float:
        """Predicted position variance per axis at ``time_s`` (``F P Fᵀ + Q``)."""
        return self._sigma_at(max(0.0, time_s - self.time_s), cfg) ** 2

    def step(
        self,
        time_s: float,
        pos: np.ndarray,
        vel: np.ndarray | None,
        cfg: TrackerConfig,
        position_sigma_m: float | None = None,
    ) -> None:
        dt = time_s - self.time_s
        f = np.array([[1.0, dt], [0.0, 1.0]])
        q = cfg.accel_noise_m2_s3 * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
        state = f @ self.state
        cov = f @ self.cov @ f.T + q
        pos_sigma = cfg.position_sigma_m if position_sigma_m is None else position_sigma_m
        if vel is None:
            h = np.array([[1.0, 0.0]])
            z = pos.reshape(1, 2)
            r = np.array([[pos_sigma**2]])
        else:
            h = np.eye(2)
            z = np.vstack([pos, vel])
            r = np.diag([pos_sigma**2, cfg.velocity_sigma_m_s**2])
        s = h @ cov @ h.T + r
        gain = np.linalg.solve(s, h @ cov).T  # K = P Hᵀ S⁻¹ (S and P symmetric)
        self.state = state + gain @ (z - h @ state)
        # Joseph form keeps P symmetric positive definite over long runs.
        i_kh = np.eye(2) - gain @ h
        self.cov = i_kh @ cov @ i_kh.T + gain @ r @ gain.T
        self.time_s = time_s


class Tracker:
    """Tracks of any number of vessels, keyed by id (MMSI for AIS)."""

    def __init__(
        self, config: TrackerConfig | None = None, geodetic_to_enu: GeodeticToEnu | None = None
    ) -> None:
        self.config = config or TrackerConfig()
        self._geodetic_to_enu = geodetic_to_enu
        self._filters: dict[TrackId, _Filter] = {}
        self._meta: dict[TrackId, tuple[float, str, int]] = {}  # radius_m, source, updates
        self.last_sorted = 0  # how many tracks the last tracks() / prune() call sorted
        self.pruned = 0  # tracks dropped by prune() for range or count (not age)

    def __len__(self) -> int:
        return len(self._filters)

    def __iter__(self) -> Iterator[Track]:
        return iter(self._track(i) for i in self._filters)

    def ingest(self, obs: EnuObservation) -> Track:
        """Fold one ENU observation into its track (created if new). Returns the track.

        An observation older than the track's last update is ignored (out-of-order delivery);
        a velocity needs both components or is treated as unknown.
        """
        _finite("time_s", obs.time_s)
        _finite("x_m/y_m", obs.x_m, obs.y_m)
        pos = np.array([obs.x_m, obs.y_m], dtype=float)
        vel = None
        if obs.vx_m_s is not None and obs.vy_m_s is not None:
            _finite("vx_m_s/vy_m_s", obs.vx_m_s, obs.vy_m_s)
            vel = np.array([obs.vx_m_s, obs.vy_m_s], dtype=float)
        sigma = obs.position_sigma_m
        if sigma is not None and not (math.isfinite(sigma) and sigma > 0.0):
            raise ValueError(f"position_sigma_m: must be finite and > 0, got {sigma!r}")
        return self._fold(obs.id, obs.time_s, pos, vel, obs.radius_m, obs.source, sigma)

    def ingest_ais(self, record: AisRecord, geodetic_to_enu: GeodeticToEnu | None = None) -> Track:
        """Fold one AIS record in; lat/lon go through the given (or the constructor's) converter."""
        to_enu = geodetic_to_enu or self._geodetic_to_enu
        if to_enu is None:
            raise ValueError("geodetic_to_enu: an AIS record needs a lat/lon -> ENU converter")
        _finite("time_s", record.time_s)
        _finite("lat_deg/lon_deg", record.lat_deg, record.lon_deg)
        east_m, north_m = to_enu(record.lat_deg, record.lon_deg)
        vel = None
        if record.cog_deg is not None and record.sog_m_s is not None:
            _finite("cog_deg/sog_m_s", record.cog_deg, record.sog_m_s)
            cog_rad = math.radians(record.cog_deg)
            # Nautical course (clockwise from north) -> ENU components: east = sin, north = cos.
            vel = record.sog_m_s * np.array([math.sin(cog_rad), math.cos(cog_rad)])
        radius_m = None
        dims = (record.to_bow_m, record.to_stern_m, record.to_port_m, record.to_starboard_m)
        if any(d for d in dims):
            radius_m = radius_from_dimensions(*dims, default_radius_m=self.config.default_radius_m)
        pos = np.array([east_m, north_m], dtype=float)
        _finite("geodetic_to_enu result", *pos)
        return self._fold(record.mmsi, record.time_s, pos, vel, radius_m, record.source)

    def _fold(
        self,
        track_id: TrackId,
        time_s: float,
        pos: np.ndarray,
        vel: np.ndarray | None,
        radius_m: float | None,
        source: str,
        position_sigma_m: float | None = None,
    ) -> Track:
        cfg = self.config
        if radius_m is not None and not (math.isfinite(radius_m) and radius_m >= 0.0):
            raise ValueError(f"radius_m: must be finite and >= 0, got {radius_m!r}")
        # AIS static data (dimensions) arrives in other messages than positions: keep the last.
        old_radius_m, _, updates = self._meta.get(track_id, (cfg.default_radius_m, source, 0))
        filt = self._filters.get(track_id)
        if filt is not None and time_s - filt.time_s > cfg.max_age_for(filt.speed_m_s()):
            filt = None  # stale: a fresh start beats filtering across a long gap
        if filt is None:
            self._filters[track_id] = _Filter(time_s, pos, vel, cfg, position_sigma_m)
            self._meta[track_id] = (old_radius_m if radius_m is None else radius_m, source, 1)
            return self._track(track_id)
        if time_s < filt.time_s:
            return self._track(track_id)
        filt.step(time_s, pos, vel, cfg, position_sigma_m)
        self._meta[track_id] = (old_radius_m if radius_m is None else radius_m, source, updates + 1)
        return self._track(track_id)

    def _track(self, track_id: TrackId) -> Track:
        filt = self._filters[track_id]
        radius_m, source, updates = self._meta[track_id]
        x, y = filt.state[0]
        vx, vy = filt.velocity()
        return Track(
            id=track_id,
            time_s=filt.time_s,
            last_update_s=filt.time_s,
            x_m=float(x),
            y_m=float(y),
            vx_m_s=float(vx),
            vy_m_s=float(vy),
            radius_m=radius_m,
            source=source,
            updates=updates,
            stationary=filt.stationary,
        )

    def get(self, track_id: TrackId) -> Track | None:
        """The track at its last update, or ``None``."""
        return self._track(track_id) if track_id in self._filters else None

    def position_variance_m2(self, track_id: TrackId, time_s: float) -> float:
        """The track's predicted position variance per axis at ``time_s`` (m²), what gating
        a new observation against it needs (``runtime/control/fusion.py``)."""
        return self._filters[track_id].position_variance_m2(time_s, self.config)

    def set_stationary(self, track_id: TrackId, stationary: bool) -> None:
        """Mark a track at rest (predicted with zero velocity, no growth of its position
        uncertainty, ``stationary_max_age_s`` to live) or under way again (module
        docstring)."""
        self._filters[track_id].stationary = stationary

    def remove(self, track_id: TrackId) -> None:
        """Forget a track (a perception track that expired or joined an AIS one)."""
        self._filters.pop(track_id, None)
        self._meta.pop(track_id, None)

    def _live(self, f: _Filter, now_s: float) -> bool:
        return now_s - f.time_s <= self.config.max_age_for(f.speed_m_s())

    def expire(self, now_s: float) -> list[TrackId]:
        """Drop tracks not updated for more than ``max_age_s`` (``stationary_max_age_s`` for
        a vessel at anchor); returns their ids."""
        stale = [i for i, f in self._filters.items() if not self._live(f, now_s)]
        for i in stale:
            del self._filters[i]
            del self._meta[i]
        return stale

    def prune(self, now_s: float, own_xy: ArrayLike) -> list[TrackId]:
        """Expire stale tracks, drop those beyond ``max_range_m`` (clearance from ``own_xy``)
        and keep the nearest ``max_tracks``; returns every id dropped. Call once per step
        after ingesting: the work is one pass plus a sort of what survives the range cut."""
        gone = self.expire(now_s)
        p_o = np.asarray(own_xy, dtype=float).reshape(2)
        cfg = self.config
        clearance: list[tuple[float, TrackId]] = []
        for i, f in self._filters.items():
            dt = now_s - f.time_s
            v = f.velocity()
            x = float(f.state[0, 0] + v[0] * dt) - float(p_o[0])
            y = float(f.state[0, 1] + v[1] * dt) - float(p_o[1])
            radius = self._meta[i][0] + f.uncertainty_m(now_s, cfg)
            clearance.append((math.hypot(x, y) - radius, i))
        far = [i for c, i in clearance if not c <= cfg.max_range_m]  # NaN counts as far
        near = [(c, i) for c, i in clearance if c <= cfg.max_range_m]
        if len(near) > cfg.max_tracks:
            near.sort(key=lambda ci: ci[0])
            far.extend(i for _, i in near[cfg.max_tracks :])
            self.last_sorted = len(near)
        for i in far:
            del self._filters[i]
            del self._meta[i]
        self.pruned += len(far)
        return gone + far

    def tracks(
        self,
        now_s: float,
        own_xy: ArrayLike | None = None,
        own_v_enu: ArrayLike | None = None,
        order: SortOrder = "distance",
    ) -> list[Track]:
        """Live (not stale) tracks extrapolated to ``now_s``, sorted by ``order``.

        * ``distance``: clearance now (range to ``own_xy`` less the vessel's radius);
        * ``risk``: clearance at the closest approach within ``risk_horizon_s`` (own ship at
          ``own_v_enu``, default at rest), ties by the time of that approach;
        * ``id``: by id (the default without ``own_xy``).
        Stale tracks are skipped, not removed: call ``expire`` for that.
        """
        cfg = self.config
        live = [
            replace(self._track(i).at(now_s), uncertainty_m=f.uncertainty_m(now_s, cfg))
            for i, f in self._filters.items()
            if self._live(f, now_s)
        ]
        self.last_sorted = len(live)
        if own_xy is None or order == "id":
            return sorted(live, key=lambda t: str(t.id))
        p_o = np.asarray(own_xy, dtype=float).reshape(2)
        v_o = np.zeros(2) if own_v_enu is None else np.asarray(own_v_enu, float).reshape(2)
        if order == "distance":
            return sorted(live, key=lambda t: float(np.hypot(*(t.xy - p_o))) - t.clearance_radius_m)
        if order == "risk":
            return sorted(live, key=lambda t: self._risk_key(t, p_o, v_o))
        raise ValueError(f"order: must be 'distance', 'risk' or 'id', got {order!r}")

    def _risk_key(self, track: Track, p_o: np.ndarray, v_o: np.ndarray) -> tuple[float, float]:
        _, tcpa_s = cpa(p_o, v_o, track.xy, track.v_enu)
        # Range² is convex in time, so the closest approach within [0, H] is at clip(tcpa).
        t_s = min(tcpa_s, self.config.risk_horizon_s)
        gap = (track.xy + track.v_enu * t_s) - (p_o + v_o * t_s)
        return float(np.hypot(*gap)) - track.clearance_radius_m, t_s


def predict_all(tracks: Sequence[Track], times_s: ArrayLike) -> np.ndarray:
    """Positions (m, n, 2) of m tracks at n absolute times, as the planner's horizon needs."""
    t = np.asarray(times_s, dtype=float).reshape(-1)
    if not tracks:
        return np.zeros((0, t.size, 2))
    return np.stack([predict(tr, t) for tr in tracks])
