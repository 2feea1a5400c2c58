"""The comparison baseline: line-of-sight waypoint navigation with heading and speed PIDs.

This is the "simple waypoint navigation a user has today" (an ArduPilot-style autopilot),
run on the same truth plant and the same route as the MPC so that ``seadrone bench`` can put
the two side by side. It is tuned to be a good controller of its kind, not a strawman.

Guidance: lookahead-based LOS (Fossen 2011, ch. 10.3.2). On a straight leg with path angle
``pi_p`` and cross-track error ``e`` (positive to the left, as in
``runtime/control/guidance.py``) the desired course is ``chi_d = pi_p - atan(e / Delta)``;
that is exactly the bearing from the boat
to the point ``Delta`` ahead of its projection on the path, which is how it is computed here
(``RouteGuidance.point_at(along + Delta)``), so at a waypoint the aim point moves round the
corner on its own and no separate switching circle is needed.

A plain LOS that steers heading sits downstream of the path in a cross current. Two
standard remedies are implemented: integral LOS (Fossen 2011, eq. 10.80; Borhaug et al.
2008), on by default, which shifts the aim point across the path by ``kappa y_int`` with
``y_int_dot = Delta e / (Delta^2 + (e + kappa y_int)^2)`` (reset at each new leg), and
course control, off by default, which subtracts the measured crab angle ``beta`` (course
over ground minus heading from GNSS, learnt on straight running only) from the course.

Control and allocation::

    symbol    code name                 unit       meaning
    --------  ------------------------  ---------  --------------------------------------
    Delta     lookahead_m               m          LOS lookahead distance
    chi_d     course_d                  rad        desired course (ENU)
    kappa     los_integral_gain         -          integral-LOS gain
    y_int     _los_int_m                m          integral-LOS state
    beta      crab_rad                  rad        course over ground - heading, filtered
    psi_d     yaw_d                     rad        desired heading = chi_d (- beta)
    e_psi     wrap(psi_d - psi)         rad        heading error, wrapped to [-pi, pi]
    N         yaw moment                N m        Kp_psi e_psi + Ki_psi int(e_psi) - Kd_psi r
    U_d       speed_setpoint_m_s        m/s        route speed (guidance speed profile: leg
                                                   speed, slower in corners, 0 at the goal),
                                                   rate-limited by accel_m_s2
    X         surge force               N          X_ff(U_d) + Kp_U e_U + Ki_U int(e_U),
                                                   e_U = U_d - ground speed along the bow
    X_ff      feed-forward              N          the profile's drag at U_d (what holds
                                                   that speed in still water)
    d_p       profile.arm_m             m          thruster arm
    T_port    (X - N / d_p) / 2         N          port thrust
    T_stbd    (X + N / d_p) / 2         N          starboard thrust

Saturation gives steering priority (a skid-steer mixer's usual choice): ``N`` is first cut
to what differential thrust can make, then ``X`` to what is left so both thrusters stay within
the profile's limits. Anti-windup is conditional integration: an integrator does not grow
while its channel is saturated in the direction of its error.

Gains (wamv, see :class:`BaselineConfig`): the yaw loop ``m33 psi'' + (N_r + Kd) psi' + Kp psi``
is placed at a natural frequency of 1.5 rad/s, damping 0.9 (Kp = m33 w^2 = 1000 N m/rad,
Kd = 2 zeta w m33 - N_r = 800 N m s/rad), well inside the path-convergence time
``Delta / U`` = 3.3 s; a 1 rad/s loop (450, 400) was 0.1-0.3 m worse on every path. The
speed loop's proportional gain is about the surge damping slope at 1.5 m/s, the integral
removes what the feed-forward gets wrong (ground vs water speed in a current). ``Delta``
(4-8 m) and ``kappa`` (0-0.6) were swept on the lawn-mower and sharp-turn scenarios with and
without current; 5 m and 0.2 were best overall.

``simulate_baseline(scenario)`` runs it against
:class:`~seadrone.firmware_bridge.vessel.plant.Plant` exactly as
``runtime/evaluation/simulate.py`` runs the MPC (same period, same exact measurements) and
scores both the same way with :func:`path_following_metrics`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from seadrone.firmware_bridge.vessel.plant import Plant, vessel_derivatives
from seadrone.firmware_bridge.vessel.profile import VesselProfile
from seadrone.runtime.control.controller import parse_controller_config
from seadrone.runtime.control.estimator import NavMeasurement
from seadrone.runtime.control.guidance import GuidanceConfig, RouteGuidance
from seadrone.runtime.evaluation.results import History, result_json
from seadrone.runtime.evaluation.scenario import Scenario
from seadrone.runtime.evaluation.simulate import ground_measurement


@dataclass(frozen=True)
class PidGains:
    """``out = kp e + ki int(e) - kd y_dot`` (derivative on the measurement, so a setpoint
    jump at a waypoint gives no derivative kick); ``integral_limit`` bounds ``ki int(e)``."""

    kp: float
    ki: float
    kd: float = 0.0
    integral_limit: float = math.inf


@dataclass(frozen=True)
class BaselineConfig:
    """Settings of :class:`LosBaseline` (defaults tuned on the wamv profile).

    control_period_s: loop period (the MPC's).
    lookahead_m: LOS lookahead ``Delta`` (Fossen suggests 1.5-5 boat lengths; 4.9 m boat).
    los_integral_gain: kappa of integral LOS (0 = plain lookahead LOS). 0.2: plain LOS
        is a little tighter in still water (0.35 vs 0.53 m mean on the lawn-mower's legs)
        but sits 1 m downstream in the 0.3 m/s current; 0.2 keeps both near 0.55 m.
    heading: yaw-moment PID on the wrapped heading error, N m per rad (kd: N m s / rad).
    speed: surge-force PID on the error of the ground speed along the bow, N per m/s
        (ki: N per m).
    speed_feedforward: add the profile's drag at the speed setpoint to the surge force.
    crab_compensation: steer heading = course - measured crab angle (course control).
        Off by default: integral LOS does the same job better on this hull (measured:
        sharp turn in current 0.90 vs 1.05 m mean, lawn-mower similar).
    crab_time_constant_s: low-pass time constant of the measured crab angle.
    crab_min_speed_m_s: below this ground speed the crab angle is not updated (the GNSS
        course is noise at walking pace).
    crab_limit_deg: the crab angle used is clipped to +- this.
    crab_max_yaw_rate_deg_s: the crab angle is only learnt while the yaw rate is below this
        (steady running; in turns the sideslip is the hull skidding, not the current).
    approach_speed_min_m_s: floor of the speed setpoint until arrival (the route's speed
        profile is 0 at the goal; the navigator must still get inside its arrival radius).
    guidance_config: the route's path and speed profile (corner fillets, speeds, accel_m_s2
        for the setpoint's rate limit, arrival_radius_m: the run ends, thrust neutral,
        within this of the last waypoint). The MPC's guidance takes the same settings from
        the scenario's ``[controller]``, so both controllers fly the same path at the same
        speed (:func:`simulate_baseline` passes them on).
    """

    control_period_s: float = 0.1
    lookahead_m: float = 5.0
    los_integral_gain: float = 0.2
    heading: PidGains = field(
        default_factory=lambda: PidGains(kp=1000.0, ki=50.0, kd=800.0, integral_limit=80.0)
    )
    speed: PidGains = field(
        default_factory=lambda: PidGains(kp=250.0, ki=60.0, integral_limit=150.0)
    )
    speed_feedforward: bool = True
    crab_compensation: bool = False
    crab_time_constant_s: float = 5.0
    crab_min_speed_m_s: float = 0.5
    crab_limit_deg: float = 35.0
    crab_max_yaw_rate_deg_s: float = 3.0
    approach_speed_min_m_s: float = 0.3
    guidance_config: GuidanceConfig = field(default_factory=GuidanceConfig)

    def guidance(self) -> GuidanceConfig:
        return self.guidance_config


@dataclass(frozen=True)
class BaselineCommand:
    """One step's output: thrust [port, starboard] N and what it was aiming at."""

    thrust_n: np.ndarray
    yaw_d_rad: float
    course_d_rad: float
    speed_setpoint_m_s: float
    cross_track_m: float
    along_m: float
    arrived: bool


def route_guidance(scenario: Scenario, config: GuidanceConfig) -> RouteGuidance:
    """The route as the MPC's controller builds it (start -> waypoints -> goal)."""
    wps = [(w.x_m, w.y_m, w.speed_m_s) for w in scenario.waypoints]
    return RouteGuidance.from_goal(
        (scenario.start_state[0], scenario.start_state[1]), wps, scenario.goal.yaw_rad, config
    )


@dataclass
class LosBaseline:
    """LOS guidance + heading/speed PID + two-thruster allocation (module docstring)."""

    guidance: RouteGuidance
    profile: VesselProfile
    config: BaselineConfig = field(default_factory=BaselineConfig)
    _heading_int: float = 0.0  # ki * integral of the heading error, N m
    _speed_int: float = 0.0  # ki * integral of the speed error, N
    _speed_sp_m_s: float = 0.0
    _crab_rad: float = 0.0
    _los_int_m: float = 0.0  # y_int of integral LOS, m
    _leg: int = 0
    _last_t_s: float | None = None

    @classmethod
    def for_scenario(cls, scenario: Scenario, config: BaselineConfig) -> LosBaseline:
        return cls(route_guidance(scenario, config.guidance()), scenario.profile, config)

    def _drag_n(self, speed_m_s: float) -> float:
        """Surge force that holds ``speed_m_s`` through still water: the model's own
        damping, read from ``vessel_derivatives`` rather than re-derived here."""
        state = np.array([0.0, 0.0, 0.0, speed_m_s, 0.0, 0.0])
        u_dot = vessel_derivatives(state, np.zeros(2), self.profile, np.zeros(2))[3]
        return float(-self.profile.m11_kg * u_dot)

    def _allocate(self, surge_n: float, yaw_moment_n_m: float) -> tuple[np.ndarray, bool, bool]:
        lo, hi = self.profile.thrust_limits_n
        arm = self.profile.arm_m
        n_max = arm * (hi - lo)
        yaw = min(max(yaw_moment_n_m, -n_max), n_max)
        yaw_sat = yaw != yaw_moment_n_m
        diff = abs(yaw) / arm  # |T_s - T_p|
        x_lo, x_hi = 2.0 * lo + diff, 2.0 * hi - diff
        surge = min(max(surge_n, x_lo), x_hi)
        surge_sat = surge != surge_n
        port = 0.5 * (surge - yaw / arm)
        starboard = 0.5 * (surge + yaw / arm)
        thrust = np.clip(np.array([port, starboard]), lo, hi)  # rounding only
        return thrust, surge_sat, yaw_sat

    def step(self, m: NavMeasurement) -> BaselineCommand:
        """One control step from what the boat measures (position, yaw, yaw rate, GNSS
        velocity over ground). Non-finite input gives neutral thrust (and no integration)."""
        cfg = self.config
        route_cfg = cfg.guidance_config
        if not m.finite() or not m.has_velocity():
            return BaselineCommand(np.zeros(2), math.nan, math.nan, 0.0, math.nan, math.nan, False)
        dt = cfg.control_period_s if self._last_t_s is None else m.t_s - self._last_t_s
        dt = min(max(dt, 0.0), 1.0)  # a long outage must not dump a second of integral
        self._last_t_s = m.t_s
        vge, vgn = float(m.ground_ve_m_s or 0.0), float(m.ground_vn_m_s or 0.0)
        sog = math.hypot(vge, vgn)
        # guidance.reference advances the route progress (monotone, as for the MPC); only
        # its side effect and the arrival latch are used, the node itself is ignored.
        self.guidance.reference(np.array([m.x_m, m.y_m, m.yaw_rad, sog, 0.0, 0.0]), 0, dt)
        prog = self.guidance.progress(m.x_m, m.y_m)
        gx, gy = self.guidance.goal_xy
        # Near the goal in space *and* along the route: a loop that ends where it starts
        # (the figure of eight) has not arrived at its start.
        arrived = (
            math.hypot(gx - m.x_m, gy - m.y_m) <= route_cfg.arrival_radius_m
            and prog.remaining_m <= route_cfg.arrival_radius_m
        )
        if arrived:
            return BaselineCommand(
                np.zeros(2), m.yaw_rad, m.yaw_rad, 0.0, prog.cross_track_m, prog.along_m, True
            )

        # LOS: aim at the route point Delta ahead of the projection.
        if prog.remaining_m > cfg.lookahead_m:
            ax, ay, _ = self.guidance.point_at(prog.along_m + cfg.lookahead_m)
        else:
            # Near the end aim past the goal along the last leg, so the aim point never
            # comes closer than Delta (the LOS law's gain would grow without bound).
            _, _, hd = self.guidance.point_at(self.guidance.length_m)
            extra = cfg.lookahead_m - prog.remaining_m
            ax, ay = gx + extra * math.cos(hd), gy + extra * math.sin(hd)
        # Integral LOS (Fossen 2011, eq. 10.80; Borhaug et al. 2008): the aim point is moved
        # across the path by kappa * y_int, which settles where the current's push is
        # balanced; the update's denominator stops it winding up while e is large.
        e = prog.cross_track_m
        if prog.route_leg != self._leg:
            # A new leg has a new cross-track direction: what was learnt against the current
            # on the old one points the wrong way here. (The route's leg, switching in the
            # middle of a fillet, not the path segment, which changes at every chord.)
            self._leg, self._los_int_m = prog.route_leg, 0.0
        if cfg.los_integral_gain > 0.0:
            shifted = e + cfg.los_integral_gain * self._los_int_m
            self._los_int_m += dt * cfg.lookahead_m * e / (cfg.lookahead_m**2 + shifted**2)
        _, _, path_hd = self.guidance.point_at(prog.along_m)
        offset = cfg.los_integral_gain * self._los_int_m
        ax -= offset * -math.sin(path_hd)
        ay -= offset * math.cos(path_hd)
        course_d = math.atan2(ay - m.y_m, ax - m.x_m)

        # The crab angle is learnt on steady straight running only: in a turn this hull
        # skids (low sway damping) and feeding that sideslip back into the heading command
        # makes the yaw loop oscillate; what is wanted is the steady drift due to current.
        steady = abs(m.yaw_rate_rad_s) <= math.radians(cfg.crab_max_yaw_rate_deg_s)
        if cfg.crab_compensation and sog >= cfg.crab_min_speed_m_s and steady:
            crab_now = math.remainder(math.atan2(vgn, vge) - m.yaw_rad, 2.0 * math.pi)
            limit = math.radians(cfg.crab_limit_deg)
            crab_now = min(max(crab_now, -limit), limit)
            w = 1.0 - math.exp(-dt / cfg.crab_time_constant_s)
            self._crab_rad += w * (crab_now - self._crab_rad)
        yaw_d = course_d - (self._crab_rad if cfg.crab_compensation else 0.0)
        e_yaw = math.remainder(yaw_d - m.yaw_rad, 2.0 * math.pi)

        # The speed profile stops at the goal; a waypoint navigator keeps creeping until it
        # is inside its arrival radius, so the setpoint never drops below the approach speed.
        target = max(self.guidance.speed_at(prog.along_m), cfg.approach_speed_min_m_s)
        self._speed_sp_m_s = min(target, self._speed_sp_m_s + route_cfg.accel_m_s2 * dt)
        # Speed over ground along the bow (signed), not |v_g|: a boat pushed backwards must
        # read as slower than the setpoint, never as faster.
        speed_fwd = vge * math.cos(m.yaw_rad) + vgn * math.sin(m.yaw_rad)
        e_speed = self._speed_sp_m_s - speed_fwd

        hg, sg = cfg.heading, cfg.speed
        yaw_moment = hg.kp * e_yaw + self._heading_int - hg.kd * m.yaw_rate_rad_s
        ff = self._drag_n(self._speed_sp_m_s) if cfg.speed_feedforward else 0.0
        surge = ff + sg.kp * e_speed + self._speed_int
        thrust, surge_sat, yaw_sat = self._allocate(surge, yaw_moment)

        # Conditional integration: freeze an integrator whose channel is saturated in the
        # direction its error would push it.
        if not (yaw_sat and e_yaw * yaw_moment > 0.0):
            self._heading_int = _clip(self._heading_int + hg.ki * e_yaw * dt, hg.integral_limit)
        if not (surge_sat and e_speed * (surge - ff) > 0.0):
            self._speed_int = _clip(self._speed_int + sg.ki * e_speed * dt, sg.integral_limit)
        return BaselineCommand(
            thrust, yaw_d, course_d, self._speed_sp_m_s, prog.cross_track_m, prog.along_m, False
        )


def _clip(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)


def measure(state: np.ndarray, current_enu_m_s: Sequence[float], t_s: float) -> NavMeasurement:
    """What an exact GNSS + compass would report for a plant state (as ``simulate`` has it)."""
    return ground_measurement(t_s, state, np.asarray(current_enu_m_s, dtype=float))


def _turn_spans_m(guidance: RouteGuidance, min_turn_deg: float) -> list[tuple[float, float]]:
    """Path arc lengths (start, end) of every turn of at least ``min_turn_deg``: a fillet's
    arc, or the vertex of a corner left sharp."""
    return [
        (c.start_m, c.end_m)
        for c in guidance.path.corners
        if math.degrees(abs(c.turn_rad)) >= min_turn_deg
    ]


def _route_distance_m(route_xy: np.ndarray, route_leg: int, x_m: float, y_m: float) -> float:
    """Distance from the route as given (its polyline, corners sharp), over the legs before,
    at and after ``route_leg`` (not the whole route: a figure of eight crosses itself)."""
    lo, hi = max(route_leg - 1, 0), min(route_leg + 2, len(route_xy) - 1)
    a, ab = route_xy[lo:hi], np.diff(route_xy[lo : hi + 1], axis=0)
    rel = np.array([x_m, y_m]) - a
    t = np.clip(np.einsum("ij,ij->i", rel, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    gap = rel - t[:, None] * ab
    return float(np.min(np.hypot(gap[:, 0], gap[:, 1])))


def path_following_metrics(
    scenario: Scenario,
    history: History,
    guidance_config: GuidanceConfig | None = None,
    corner_margin_m: float = 10.0,
    corner_min_turn_deg: float = 20.0,
) -> dict[str, Any]:
    """Cross-track and speed figures of a run, the same way for any controller.

    The recorded states are replayed through a fresh ``RouteGuidance`` of the scenario's
    route (``reference`` to advance the progress exactly as the controller loop does, then
    ``progress`` for the cross-track error), so the MPC's ``History`` and the baseline's are
    scored by the same code. ``guidance_config`` defaults to the scenario's ``[controller]``
    settings, which is what ``simulate`` and :func:`simulate_baseline` fly.

    Cross-track error is measured against the *path*, the route with its corners rounded,
    which is what both controllers are asked to follow. On a survey the legs are the survey
    and the turns are between them: on a straight leg the path is the route's own line, so
    the straight-leg figures are the distance from the survey line; in a turn, the distance
    from the route as given would mostly measure the fillet the guidance chose, not how
    well the boat follows it. That distance is reported too, as ``max_route_deviation_m``
    (the furthest the boat was from the route's polyline, corners sharp: the fillets' cut
    plus the tracking error).

    A sample is on a *straight leg* when its progress is more than ``corner_margin_m`` from
    every turn of ``corner_min_turn_deg`` or more (a fillet's arc, or a sharp corner's
    vertex; a gently curved polyline such as the figure of eight is straight throughout),
    and it is not in the final ``corner_margin_m`` (the stop).

    Keys: mean_cross_track_m, max_cross_track_m (all samples); mean_cross_track_straight_m,
    max_cross_track_straight_m; mean_speed_straight_m_s (through the water, u) and
    mean_speed_over_ground_straight_m_s; straight_fraction; max_route_deviation_m.
    """
    cfg = guidance_config or scenario_guidance_config(scenario)
    guidance = route_guidance(scenario, cfg)
    turns = _turn_spans_m(guidance, corner_min_turn_deg)
    cur = scenario.current_enu_m_s
    cross, deviation, straight, speed_u, speed_g = [], [], [], [], []
    for st in history.states:
        x, y = float(st[0]), float(st[1])
        guidance.reference(st, 0, 0.0)  # advances the progress; its one node is not used
        prog = guidance.progress(x, y)
        cross.append(abs(prog.cross_track_m))
        deviation.append(_route_distance_m(guidance.route_points, prog.route_leg, x, y))
        on_leg = prog.remaining_m > corner_margin_m and all(
            prog.along_m < start - corner_margin_m or prog.along_m > end + corner_margin_m
            for start, end in turns
        )
        straight.append(on_leg)
        m = measure(st, cur, 0.0)
        speed_u.append(float(st[3]))
        speed_g.append(math.hypot(float(m.ground_ve_m_s or 0.0), float(m.ground_vn_m_s or 0.0)))
    a = np.array(cross)
    mask = np.array(straight, dtype=bool)

    def _r(values: np.ndarray, fn: Any) -> float | None:
        return round(float(fn(values)), 3) if len(values) else None

    return {
        "mean_cross_track_m": _r(a, np.mean),
        "max_cross_track_m": _r(a, np.max),
        "mean_cross_track_straight_m": _r(a[mask], np.mean) if len(a) else None,
        "max_cross_track_straight_m": _r(a[mask], np.max) if len(a) else None,
        "mean_speed_straight_m_s": _r(np.array(speed_u)[mask], np.mean) if len(a) else None,
        "mean_speed_over_ground_straight_m_s": (
            _r(np.array(speed_g)[mask], np.mean) if len(a) else None
        ),
        "straight_fraction": round(float(mask.mean()), 3) if len(a) else 0.0,
        "max_route_deviation_m": _r(np.array(deviation), np.max),
    }


def simulate_baseline(scenario: Scenario, config: BaselineConfig | None = None) -> dict[str, Any]:
    """Run the LOS baseline on the scenario's truth plant; return the result dict.

    The result has the keys of ``runtime/metrics.result_json`` (mode ``"baseline"``;
    ``solve_ms`` is the controller's own compute time, ``solver_failures`` 0) plus those of
    :func:`path_following_metrics` and ``time_s`` (time to arrival, or the duration).
    ``reached`` is the waypoint navigator's own notion: within ``arrival_radius_m`` of the
    last waypoint (it has no pose keeping to settle within the MPC's 0.5 m at rest).
    Obstacles are ignored: the baseline has no collision avoidance. Without ``config`` the
    defaults are used with the scenario's guidance settings (the MPC's path and speeds).
    """
    cfg = config or BaselineConfig(guidance_config=scenario_guidance_config(scenario))
    ctrl = LosBaseline.for_scenario(scenario, cfg)
    plant = Plant(
        scenario.profile, np.array(scenario.start_state), np.array(scenario.current_enu_m_s)
    )
    history = History()
    period = cfg.control_period_s
    steps = int(round(scenario.duration_s / period))
    reached, t_goal = False, None
    for k in range(steps):
        t = k * period
        t0 = time.perf_counter()
        cmd = ctrl.step(measure(plant.state, scenario.current_enu_m_s, t))
        compute_ms = 1e3 * (time.perf_counter() - t0)
        if cmd.arrived:
            reached, t_goal = True, t
            break
        state = plant.step(cmd.thrust_n, period)
        t_next = (k + 1) * period
        cross = ctrl.guidance.progress(state[0], state[1]).cross_track_m
        # Obstacles are recorded (for the separation figures) but not avoided.
        obs_xy = np.array([o.position_at(t_next) for o in scenario.obstacles]).reshape(-1, 2)
        history.add(t_next, state, cmd.thrust_n, compute_ms, "pid", 0, cross, obs_xy)
    extra: dict[str, Any] = {"solver_failures": 0}
    extra.update(path_following_metrics(scenario, history, cfg.guidance()))
    extra["time_s"] = round(t_goal if t_goal is not None else steps * period, 2)
    # The baseline's own metrics (``extra``) ride on the result JSON: a plain dict.
    return dict(result_json(scenario, history, "baseline", reached, t_goal, extra))


def scenario_guidance_config(scenario: Scenario) -> GuidanceConfig:
    """The guidance settings a scenario's ``[controller]`` gives (what ``simulate`` flies)."""
    return parse_controller_config(scenario.controller, scenario.source).guidance()
