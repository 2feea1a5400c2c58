"""Detections fused with the AIS tracks: gating, association, confirmation, expiry
(issue 15 item 4; the contract of the detections is docs/perception.md).

``fusion.fold(detections)`` once per step after the AIS reports are ingested, then
``fusion.expire(now_s)``; the :class:`~.tracks.Tracker` holds the result, one track per
object whichever sensors see it.

* **Gate**: a detection z may belong to a track whose predicted position x̂ (constant
  velocity to the detection's time) is within ``gate_sigmas`` Mahalanobis distances,
  ``d² = |z - x̂|² / (σ_track² + σ_det²)`` with the track's predicted position variance
  (the filter's ``F P Fᵀ + Q``; isotropic, so the 2×2 innovation covariance is a scalar
  times I) and the detection's. 3 sigmas: d² ≤ 9, 98.9 % of true pairs for 2 degrees of
  freedom.
* **Association**: global nearest neighbour, greedy: all gated (detection, track) pairs in
  ascending d², each detection and each track taken once. Greedy equals the optimal
  assignment unless gates overlap; with the few objects near a boat it rarely matters, and
  it needs no solver on the Pi.
* **One track**: a detection associated with an AIS track updates that track's filter (with
  the detection's σ) and the track keeps its MMSI, radius and source: a vessel seen by AIS
  and by perception is one track.
* **Confirmation (M of N)**: a detection associated with no track is a candidate, not an
  obstacle. A candidate becomes a track (id ``p1``, ``p2``, ...; source ``perception``)
  once ``confirm_hits`` detections have been associated with it within
  ``confirm_window_s`` (3 within 2.5 s: 3 of the last 5 scans at 2 Hz); its hits seed the
  filter in order. A false alarm — one detection at a random point, as the sensor model
  makes them — is never confirmed and never reaches the planner; candidates not hit again
  within the window are dropped (``rejected``).
* **Clearance**: a perception-only track's radius is the object's plus
  ``uncertainty_sigmas`` × the detection's σ, as an AIS track carries its uncertainty into
  :attr:`~.tracks.Track.clearance_radius_m`.
* **Motion** (issue 15 item 5: buoys, a moored boat): after each update of a
  perception-only track, the velocity of its detections of the last ``stationary_window_s``
  (weighted least squares of position on time, each axis: v̂ = Σ w (t - t̄)(x - x̄) / S_tt,
  ``w = 1/σ_det²``, covariance ``I / S_tt`` with ``S_tt = Σ w (t - t̄)²``) is tested against
  rest: ``d² = |v̂|² S_tt`` against the χ² quantile with 2 degrees of freedom at
  ``stationary_confidence`` (``-2 ln(1 - p)``: 9.21 at 0.99). Not the filter's own velocity:
  its process noise (it follows manoeuvres) keeps its velocity sigma at ~0.2 m/s per axis
  however long it looks, too coarse to tell rest from a 1 m/s kayak; 15 s of detections at
  2 Hz with σ 2 m give 0.09 m/s. A track's motion is

  - ``unknown`` from its confirmation until the test resolves it: three hits in a second
    are consistent with rest and with 2 m/s alike;
  - ``moving`` once rest is rejected (d² > χ²), and so until it is found at rest;
  - ``stationary`` once rest is accepted *and* the test could have told rest from a vessel
    under way: one at ``stationary_test_max_speed_m_s`` would have been rejected with
    probability ``stationary_confidence`` or more (``v √S_tt - √χ² >= z_p`` along its
    course). It is ``moving`` again when rest is rejected at ``moving_confidence``
    (stricter, 0.999: hysteresis, so that one noisy update at the edge of the field of
    view does not turn a buoy into a vessel). The tracker marks it
    (:meth:`~.tracks.Tracker.set_stationary`): predicted at rest, its position
    uncertainty not growing.

  Only a ``moving`` perception track is handed to the planner with its velocity, as a
  vessel with a COLREG role (:meth:`DetectionFusion.under_way`); ``unknown`` and
  ``stationary`` ones go at rest, as fixed objects kept clear of by the MPC's separation
  constraint: the velocity noisy positions give a new track (~1 m/s after three hits) made
  the marks ahead of a buoy channel crossing vessels to give way to.
* **Expiry**: a perception-only track not seen for ``max_age_s`` is removed (a camera
  tracker reports at Hz, not every 10 s as AIS); an AIS track lives by AIS rules. A
  stationary track is expired only for what the sensor should have seen and did not: the
  time it spent inside the sensor's coverage (``sensor_fov_deg`` about the bow, out to
  ``sensor_range_m``, less the track's own ``gate_sigmas`` position uncertainty and
  ``fov_margin_deg``) since its last detection, given the own pose. Out of view (a buoy
  abeam, astern, or beyond range) it is kept, at rest, for as long as the tracker keeps a
  stationary track (``TrackerConfig.stationary_max_age_s``) and within its range and count
  limits.
"""

from __future__ import annotations

import collections
import itertools
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from seadrone.runtime.control.controller import Vessel
from seadrone.runtime.control.tracks import EnuObservation, Track, Tracker, TrackId

#: A perception-only track's source; an AIS track seen by perception keeps its own.
PERCEPTION_SOURCE = "perception"
#: What the test of rest has found of a perception-only track's motion (module docstring).
Motion = Literal["unknown", "stationary", "moving"]
#: Detections kept per track for the test of rest (bounded work: 10 s at 6 Hz).
_RECENT_MAX = 64


@dataclass(frozen=True)
class FusionConfig:
    """Parameters of :class:`DetectionFusion` (module docstring)."""

    gate_sigmas: float = 3.0
    confirm_hits: int = 3
    confirm_window_s: float = 2.5
    max_age_s: float = 3.0
    uncertainty_sigmas: float = 2.0
    #: How fast an unconfirmed object may move between its hits (widens its gate).
    candidate_speed_m_s: float = 6.0
    #: Candidates held at most (bounded work whatever the sensor sends; issue 13).
    max_candidates: int = 64
    #: The test of rest (module docstring): enter at this confidence ...
    stationary_confidence: float = 0.99
    #: ... leave at this one (>= the former: hysteresis).
    moving_confidence: float = 0.999
    #: The fastest speed the test may accept as rest (2 kn, below a paddled kayak's 1.3 m/s).
    stationary_test_max_speed_m_s: float = 1.0
    #: The detections the test fits (the last this many seconds of them; at most 64).
    stationary_window_s: float = 15.0
    #: The sensor's coverage (the runtime config's ``[perception]``): field of view centred
    #: on the bow and range. The defaults say "everything": every track counts as in view.
    sensor_fov_deg: float = 360.0
    sensor_range_m: float = math.inf
    #: Bearings this close to the edge of the field of view do not count as in view (the own
    #: heading's error, a sensor's soft edge).
    fov_margin_deg: float = 5.0

    def __post_init__(self) -> None:
        if self.confirm_hits < 1 or self.max_candidates < 1:
            raise ValueError("confirm_hits and max_candidates: must be >= 1")
        for name in (
            "gate_sigmas",
            "confirm_window_s",
            "max_age_s",
            "candidate_speed_m_s",
            "stationary_test_max_speed_m_s",
            "stationary_window_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: must be finite and > 0, got {value!r}")
        if not 0.0 < self.stationary_confidence <= self.moving_confidence < 1.0:
            raise ValueError(
                "stationary_confidence, moving_confidence: must be 0 < stationary <= moving < 1,"
                f" got {self.stationary_confidence!r}, {self.moving_confidence!r}"
            )
        if not 0.0 < self.sensor_fov_deg <= 360.0:
            raise ValueError(f"sensor_fov_deg: must be in (0, 360], got {self.sensor_fov_deg!r}")
        if not self.sensor_range_m > 0.0:  # inf allowed: no range limit known
            raise ValueError(f"sensor_range_m: must be > 0, got {self.sensor_range_m!r}")
        if not (math.isfinite(self.fov_margin_deg) and self.fov_margin_deg >= 0.0):
            raise ValueError(
                f"fov_margin_deg: must be finite and >= 0, got {self.fov_margin_deg!r}"
            )
        if not (math.isfinite(self.uncertainty_sigmas) and self.uncertainty_sigmas >= 0.0):
            raise ValueError(f"uncertainty_sigmas: must be >= 0, got {self.uncertainty_sigmas!r}")


@dataclass(frozen=True)
class PointDetection:
    """What fusion needs of a detection (ENU m, seconds on the tracker's clock)."""

    time_s: float
    x_m: float
    y_m: float
    radius_m: float
    sigma_m: float


@dataclass
class _Candidate:
    hits: list[PointDetection] = field(default_factory=list)

    @property
    def last(self) -> PointDetection:
        return self.hits[-1]


@dataclass
class FusionStats:
    """Counts for the log and the tests."""

    associated: int = 0  # detections folded into an existing track
    associated_ais: int = 0  # ... of which into an AIS track
    confirmed: int = 0  # perception-only tracks created
    rejected: int = 0  # candidates dropped unconfirmed (false alarms, glimpses)
    expired: int = 0  # perception-only tracks removed for age
    kept_out_of_view: int = 0  # stationary tracks kept past max_age_s (out of the coverage)
    merged: int = 0  # perception-only tracks absorbed by an AIS track of the same vessel


class DetectionFusion:
    """Folds perception detections into a :class:`Tracker` beside its AIS tracks."""

    def __init__(self, tracker: Tracker, config: FusionConfig | None = None) -> None:
        self.tracker = tracker
        self.config = config or FusionConfig()
        self.stats = FusionStats()
        self._candidates: list[_Candidate] = []
        self._seen_s: dict[TrackId, float] = {}  # perception-only track -> last detection
        # perception-only track -> (time checked up to, seconds in coverage unseen since then)
        self._missed: dict[TrackId, tuple[float, float]] = {}
        self._kept: set[TrackId] = set()  # tracks counted in ``kept_out_of_view``
        # perception-only track -> its detections of the last stationary_window_s
        self._recent: dict[TrackId, collections.deque[PointDetection]] = {}
        self._motion: dict[TrackId, Motion] = {}  # perception-only track -> its motion
        self._ids = itertools.count(1)

    @property
    def candidates(self) -> int:
        return len(self._candidates)

    def fold(self, detections: Sequence[PointDetection]) -> None:
        """Associate each detection with a track, a candidate, or make it a candidate."""
        cfg = self.config
        gate2 = cfg.gate_sigmas**2
        pairs: list[tuple[float, int, TrackId | int]] = []
        tracks = list(self.tracker)
        for i, d in enumerate(detections):
            for t in tracks:
                dt = d.time_s - t.time_s
                sigma2 = self.tracker.position_variance_m2(t.id, d.time_s) + d.sigma_m**2
                ex, ey = d.x_m - (t.x_m + t.vx_m_s * dt), d.y_m - (t.y_m + t.vy_m_s * dt)
                d2 = (ex * ex + ey * ey) / sigma2
                if d2 <= gate2:
                    pairs.append((d2, i, t.id))
        taken_d: set[int] = set()
        taken_t: set[TrackId] = set()
        for _d2, i, tid in sorted(pairs, key=lambda p: (p[0], p[1], str(p[2]))):
            if i in taken_d or tid in taken_t:
                continue
            taken_d.add(i)
            taken_t.add(tid)
            self._update_track(tid, detections[i])
        for i, d in enumerate(detections):
            if i not in taken_d:
                self._to_candidate(d)

    def _update_track(self, track_id: TrackId, d: PointDetection) -> None:
        track = self.tracker.get(track_id)
        assert track is not None
        perception_only = track.source == PERCEPTION_SOURCE
        radius = self._radius(d) if perception_only else None  # AIS keeps its hull
        self.tracker.ingest(
            EnuObservation(
                track_id, d.time_s, d.x_m, d.y_m, None, None, radius, track.source, d.sigma_m
            )
        )
        self.stats.associated += 1
        if perception_only:
            self._seen_s[track_id] = max(self._seen_s.get(track_id, -math.inf), d.time_s)
            self._missed[track_id] = (self._seen_s[track_id], 0.0)
            self._recent.setdefault(track_id, collections.deque(maxlen=_RECENT_MAX)).append(d)
            self._test_rest(track_id)
        else:
            self.stats.associated_ais += 1

    def _radius(self, d: PointDetection) -> float:
        return d.radius_m + self.config.uncertainty_sigmas * d.sigma_m

    def _to_candidate(self, d: PointDetection) -> None:
        cfg = self.config
        best: tuple[float, _Candidate] | None = None
        for c in self._candidates:
            last = c.last
            dt = abs(d.time_s - last.time_s)
            reach = cfg.candidate_speed_m_s * dt
            sigma2 = last.sigma_m**2 + d.sigma_m**2
            gap = max(0.0, math.hypot(d.x_m - last.x_m, d.y_m - last.y_m) - reach)
            d2 = gap * gap / sigma2
            if d2 <= cfg.gate_sigmas**2 and (best is None or d2 < best[0]):
                best = (d2, c)
        if best is None:
            if len(self._candidates) >= cfg.max_candidates:
                self._candidates.pop(0)  # the oldest goes: bounded, whatever arrives
                self.stats.rejected += 1
            self._candidates.append(_Candidate([d]))
            return
        c = best[1]
        c.hits = [h for h in c.hits if d.time_s - h.time_s <= cfg.confirm_window_s] + [d]
        if len(c.hits) >= cfg.confirm_hits:
            self._candidates.remove(c)
            self._confirm(c)

    def _confirm(self, c: _Candidate) -> None:
        track_id = f"p{next(self._ids)}"
        for h in c.hits:
            self.tracker.ingest(
                EnuObservation(
                    track_id,
                    h.time_s,
                    h.x_m,
                    h.y_m,
                    None,
                    None,
                    self._radius(h),
                    PERCEPTION_SOURCE,
                    h.sigma_m,
                )
            )
        self._seen_s[track_id] = c.last.time_s
        self._missed[track_id] = (c.last.time_s, 0.0)
        self._recent[track_id] = collections.deque(c.hits, maxlen=_RECENT_MAX)
        self._test_rest(track_id)
        self.stats.confirmed += 1

    def _test_rest(self, track_id: TrackId) -> None:
        """The track's motion from its recent detections (module docstring): ``unknown``
        until the test resolves it, then ``stationary`` (marked in the tracker: predicted
        at rest) or ``moving``; ``moving`` becomes ``stationary`` once resolved at rest, and
        ``stationary`` is ``moving`` again when rest is rejected at ``moving_confidence``."""
        cfg = self.config
        recent = self._recent[track_id]
        while recent and recent[-1].time_s - recent[0].time_s > cfg.stationary_window_s:
            recent.popleft()
        v, s_tt = _fitted_velocity(recent)
        d2 = float(v @ v) * s_tt
        was = self._motion.get(track_id, "unknown")
        threshold = _chi2_2dof(cfg.stationary_confidence)
        if was == "stationary":
            now: Motion = "moving" if d2 > _chi2_2dof(cfg.moving_confidence) else was
        elif d2 > threshold:
            now = "moving"
        else:
            # The test's power: a vessel at stationary_test_max_speed_m_s is rejected with
            # probability >= stationary_confidence (v √S_tt - √χ² >= z_p, along its course).
            z_p = statistics.NormalDist().inv_cdf(cfg.stationary_confidence)
            needed = (math.sqrt(threshold) + z_p) / cfg.stationary_test_max_speed_m_s
            now = "stationary" if math.sqrt(s_tt) >= needed else was
        self._motion[track_id] = now
        self.tracker.set_stationary(track_id, now == "stationary")

    def motion(self, track_id: TrackId) -> Motion:
        """What the test has found of a perception-only track; ``moving`` for any other
        (an AIS track carries its course)."""
        return self._motion.get(track_id, "moving")

    def under_way(self, track: Track) -> bool:
        """Whether the planner should take ``track`` for a vessel under way (its velocity, a
        COLREG role): every AIS track, a perception-only one once the test found it moving.
        The others are handed over at rest, as fixed objects (``Vessel.stationary``)."""
        return self.motion(track.id) == "moving"

    def planner_velocity(self, track: Track) -> tuple[float, float]:
        """The velocity the planner is given for ``track``: its own when under way, else 0."""
        if self.under_way(track):
            return track.vx_m_s, track.vy_m_s
        return 0.0, 0.0

    def planner_vessels(self, tracks: Sequence[Track]) -> list[Vessel]:
        """The controller's vessels for ``tracks``: the track id goes along so that the
        COLREG planner keeps each vessel's role by identity; one not known to move goes at
        rest, with no COLREG role."""
        return [
            Vessel(
                t.x_m,
                t.y_m,
                *self.planner_velocity(t),
                t.clearance_radius_m,
                id=t.id,
                stationary=not self.under_way(t),
            )
            for t in tracks
        ]

    def in_coverage(
        self, track_id: TrackId, now_s: float, own_pose: tuple[float, float, float]
    ) -> bool:
        """Whether the sensor should see the track now from ``own_pose`` (ENU x, y, yaw):
        its predicted position, ``gate_sigmas`` of its uncertainty about it, inside the
        field of view (less ``fov_margin_deg``) and the range."""
        cfg = self.config
        track = self.tracker.get(track_id)
        if track is None:
            return False
        t = track.at(now_s)
        sigma = math.sqrt(self.tracker.position_variance_m2(track_id, now_s))
        spread = cfg.gate_sigmas * sigma
        dx, dy = t.x_m - own_pose[0], t.y_m - own_pose[1]
        dist = math.hypot(dx, dy)
        if dist + spread - t.radius_m > cfg.sensor_range_m:
            return False
        if cfg.sensor_fov_deg >= 360.0:
            return True
        if dist <= spread:
            return False  # about on top of the sensor: no bearing to judge it by
        bearing = abs(math.remainder(math.atan2(dy, dx) - own_pose[2], math.tau))
        edge = math.radians(cfg.sensor_fov_deg / 2.0 - cfg.fov_margin_deg)
        return bearing + math.asin(spread / dist) <= edge

    def expire(
        self, now_s: float, own_pose: tuple[float, float, float] | None = None
    ) -> list[TrackId]:
        """Drop candidates older than the confirmation window, perception-only tracks not
        seen for ``max_age_s`` and those an AIS track has come to cover (a vessel seen by
        perception before its first AIS report: one track, the AIS one); returns the tracks
        removed. With the own pose (ENU x, y, yaw) a stationary track counts only the time
        it spent in the sensor's coverage unseen (module docstring); without it, all."""
        cfg = self.config
        merged = self._merge_into_ais(now_s)
        kept = [c for c in self._candidates if now_s - c.last.time_s <= cfg.confirm_window_s]
        self.stats.rejected += len(self._candidates) - len(kept)
        self._candidates = kept
        gone: list[TrackId] = []
        for i, seen_s in self._seen_s.items():
            track = self.tracker.get(i)
            if track is None:
                continue  # pruned by the tracker meanwhile
            if not track.stationary or own_pose is None:
                if now_s - seen_s > cfg.max_age_s:
                    gone.append(i)
                continue
            checked_s, missed_s = self._missed.get(i, (seen_s, 0.0))
            if now_s > checked_s and self.in_coverage(i, now_s, own_pose):
                missed_s += now_s - checked_s
            self._missed[i] = (max(checked_s, now_s), missed_s)
            if missed_s > cfg.max_age_s:
                gone.append(i)
            elif now_s - seen_s > cfg.max_age_s and i not in self._kept:
                self._kept.add(i)
                self.stats.kept_out_of_view += 1
        for i in list(self._seen_s):
            if i in gone or self.tracker.get(i) is None:
                del self._seen_s[i]
                self._missed.pop(i, None)
                self._kept.discard(i)
                self._recent.pop(i, None)
                self._motion.pop(i, None)
        for i in gone:
            self.tracker.remove(i)
        self.stats.expired += len(gone)
        return merged + gone

    def _merge_into_ais(self, now_s: float) -> list[TrackId]:
        gate2 = self.config.gate_sigmas**2
        tracks = [t.at(now_s) for t in self.tracker]
        ais = [t for t in tracks if t.source != PERCEPTION_SOURCE]
        merged: list[TrackId] = []
        for p in (t for t in tracks if t.source == PERCEPTION_SOURCE):
            var_p = self.tracker.position_variance_m2(p.id, now_s)
            for a in ais:
                sigma2 = var_p + self.tracker.position_variance_m2(a.id, now_s)
                if ((p.x_m - a.x_m) ** 2 + (p.y_m - a.y_m) ** 2) / sigma2 <= gate2:
                    merged.append(p.id)
                    break
        for i in merged:
            self.tracker.remove(i)
            self._seen_s.pop(i, None)
            self._missed.pop(i, None)
            self._recent.pop(i, None)
            self._motion.pop(i, None)
        self.stats.merged += len(merged)
        return merged


def _chi2_2dof(confidence: float) -> float:
    """The χ² quantile with 2 degrees of freedom: ``-2 ln(1 - p)`` (its CDF is ``1 - e^(-x/2)``)."""
    return -2.0 * math.log1p(-confidence)


def _fitted_velocity(hits: Sequence[PointDetection]) -> tuple[np.ndarray, float]:
    """Weighted least-squares velocity of ``hits`` (ENU m/s) and ``S_tt = Σ w (t - t̄)²``
    (s²/m²; the velocity's variance per axis is ``1 / S_tt``); ``S_tt`` 0 when the hits
    span no time."""
    if len(hits) < 2:
        return np.zeros(2), 0.0
    t = np.array([h.time_s for h in hits])
    xy = np.array([[h.x_m, h.y_m] for h in hits])
    w = 1.0 / np.array([h.sigma_m for h in hits]) ** 2
    dt = t - float(w @ t) / float(w.sum())
    s_tt = float(w @ (dt * dt))
    if s_tt <= 0.0:
        return np.zeros(2), 0.0
    return (w * dt) @ (xy - (w @ xy) / w.sum()) / s_tt, s_tt
