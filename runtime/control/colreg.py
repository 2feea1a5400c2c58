"""COLREG planner: the situation towards each vessel -> a reference for the MPC (Rules 8, 13-17).

``out = planner.decide(state, t_s, guidance_ref, guidance, vessels, slots, step_s)`` runs once per
control step, between the guidance (the route reference) and the MPC. It assesses every moving
vessel (``situation.Assessor``: CPA/TCPA, risk, encounter, held roles), decides what the rules
ask of the own ship, and expresses it as a *reference*: an offset track beside the route, the
temporary waypoints of the thesis's architecture. The MPC's soft separation constraints stay
the safety net; the reference is what makes the MPC prefer the COLREG side, without a new term
in the generated OCP (the tracking cost pulls the boat onto the offset track, so the cheapest
way round a vessel is on the side the rules want).

Roles and actions (``role`` is the assessor's held encounter)::

    role                 rule      own action                                     side
    -------------------  --------  ---------------------------------------------  ---------
    crossing_give_way    15, 16    early, substantial alteration; pass astern     starboard
    head_on              14        alteration; pass port to port                  starboard
    overtaking           13        keep well clear, pass on the side away from    away from
                                   the other's course                             its course
    crossing_stand_on    17        keep course and speed (reference on the
                                   route, the vessel is not even deflected
                                   around); act alone once the CPA clearance
                                   falls below the action clearance within
                                   ``stand_on_action_time_s``: never to port      starboard
    overtaken            13, 17    as stand-on; acting turns away from the        away from
                                   overtaker                                      overtaker
    none                 -         no rule role: not made worse ("do no harm"),
                                   deflected around by the planner as before      starboard

An action is a manoeuvre ``(side, approach angle θ, offset d, speed factor f)``: steer ``θ`` off
the route towards ``side`` until the cross-track is ``d``, then run parallel to the route at
``f`` times the route speed. The smallest time loss among candidates that satisfy every vessel wins
(course before speed, as Rule 8(b) prefers a large course alteration). Candidates are judged
by predicting own ship along the manoeuvre and each vessel at constant velocity over
``prediction_horizon_s``. The chosen manoeuvre is latched (hysteresis): it is kept while it still
satisfies every vessel within ``hysteresis_m``, and a new search never comes back towards the
route (the alteration stays readily apparent). When every role is released (the vessel is past
and clear, see ``Assessor``), the boat rejoins the route at ``rejoin_angle_deg``.

Symbols (ENU metres; radians in code, degrees where a name says ``_deg``)::

    symbol  code name           unit   meaning
    ------  ------------------  -----  ---------------------------------------------------------
    s       along_m             m      arc length of own projection onto the route
    c       cross_m             m      cross-track, + to the left (port) of the route direction
    ψ_r     route heading       rad    ENU yaw of the route tangent at s
    θ       approach_deg        deg    alteration from ψ_r while moving to the offset track
    d       offset_m            m      |cross-track| of the offset track; c* = -side·d
    side    side                -      +1 starboard (c* < 0: vessel passes down own port side),
                                       -1 port (the planner module's STARBOARD / PORT)
    f       speed_factor        -      fraction of the route speed on the manoeuvre
    clr     clearance           m      centre distance - own radius - vessel radius
"""

from __future__ import annotations

import enum
import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from seadrone.runtime.control.deflection import PORT, STARBOARD, PlannerConfig, deflect_reference
from seadrone.runtime.control.guidance import RouteGuidance, RouteProgress
from seadrone.runtime.control.situation import (
    Assessment,
    Assessor,
    AssessorConfig,
    Encounter,
    MovingCircle,
    wrap_deg_180,
)
from seadrone.runtime.control.solver import Obstacle

GIVE_WAY_ROLES: frozenset[Encounter] = frozenset({"crossing_give_way", "head_on", "overtaking"})
STAND_ON_ROLES: frozenset[Encounter] = frozenset({"crossing_stand_on", "overtaken"})
# Roles whose manoeuvre the rules put to starboard (Rules 14(a), 15 with 16, 17(c)).
_STARBOARD_ROLES: frozenset[Encounter] = frozenset(
    {"crossing_give_way", "head_on", "crossing_stand_on"}
)


@dataclass(frozen=True)
class ColregConfig:
    """Parameters of ``ColregPlanner`` (defaults sized for a 1.5-2 m/s boat).

    assessor: CPA/risk/sector parameters and the role release distance (``situation``).
    pass_clearance_m: clearance a manoeuvre must give a vessel it acts for (= the risk
        safety distance by default, so that after the action there is no risk left).
    stand_on_action_clearance_m: a stand-on vessel acts alone when the CPA clearance falls
        below max(this, min_separation + ``stand_on_margin_m``) ...
    stand_on_action_time_s: ... no later than this before the CPA (Rule 17(a)(ii), (b)).
    stand_on_margin_m: see ``stand_on_action_clearance_m``.
    approach_angles_deg: course alterations tried (>= 30°: readily apparent, Rule 8(b)).
    offsets_m: offset tracks tried beside the route (the largest is a plain course change).
    speed_factors: fractions of the route speed tried, after every course option at full.
    prediction_horizon_s, prediction_step_s: how far and how finely candidates are judged
        (no further than the own ship's arrival at the goal, but at least min_prediction_s).
    hysteresis_m: a latched manoeuvre is kept while no vessel gets less than required - this.
    harm_tolerance_m: a vessel without an obligation may lose this much of its clearance
        compared with standing on (or must keep ``harm_clearance_m``).
    harm_clearance_m: what a manoeuvre must leave a vessel it has no obligation towards, at
        most (10 m, the rejoin and overtaking clearance and the evaluator's r_min). With the
        20 m pass clearance here, a vessel converging on the offset track at the end of the
        prediction (a same-speed one on a course 15° off the route's, Imazu case 10) pushed
        the manoeuvre out 10 m further at every new search, to 48 m off the route.
    rejoin_angle_deg: approach angle back to the route once every role is released.
    rejoin_clearance_m: ... when the way back keeps every vessel at least this clear, and at
        least the declared separation + ``stand_on_margin_m`` (else the boat runs on parallel
        to the route until it does); going straight in to the goal, the latter (the
        prediction ends on arrival). 10 m: the overtaking clearance, so that a vessel just
        overtaken is cut in ahead of no closer than it was passed (Rule 13).
    overtaking_clearance_m: the clearance an overtaking manoeuvre gives the vessel overtaken
        (Rule 13 asks to keep out of its way and names no distance; at a closing speed of a
        few tenths of a m/s the 20 m pass clearance doubles the time lost). Twice the usual
        declared separation.
    rejoined_m: within this cross-track the route reference is used again.
    approach_lookahead_m: the reference's heading offset is atan2(cross-track gap, this),
        clipped to the approach angle: it eases onto the offset track instead of a corner.
    reference_turn_rate_deg_s: the reference's heading turns no faster than this.
    turning_speed_ratio: at nodes where the reference's heading turns, its speed is at most
        this fraction of the route speed.
    association_gate_m: a vessel without an id is the same as last step's vessel whose
        prediction lies within this distance (the controller's ``Vessel`` has no id).
    slow_start_ratio: below this fraction of the route speed the own ship's heading and
        speed say nothing about its course; it is assessed on its route at route speed
        (except at the route's end, where it is assessed as it moves).
    dead_astern_half_angle_deg: a stand-on vessel acting for an overtaker turns away from
        it, and to starboard when it is within ± this of dead astern (relative bearing 180°).
    goal_settle_s: overtaking near the route's end, the boat goes in to the goal once the way
        in keeps every vessel clear and none comes within ``overtaking_clearance_m`` of the
        goal for this long after the arrival (the stop and the arrival check: the MPC's 10 s
        horizon and the few seconds to come to rest).
    """

    assessor: AssessorConfig = field(default_factory=AssessorConfig)
    pass_clearance_m: float = 20.0
    stand_on_action_clearance_m: float = 10.0
    stand_on_action_time_s: float = 30.0
    stand_on_margin_m: float = 3.0
    approach_angles_deg: tuple[float, ...] = (30.0, 45.0, 60.0, 90.0)
    offsets_m: tuple[float, ...] = (10.0, 15.0, 20.0, 25.0, 30.0, 40.0, 50.0, 60.0, 80.0, 400.0)
    speed_factors: tuple[float, ...] = (1.0, 0.6, 0.3)
    prediction_horizon_s: float = 120.0
    prediction_step_s: float = 1.0
    min_prediction_s: float = 10.0
    hysteresis_m: float = 3.0
    harm_tolerance_m: float = 1.0
    harm_clearance_m: float = 10.0
    rejoin_angle_deg: float = 30.0
    rejoin_clearance_m: float = 10.0
    overtaking_clearance_m: float = 10.0
    rejoined_m: float = 1.0
    approach_lookahead_m: float = 10.0
    reference_turn_rate_deg_s: float = 10.0
    turning_speed_ratio: float = 0.8
    association_gate_m: float = 10.0
    slow_start_ratio: float = 0.5
    dead_astern_half_angle_deg: float = 5.0
    goal_settle_s: float = 20.0

    def __post_init__(self) -> None:
        if not all(0.0 < a <= 90.0 for a in self.approach_angles_deg):
            raise ValueError("approach_angles_deg: each must be in (0, 90]")
        if not all(d > 0.0 for d in self.offsets_m):
            raise ValueError("offsets_m: each must be > 0")
        if not self.speed_factors or not all(0.0 < f <= 1.0 for f in self.speed_factors):
            raise ValueError("speed_factors: each must be in (0, 1]")
        if not 0.0 < self.rejoin_angle_deg <= 90.0:
            raise ValueError("rejoin_angle_deg: must be in (0, 90]")
        for name in ("pass_clearance_m", "stand_on_action_time_s", "prediction_horizon_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: must be > 0")
        if not 0.0 < self.prediction_step_s <= self.prediction_horizon_s:
            raise ValueError("prediction_step_s: must be in (0, prediction_horizon_s]")


# What the planner reads of a vessel (``controller.Vessel``): the assessor's geometry.
VesselLike = MovingCircle


@dataclass(frozen=True)
class _Seen:
    """A vessel with the id the planner gave it (the assessor's ``OtherVessel``)."""

    id: Hashable
    x_m: float
    y_m: float
    vx_m_s: float
    vy_m_s: float
    radius_m: float
    stationary: bool = False  # a fixed object (``controller.Vessel.stationary``): no role


@dataclass(frozen=True)
class Avoidance:
    """An offset track: steer ``approach_deg`` towards ``side`` until |c| = ``offset_m``."""

    side: int  # STARBOARD or PORT
    approach_deg: float
    offset_m: float
    speed_factor: float

    @property
    def target_cross_m(self) -> float:
        return -self.side * self.offset_m  # starboard is to the right: negative cross-track


class ColregAction(enum.StrEnum):
    """What the own ship does towards one vessel (the module docstring's table)."""

    GIVE_WAY = "give_way"  # Rules 14-16: a substantial manoeuvre, early
    STAND_ON = "stand_on"  # Rule 17(a)(i): keep course and speed
    STAND_ON_ACTING = "stand_on_acting"  # Rule 17(a)(ii)/(b): the stand-on vessel acts
    NONE = "none"  # no obligation
    STATIONARY = "stationary"  # not a vessel under way: an obstacle slot only


@dataclass(frozen=True)
class Decision:
    """What the planner decided towards one vessel this step (for logs and tests)."""

    vessel_id: Hashable
    role: Encounter
    action: ColregAction
    side: int  # side the reference passes it on (STARBOARD/PORT), 0 = not deflected
    assessment: Assessment | None


@dataclass(frozen=True)
class ColregOutput:
    reference: np.ndarray  # (N+1, 4): x, y, yaw, u
    decisions: tuple[Decision, ...]
    avoidance: Avoidance | None
    rejoining: bool


@dataclass(frozen=True)
class _Obligation:
    index: int  # into the vessel list
    side: int
    astern: bool  # must pass astern of it (crossing give-way)
    port_to_port: bool  # must have it on own port side at the CPA (head-on)
    tcpa_s: float
    side_fixed: bool = False  # the rules fix the side (see ``ColregPlanner._avoidance_side``)
    overtaking: bool = False  # Rule 13: kept ``overtaking_clearance_m`` clear


class ColregPlanner:
    """Per-vessel roles -> an avoidance manoeuvre -> the MPC reference (module docstring)."""

    def __init__(
        self,
        config: ColregConfig | None = None,
        own_radius_m: float = 0.0,
        min_separation_m: float = 0.0,
        planner: PlannerConfig | None = None,
    ) -> None:
        cfg = config or ColregConfig()
        self.config = replace(cfg, assessor=replace(cfg.assessor, own_radius_m=own_radius_m))
        self.own_radius_m = own_radius_m
        self.min_separation_m = min_separation_m
        self.deflection = planner or PlannerConfig()
        self.assessor = Assessor(self.config.assessor)
        self._avoidance: Avoidance | None = None
        self._obligated: frozenset[Hashable] = frozenset()
        # Sides latched per vessel when first decided, so that a vessel dead ahead or astern
        # (whose side flips with every small yaw) does not flip the manoeuvre: the side we pass
        # a vessel we overtake on, and the side we turn to for a stand-on vessel we act for.
        self._acting: dict[Hashable, int] = {}
        self._overtake_side: dict[Hashable, int] = {}
        self._held: Avoidance | None = None  # see ``decide``: the track kept standing on
        self._rejoining = False
        self._previous: list[tuple[_Seen, float]] = []  # for id association
        self._next_id = 0

    @property
    def stand_on_action_clearance_m(self) -> float:
        cfg = self.config
        return max(cfg.stand_on_action_clearance_m, self.min_separation_m + cfg.stand_on_margin_m)

    # --- ids --------------------------------------------------------------------------

    def _identify(self, vessels: Sequence[VesselLike], t_s: float) -> list[_Seen]:
        """Stable ids: a vessel's own ``id`` if it has one, else nearest predicted match."""
        free = list(self._previous)
        out: list[_Seen] = []
        for v in vessels:
            given = getattr(v, "id", None)
            if given is None:
                best, best_d = None, self.config.association_gate_m
                for i, (p, t_p) in enumerate(free):
                    dt = t_s - t_p
                    d = math.hypot(p.x_m + p.vx_m_s * dt - v.x_m, p.y_m + p.vy_m_s * dt - v.y_m)
                    if d <= best_d:
                        best, best_d = i, d
                if best is None:
                    given = f"v{self._next_id}"
                    self._next_id += 1
                else:
                    given = free.pop(best)[0].id
            fixed = bool(getattr(v, "stationary", False))
            out.append(_Seen(given, v.x_m, v.y_m, v.vx_m_s, v.vy_m_s, v.radius_m, fixed))
        self._previous = [(s, t_s) for s in out]
        return out

    # --- the step ---------------------------------------------------------------------

    def decide(
        self,
        state: np.ndarray,
        t_s: float,
        guidance_ref: np.ndarray,
        guidance: RouteGuidance,
        vessels: Sequence[VesselLike],
        slots: Sequence[Obstacle],
        step_s: float,
    ) -> ColregOutput:
        """The reference for this step (``guidance_ref`` is the route reference, ``slots`` the
        OCP obstacles built from ``vessels`` in the same order)."""
        cfg = self.config
        seen = self._identify(vessels, t_s)
        stationary_speed = cfg.assessor.encounter.stationary_speed_m_s
        # A fixed object (the tracker's stationary test, or slower than a course means) has
        # no rule role: an obstacle slot, kept clear of by the MPC's separation constraint.
        moving = [
            i
            for i, v in enumerate(seen)
            if not v.stationary and math.hypot(v.vx_m_s, v.vy_m_s) >= stationary_speed
        ]
        prog = guidance.progress(float(state[0]), float(state[1]))
        # Plans are judged at the leg's speed, not at the start-up ramp of the reference.
        route_speed = _leg_speed(guidance, prog)
        route_yaw = guidance.point_at(prog.along_m)[2]
        assessed = self.assessor.assess(
            self._assessed_state(
                state, route_yaw, route_speed, prog.remaining_m, guidance, self._rejoining
            ),
            [seen[i] for i in moving],
            t_s,
        )
        by_index = dict(zip(moving, assessed, strict=True))
        # A latched side lasts as long as the role it was decided for (a released role that
        # comes back is a new encounter, decided afresh).
        roles = {a.vessel_id: a.role for a in assessed}
        self._acting = {k: s for k, s in self._acting.items() if roles.get(k) in STAND_ON_ROLES}
        self._overtake_side = {
            k: s for k, s in self._overtake_side.items() if roles.get(k) == "overtaking"
        }
        # Rule 17(c): a vessel crossing from our port side has to keep out of our way, most
        # likely by a turn to starboard; an alteration to port towards it could meet that turn.
        # While one holds that role, every manoeuvre goes to starboard.
        port_stand_on = any(a.role == "crossing_stand_on" and a.side == "port" for a in assessed)

        obligations: list[_Obligation] = []
        decisions: list[Decision] = []
        for i, v in enumerate(seen):
            a = by_index.get(i)
            if a is None:
                decisions.append(Decision(v.id, "none", ColregAction.STATIONARY, STARBOARD, None))
                continue
            action, side = self._action(a, v, route_yaw, port_stand_on)
            decisions.append(Decision(v.id, a.role, action, side, a))
            if action in (ColregAction.GIVE_WAY, ColregAction.STAND_ON_ACTING):
                obligations.append(
                    _Obligation(
                        i,
                        side,
                        astern=a.role == "crossing_give_way",
                        port_to_port=a.role == "head_on",
                        tcpa_s=a.tcpa_s,
                        side_fixed=side == STARBOARD and a.role in _STARBOARD_ROLES,
                        overtaking=a.role == "overtaking",
                    )
                )

        arrived = float(np.max(guidance_ref[:, 3])) <= 0.0 if len(guidance_ref) else True
        n_nodes = len(guidance_ref)
        finishing = (
            bool(obligations)
            and not arrived
            and all(o.overtaking for o in obligations)
            and self._goal_in_reach(prog, guidance, state)
            and self._goal_is_clear(seen, moving, prog, guidance, route_speed)
        )
        if finishing:
            # Rule 13 asks the overtaking vessel to keep out of the way, not to stay on an
            # offset track: where the offset track would end beside the goal (the boat stopped
            # there until the vessel it overtakes had gone by, issue 14), it goes in to the
            # goal as soon as the way in and the stop there keep every vessel clear.
            self._avoidance, self._obligated, self._rejoining = None, frozenset(), False
            ref = _goal_reference(state, guidance, n_nodes, step_s, route_speed)
        elif obligations and not arrived:
            self._rejoining = False
            self._avoidance = self._choose(
                obligations, seen, moving, prog, guidance, route_speed, port_stand_on
            )
            self._obligated = frozenset(seen[o.index].id for o in obligations)
            # Every vessel we act for is passed on the side the manoeuvre takes (the reference is
            # deflected around it on that side too, not on its own preference).
            acted = {seen[o.index].id for o in obligations}
            decisions = [
                replace(d, side=self._avoidance.side) if d.vessel_id in acted else d
                for d in decisions
            ]
            ref = _avoidance_reference(
                self._avoidance, prog, guidance, state, n_nodes, step_s, route_speed, cfg
            )
        else:
            # A stand-on vessel in the own stern sector (one coming up from astern, which keeps
            # clear by Rule 13) does not hold the way back: the rejoin is checked against it
            # below. One anywhere else does (Rule 17(a)(i), and 17(c): the way back is a turn
            # towards the route, to port after a starboard manoeuvre).
            stern = cfg.assessor.encounter.stern_sector_from_deg
            standing_on = any(
                d.action == ColregAction.STAND_ON
                and d.assessment is not None
                and abs(wrap_deg_180(d.assessment.relative_bearing_deg)) <= stern
                for d in decisions
            )
            if self._avoidance is not None:
                self._rejoining = True
                # The manoeuvre's track, kept while we stand on for a vessel (below).
                self._held = self._avoidance
            self._avoidance, self._obligated = None, frozenset()
            ref = guidance_ref
            if self._rejoining and (arrived or abs(prog.cross_track_m) <= cfg.rejoined_m):
                self._rejoining = False
            port_held = self._rejoining and self._port_turn_held(
                prog, [(a, seen[i]) for i, a in by_index.items()], route_yaw
            )
            if not (self._rejoining and (standing_on or port_held)):
                self._held = None
            if self._rejoining and standing_on:
                # Rule 17(a)(i): while we stand on for a vessel, we keep course and speed, so
                # the way back to the route waits: on along the finished manoeuvre's offset
                # track, or parallel to the route where we are if we were already on the way.
                c = prog.cross_track_m
                hold = self._held or Avoidance(
                    PORT if c > 0.0 else STARBOARD, cfg.rejoin_angle_deg, abs(c), 1.0
                )
                ref = _avoidance_reference(
                    hold, prog, guidance, state, n_nodes, step_s, route_speed, cfg
                )
            elif self._rejoining:
                # Back at the rejoin angle; where the rejoin point would lie past the goal,
                # straight to the goal instead (until the guidance's arrival takes over).
                # Either way only once the way back keeps every vessel ``rejoin_clearance_m``
                # clear (Rule 13: no cutting in ahead of a vessel just overtaken before it is
                # safe); until then on, parallel to the route where the boat is.
                run_m = abs(prog.cross_track_m) / math.tan(math.radians(cfg.rejoin_angle_deg))
                goal_m = math.hypot(*(guidance.goal_xy - np.asarray(state[:2], dtype=float)))
                to_goal = prog.remaining_m < run_m + cfg.approach_lookahead_m
                if goal_m < 3.0 * guidance.config.arrival_radius_m:
                    self._rejoining = False
                elif port_held:
                    # Not even straightening up beside the route (a turn to port too): on
                    # along the finished manoeuvre's track.
                    c = prog.cross_track_m
                    hold = self._held or Avoidance(STARBOARD, cfg.rejoin_angle_deg, abs(c), 1.0)
                    ref = _avoidance_reference(
                        hold, prog, guidance, state, n_nodes, step_s, route_speed, cfg
                    )
                elif not self._rejoin_is_clear(seen, moving, prog, guidance, route_speed, to_goal):
                    c = prog.cross_track_m
                    hold = Avoidance(
                        PORT if c > 0.0 else STARBOARD, cfg.rejoin_angle_deg, abs(c), 1.0
                    )
                    ref = _avoidance_reference(
                        hold, prog, guidance, state, n_nodes, step_s, route_speed, cfg
                    )
                elif to_goal:
                    ref = _goal_reference(state, guidance, n_nodes, step_s, route_speed)
                else:
                    rejoin = Avoidance(STARBOARD, cfg.rejoin_angle_deg, 0.0, 1.0)
                    ref = _avoidance_reference(
                        rejoin, prog, guidance, state, n_nodes, step_s, route_speed, cfg
                    )

        # A stand-on vessel is not deflected around: the reference stays on the route (the
        # OCP's constraints still keep the declared separation). Every other one is, on the
        # side its decision says.
        keep = [i for i, d in enumerate(decisions) if d.action != ColregAction.STAND_ON]
        if keep:
            ref = deflect_reference(
                ref,
                [slots[i] for i in keep],
                step_s,
                [decisions[i].side or STARBOARD for i in keep],
                self.deflection,
            )
        return ColregOutput(ref, tuple(decisions), self._avoidance, self._rejoining)

    def _goal_in_reach(
        self, prog: RouteProgress, guidance: RouteGuidance, state: np.ndarray
    ) -> bool:
        """The rejoin at ``rejoin_angle_deg`` would meet the route no earlier than its end: the
        way back is straight in to the goal (the rejoin's ``to_goal``)."""
        cfg = self.config
        run_m = abs(prog.cross_track_m) / math.tan(math.radians(cfg.rejoin_angle_deg))
        goal_m = math.hypot(*(guidance.goal_xy - np.asarray(state[:2], dtype=float)))
        near = goal_m >= 3.0 * guidance.config.arrival_radius_m
        return near and prog.remaining_m < run_m + cfg.approach_lookahead_m

    def _goal_is_clear(
        self,
        seen: list[_Seen],
        moving: list[int],
        prog: RouteProgress,
        guidance: RouteGuidance,
        route_speed: float,
    ) -> bool:
        """Straight in to the goal keeps every moving vessel clear on the way (as the rejoin
        checks it) and while the boat stops there: no vessel comes within the overtaking
        clearance of the goal for ``goal_settle_s`` after the arrival (the MPC would move the
        boat off the goal again, as it did in the overtaking Imazu cases)."""
        cfg = self.config
        if not self._rejoin_is_clear(seen, moving, prog, guidance, route_speed, True):
            return False
        goal_m = math.hypot(prog.remaining_m, prog.cross_track_m)
        t_arrive = goal_m / max(route_speed, 1e-3)
        times = np.arange(t_arrive, t_arrive + cfg.goal_settle_s + 1e-9, cfg.prediction_step_s)
        gx, gy = (float(v) for v in guidance.goal_xy)
        for i in moving:
            v = seen[i]
            d = np.hypot(v.x_m + v.vx_m_s * times - gx, v.y_m + v.vy_m_s * times - gy)
            if float(np.min(d)) - self.own_radius_m - v.radius_m < cfg.overtaking_clearance_m:
                return False
        return True

    def _prediction_times(self, prog: RouteProgress, route_speed: float) -> np.ndarray:
        """Prediction instants: over ``prediction_horizon_s``, but no further than the own ship's
        arrival at the route speed (or ``min_prediction_s``). Predicted on from there, the boat
        would sit at the goal while a vessel bound the same way sails over it, a conflict
        that keeps it from ever going in, though the mission ends on arrival."""
        cfg = self.config
        arrive_s = (prog.remaining_m + abs(prog.cross_track_m)) / max(route_speed, 1e-3)
        horizon = min(cfg.prediction_horizon_s, max(arrive_s, cfg.min_prediction_s))
        return np.arange(0.0, horizon + 1e-9, cfg.prediction_step_s)

    def _port_turn_held(
        self, prog: RouteProgress, assessed: list[tuple[Assessment, _Seen]], route_yaw: float
    ) -> bool:
        """Rule 17(c): the way back from starboard of the route is a turn to port; it waits
        while a crossing vessel (course more than 67.5° off the route's) on the own port side
        is within the release distance (+ 5 m), or any vessel there is still closing within
        twice the release distance or with a CPA inside it (+ 10 m)."""
        if prog.cross_track_m >= 0.0:
            return False  # on the route's port side the way back is to starboard
        release = self.config.assessor.release_distance_m
        for a, v in assessed:
            if a.side != "port":
                continue
            gap = a.range_m - self.own_radius_m
            course = math.atan2(v.vy_m_s, v.vx_m_s)
            crossing = abs(math.remainder(course - route_yaw, 2.0 * math.pi)) > math.radians(67.5)
            if crossing and gap < release + 5.0:
                return True  # a crossing vessel not yet clear, whichever way the range goes
            if a.tcpa_s > 0.0 and (
                gap < 2.0 * release or a.cpa_m - self.own_radius_m < release + 10.0
            ):
                return True
        return False

    def _rejoin_is_clear(
        self,
        seen: list[_Seen],
        moving: list[int],
        prog: RouteProgress,
        guidance: RouteGuidance,
        route_speed: float,
        to_goal: bool,
    ) -> bool:
        """The way back to the route (or straight to the goal) keeps every moving vessel at
        least ``rejoin_clearance_m`` clear over the prediction horizon, or no less clear than
        holding on parallel would (a vessel closing from astern is not waited for)."""
        cfg = self.config
        if not moving:
            return True
        route = _Route(guidance)
        times = self._prediction_times(prog, route_speed)
        c = prog.cross_track_m
        back = Avoidance(STARBOARD, cfg.rejoin_angle_deg, 0.0, 1.0)
        hold = Avoidance(PORT if c > 0.0 else STARBOARD, cfg.rejoin_angle_deg, abs(c), 1.0)
        if to_goal:
            # Straight at the goal: the approach angle that reaches the route at its end.
            angle = math.degrees(math.atan2(abs(c), max(prog.remaining_m, 1e-3)))
            back = Avoidance(STARBOARD, min(max(angle, 1.0), 90.0), 0.0, 1.0)
        xy, _, _ = _predict_candidates(
            [back, hold], prog.along_m, c, route, route_speed, times, back.approach_deg
        )
        clr, _ = _clearances(xy, [seen[i] for i in moving], times, self.own_radius_m)
        close = self.min_separation_m + cfg.stand_on_margin_m
        # Going in to the goal, the prediction ends on arrival: the declared separation (with
        # the margin) is enough then; on the way back to the route, the rejoin clearance.
        need = close if to_goal else max(cfg.rejoin_clearance_m, close)
        ok = (clr[0] >= need) | (clr[0] >= clr[1] - cfg.harm_tolerance_m)
        return bool(np.all(ok))

    def _assessed_state(
        self,
        state: np.ndarray,
        route_yaw: float,
        route_speed: float,
        remaining_m: float,
        guidance: RouteGuidance,
        rejoining: bool = False,
    ) -> np.ndarray:
        """Own state for the assessor: a boat still getting up to speed is judged on its route.

        The same while rejoining (see below). Not at the route's end: a boat that has stopped
        there (beside the goal, say, at the end
        of an offset track) would be judged as sailing on past it at route speed, into risks
        that never end, and a give-way manoeuvre that holds it there.
        """
        s = np.asarray(state, dtype=float).copy()
        route_left = remaining_m > guidance.config.arrival_radius_m
        # On the way back to the route, too: the rejoin resumes the route, and judged from
        # its slant towards the route a vessel just passed astern would look like a new risk
        # (a crossing stand-on vessel on the own quarter) and hold the boat beside the route.
        slow = s[3] < self.config.slow_start_ratio * route_speed
        if route_left and (slow or rejoining):
            s[2], s[3], s[4] = route_yaw, route_speed, 0.0
        return s

    def _action(
        self, a: Assessment, v: _Seen, route_yaw: float, port_stand_on: bool
    ) -> tuple[ColregAction, int]:
        """(action, preferred side) towards one moving vessel with its held role.

        Sides are latched when first decided (see ``__init__``). Rule 13 names no side for
        overtaking, so its side is a preference; with ``port_stand_on`` (Rule 17(c), see
        ``decide``) it is starboard.
        """
        if a.role in ("crossing_give_way", "head_on"):
            return ColregAction.GIVE_WAY, STARBOARD
        if a.role == "overtaking":
            side = self._overtake_side.get(a.vessel_id)
            if side is None:
                side = STARBOARD if port_stand_on else _side_away_from_course(a, v, route_yaw)
                self._overtake_side[a.vessel_id] = side
            return ColregAction.GIVE_WAY, side
        if a.role in STAND_ON_ROLES:
            clearance = a.cpa_m - self.own_radius_m - v.radius_m
            if a.vessel_id not in self._acting and (
                clearance < self.stand_on_action_clearance_m
                and a.tcpa_s <= self.config.stand_on_action_time_s
            ):
                # Rule 17(c): never to port for a vessel on the own port side; an overtaker
                # is turned away from (from one dead astern, to starboard).
                astern = abs(wrap_deg_180(a.relative_bearing_deg - 180.0)) <= (
                    self.config.dead_astern_half_angle_deg
                )
                away = PORT if a.side == "starboard" and not astern else STARBOARD
                side = STARBOARD if a.role == "crossing_stand_on" or port_stand_on else away
                self._acting[a.vessel_id] = side
            if a.vessel_id in self._acting:
                return ColregAction.STAND_ON_ACTING, self._acting[a.vessel_id]
            return ColregAction.STAND_ON, 0
        return ColregAction.NONE, STARBOARD

    # --- choosing a manoeuvre --------------------------------------------------------------

    def _choose(
        self,
        obligations: list[_Obligation],
        seen: list[_Seen],
        moving: list[int],
        prog: RouteProgress,
        guidance: RouteGuidance,
        route_speed: float,
        port_stand_on: bool,
    ) -> Avoidance:
        cfg = self.config
        along_m, cross_m = prog.along_m, prog.cross_track_m
        side, fixed = self._avoidance_side(obligations, port_stand_on)
        ids = frozenset(seen[o.index].id for o in obligations)
        latched = self._avoidance
        if latched is not None and latched.side != side:
            latched = None
        route = _Route(guidance)
        times = self._prediction_times(prog, route_speed)
        others = [seen[i] for i in moving]
        idx_of = {i: k for k, i in enumerate(moving)}

        # What standing on (following the route) would give each vessel: the "do no harm"
        # yardstick for vessels we have no obligation towards.
        stay = Avoidance(STARBOARD, cfg.rejoin_angle_deg, 0.0, 1.0)
        xy0, _, _ = _predict_candidates(
            [stay], along_m, cross_m, route, route_speed, times, cfg.rejoin_angle_deg
        )
        base_clr = _clearances(xy0, others, times, self.own_radius_m)[0][0]

        def evaluate(candidates: list[Avoidance]) -> tuple[np.ndarray, np.ndarray]:
            """Worst margin (m, >= 0 satisfies every vessel) and time-loss cost per manoeuvre."""
            xy, heading, lost = _predict_candidates(
                candidates, along_m, cross_m, route, route_speed, times, cfg.rejoin_angle_deg
            )
            clr, k_min = _clearances(xy, others, times, self.own_radius_m)  # (P, V), (P, V)
            margin = np.full(len(candidates), np.inf)
            obliged = {o.index: o for o in obligations}
            for i in moving:
                j = idx_of[i]
                o = obliged.get(i)
                if o is None:
                    need = np.minimum(cfg.harm_clearance_m, base_clr[j] - cfg.harm_tolerance_m)
                    margin = np.minimum(margin, clr[:, j] - need)
                    continue
                need_j = cfg.overtaking_clearance_m if o.overtaking else cfg.pass_clearance_m
                m = clr[:, j] - need_j
                rows = np.arange(len(candidates))
                p_own = xy[rows, k_min[:, j]]
                p_oth = np.array([seen[i].x_m, seen[i].y_m]) + np.outer(
                    times[k_min[:, j]], [seen[i].vx_m_s, seen[i].vy_m_s]
                )
                if o.astern:
                    behind = (p_own - p_oth) @ np.array([seen[i].vx_m_s, seen[i].vy_m_s]) < 0.0
                    m = np.where(behind, m, np.minimum(m, -cfg.pass_clearance_m))
                if o.port_to_port:
                    h = heading[rows, k_min[:, j]]
                    d = p_oth - p_own
                    on_port = np.cos(h) * d[:, 1] - np.sin(h) * d[:, 0] > 0.0
                    m = np.where(on_port, m, np.minimum(m, -cfg.pass_clearance_m))
                margin = np.minimum(margin, m)
            return margin, lost

        if latched is not None and ids <= self._obligated:
            margin, _ = evaluate([latched])
            if margin[0] >= -cfg.hysteresis_m:
                return latched

        def best(candidates: list[Avoidance]) -> tuple[Avoidance, bool]:
            """The cheapest manoeuvre that satisfies every vessel, else the least bad one."""
            margin, lost = evaluate(candidates)
            ok = margin >= 0.0
            if ok.any():
                # Course before speed (Rule 8(b)): every full-speed manoeuvre ranks first.
                rank = np.array([cfg.speed_factors.index(p.speed_factor) for p in candidates])
                key = np.where(ok, rank * 1e6 + lost, np.inf)
                return candidates[int(np.argmin(key))], True
            return candidates[int(np.argmax(margin))], False

        chosen, satisfied = best(self._candidates(side, cross_m, latched))
        if not satisfied and not fixed:
            # A preferred side only (overtaking, an overtaker): the other side may work.
            other, works = best(self._candidates(-side, cross_m, None))
            if works:
                return other
        return chosen

    def _avoidance_side(
        self, obligations: list[_Obligation], port_stand_on: bool
    ) -> tuple[int, bool]:
        """(side of the manoeuvre, whether the rules fix it).

        Starboard is fixed by a give-way or head-on vessel (Rules 14(a), 15: passing astern of
        a crossing vessel, port to port with a head-on one), by acting for a crossing stand-on
        vessel and while a crossing vessel on the port side has to give way to us (Rule
        17(c)). Otherwise every side is a preference: the manoeuvre under way keeps its side
        (a new vessel does not flip it), and a new one takes the most urgent vessel's.
        """
        if port_stand_on or any(o.side_fixed for o in obligations):
            return STARBOARD, True
        if self._avoidance is not None:
            return self._avoidance.side, False
        return min(obligations, key=lambda o: o.tcpa_s).side, False

    def _candidates(self, side: int, cross_m: float, latched: Avoidance | None) -> list[Avoidance]:
        """Plans on ``side`` that never bring the boat back towards the route."""
        cfg = self.config
        here = max(0.0, -side * cross_m)  # how far the boat is already out on that side
        floor = max(here, latched.offset_m if latched else 0.0)
        offsets = sorted({d for d in cfg.offsets_m if d >= floor} | {floor} - {0.0})
        return [
            Avoidance(side, a, d, f)
            for f in cfg.speed_factors
            for a in cfg.approach_angles_deg
            for d in offsets
        ]


def _leg_speed(guidance: RouteGuidance, prog: RouteProgress) -> float:
    speeds = guidance.leg_speeds_m_s
    return float(speeds[min(prog.leg, len(speeds) - 1)]) if len(speeds) else 0.0


def _side_away_from_course(a: Assessment, v: _Seen, route_yaw: float) -> int:
    """Overtaking: pass on the side away from the other's course (Rule 13 keeps us clear).

    If it is heading across to our port side we pass on its starboard side (it passes down our
    port side: we go to starboard), and vice versa; on a parallel course we pass on the side
    away from where it is, and dead ahead to starboard.
    """
    tx, ty = math.cos(route_yaw), math.sin(route_yaw)
    lateral_v = tx * v.vy_m_s - ty * v.vx_m_s  # + moving to the left of the route
    if abs(lateral_v) > 0.1:
        return STARBOARD if lateral_v > 0.0 else PORT
    return STARBOARD if a.side == "port" or abs(a.relative_bearing_deg % 360.0) < 1.0 else PORT


class _Route:
    """The guidance route as vectorised (s, c) -> (x, y) and tangent heading."""

    def __init__(self, guidance: RouteGuidance) -> None:
        pts = np.asarray(guidance.points, dtype=float)
        d = np.diff(pts, axis=0)
        lengths = np.hypot(d[:, 0], d[:, 1])
        self.points = pts
        self.cum = np.concatenate([[0.0], np.cumsum(lengths)])
        self.tangents = d / np.maximum(lengths, 1e-9)[:, None] if len(d) else np.zeros((0, 2))
        self.length_m = float(self.cum[-1])

    def frame(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Point on the route and unit tangent at arc lengths ``s`` (clamped to the route)."""
        s = np.clip(s, 0.0, self.length_m)
        i = np.clip(np.searchsorted(self.cum, s, side="right") - 1, 0, len(self.tangents) - 1)
        t = self.tangents[i]
        return self.points[i] + (s - self.cum[i])[..., None] * t, t


def _predict_candidates(
    candidates: list[Avoidance],
    along_m: float,
    cross_m: float,
    route: _Route,
    speed_m_s: float,
    times: np.ndarray,
    rejoin_angle_deg: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Own positions (P, T, 2), headings (P, T) and time lost (P,) along each manoeuvre."""
    theta = np.radians([p.approach_deg for p in candidates])[:, None]
    target = np.array([p.target_cross_m for p in candidates])[:, None]
    u = speed_m_s * np.array([p.speed_factor for p in candidates])[:, None]
    gap = target - cross_m
    lateral_rate = np.maximum(u * np.sin(theta), 1e-6)
    t_reach = np.abs(gap) / lateral_rate
    t = times[None, :]
    approach = np.minimum(t, t_reach)
    c = cross_m + np.sign(gap) * lateral_rate * approach
    s = along_m + u * np.cos(theta) * approach + u * np.maximum(t - t_reach, 0.0)
    point, tangent = route.frame(s)
    normal = np.stack([-tangent[..., 1], tangent[..., 0]], axis=-1)
    xy = point + c[..., None] * normal
    route_yaw = np.arctan2(tangent[..., 1], tangent[..., 0])
    heading = route_yaw + np.where(t < t_reach, np.sign(gap) * theta, 0.0)
    # Time lost: progress short of the route at full speed by the horizon, plus getting back
    # from the cross-track reached at the rejoin angle (a detour of |c|(1/sin ρ - 1/tan ρ)).
    rho = math.radians(rejoin_angle_deg)
    back = np.abs(c[:, -1]) * (1.0 / math.sin(rho) - 1.0 / math.tan(rho))
    full = max(speed_m_s, 1e-6)
    lost = (along_m + full * times[-1] - s[:, -1] + back) / full
    return xy, heading, lost


def _clearances(
    xy: np.ndarray, others: list[_Seen], times: np.ndarray, own_radius_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Minimum clearance (P, V) over the horizon and the time index of it (P, V)."""
    if not others:
        return np.full((xy.shape[0], 0), np.inf), np.zeros((xy.shape[0], 0), dtype=int)
    p = np.array([[o.x_m, o.y_m] for o in others])  # (V, 2)
    v = np.array([[o.vx_m_s, o.vy_m_s] for o in others])
    r = np.array([o.radius_m for o in others])
    traj = p[:, None, :] + times[None, :, None] * v[:, None, :]  # (V, T, 2)
    diff = xy[:, None, :, :] - traj[None, :, :, :]  # (P, V, T, 2)
    dist = np.hypot(diff[..., 0], diff[..., 1]) - own_radius_m - r[None, :, None]
    # Once a prediction has come to rest at the route's end the mission is over: what a vessel
    # does near the goal after that is not the manoeuvre's concern.
    step = np.hypot(*np.moveaxis(np.diff(xy, axis=1), -1, 0))  # (P, T-1)
    done = np.concatenate([np.zeros((xy.shape[0], 1), dtype=bool), step < 1e-9], axis=1)
    dist = np.where(done[:, None, :], np.inf, dist)
    k = np.argmin(dist, axis=2)
    return np.take_along_axis(dist, k[..., None], axis=2)[..., 0], k


def _avoidance_reference(
    manoeuvre: Avoidance,
    prog: RouteProgress,
    guidance: RouteGuidance,
    state: np.ndarray,
    n_nodes: int,
    step_s: float,
    route_speed_m_s: float,
    config: ColregConfig,
) -> np.ndarray:
    """The horizon reference along a manoeuvre, as a smooth path the boat can follow.

    The heading offset α from the route tangent starts at the boat's own and turns at most
    ``reference_turn_rate_deg_s`` towards α* = atan2(c* - c, ``approach_lookahead_m``)
    clipped to ± θ, so the reference bends from where the boat is pointing onto the offset
    track without a corner the MPC would overshoot. Node speeds are the manoeuvre's fraction of the
    route speed, capped by the guidance's stop at the goal; they do not start from the boat's
    own speed (a reference that follows a boat slowed by its turn would stall it).
    """
    route = _Route(guidance)
    s, c = prog.along_m, prog.cross_track_m
    theta = math.radians(manoeuvre.approach_deg)
    target = manoeuvre.target_cross_m
    max_turn = math.radians(config.reference_turn_rate_deg_s) * step_s
    route_yaw = guidance.point_at(s)[2]
    alpha = math.remainder(float(state[2]) - route_yaw, 2.0 * math.pi)
    alpha = min(max(alpha, -math.pi / 2), math.pi / 2)  # never a reference running backwards
    ref = np.zeros((n_nodes, 4))
    sc = np.zeros((n_nodes, 2))
    alphas = np.zeros(n_nodes)
    speeds = np.zeros(n_nodes)
    for k in range(n_nodes):
        v = min(manoeuvre.speed_factor * route_speed_m_s, guidance.speed_at(s))
        wanted = min(max(math.atan2(target - c, config.approach_lookahead_m), -theta), theta)
        turn = min(max(wanted - alpha, -max_turn), max_turn)
        if abs(turn) > 0.5 * max_turn:
            # Turning needs thrust in hand: near full speed the boat cannot make the turn
            # (one thruster must give way) and the MPC then prefers not to turn at all.
            v = min(v, config.turning_speed_ratio * route_speed_m_s)
        alpha += turn
        sc[k], alphas[k], speeds[k] = (s, c), alpha, v
        s += v * math.cos(alpha) * step_s
        c += v * math.sin(alpha) * step_s
    point, tangent = route.frame(sc[:, 0])
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=-1)
    ref[:, :2] = point + sc[:, 1:2] * normal
    ref[:, 2] = np.arctan2(tangent[:, 1], tangent[:, 0]) + alphas
    ref[:, 3] = speeds
    return ref


def _goal_reference(
    state: np.ndarray, guidance: RouteGuidance, n_nodes: int, step_s: float, speed_m_s: float
) -> np.ndarray:
    """Straight to the goal at the route speed, slowing as the guidance would near it."""
    gx, gy = (float(v) for v in guidance.goal_xy)
    p = np.array([float(state[0]), float(state[1])])
    ref = np.zeros((n_nodes, 4))
    for k in range(n_nodes):
        d = math.hypot(gx - p[0], gy - p[1])
        yaw = math.atan2(gy - p[1], gx - p[0]) if d > 1e-6 else float(state[2])
        v = min(speed_m_s, math.sqrt(2.0 * guidance.config.decel_m_s2 * d))
        ref[k] = (p[0], p[1], yaw, v)
        p = p + min(v * step_s, d) * np.array([math.cos(yaw), math.sin(yaw)])
    return ref


@dataclass(frozen=True)
class ColregCheckConfig:
    """Thresholds of the COLREG checks on a recorded run (``metrics.result_json``).

    apparent_alteration_deg: an alteration (own heading minus the route's, + to port) counts
        once its size reaches this; the first such one must be to starboard.
    course_tolerance_deg: "course kept" while the alteration stays within ± this ...
    speed_keep_ratio: ... and the surge speed at or above this fraction of the route speed.
    port_turn_tolerance_deg: an alteration to port beyond this is a port turn.
    The stand-on action trigger is ``ColregConfig``'s (same clearance and time).
    """

    apparent_alteration_deg: float = 15.0
    course_tolerance_deg: float = 10.0
    speed_keep_ratio: float = 0.8
    port_turn_tolerance_deg: float = 10.0
    planner: ColregConfig = field(default_factory=ColregConfig)
