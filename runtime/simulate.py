"""Closed-loop simulation: the generated MPC against the numpy truth plant.

::

    for each control period:
        plan  = controller.step(state, t, vessels)      # guidance + MPC (generated C)
        state = plant.step(plan.thrust_n, period)       # RK4 sub-steps, thrust lag, current

The plant is the profile's model with quadratic drag, first-order thruster lag and the
scenario's water current; the MPC is told nothing about the current (it has no estimate
here). Obstacles move at constant velocity and are given to the controller exactly.
The run stops when the goal is reached (within tolerance and at rest) or at ``duration_s``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from seadrone.firmware_bridge.plant import Plant

from .controller import Controller, ControllerConfig, Vessel, parse_controller_config
from .metrics import History, result_json, within_goal
from .scenario import Scenario
from .solver import MpcSolver


@dataclass
class SimulationRun:
    scenario: Scenario
    history: History
    result: dict[str, Any]


def vessels_at(scenario: Scenario, t_s: float) -> list[Vessel]:
    out = []
    for o in scenario.obstacles:
        x, y = o.position_at(t_s)
        vx, vy = o.velocity_enu_m_s
        out.append(Vessel(x, y, vx, vy, o.radius_m))
    return out


def controller_config(scenario: Scenario) -> ControllerConfig:
    return parse_controller_config(scenario.controller, scenario.source)


def simulate(
    scenario: Scenario,
    solver: MpcSolver | None = None,
    config: ControllerConfig | None = None,
    backend: str = "ipopt",
) -> SimulationRun:
    cfg = config or controller_config(scenario)
    solver = solver or MpcSolver.load(
        scenario.profile, weights=cfg.weights or None, backend=backend
    )
    solver.reset()
    ctrl = Controller.for_scenario(scenario, solver, cfg)
    plant = Plant(
        scenario.profile, np.array(scenario.start_state), np.array(scenario.current_enu_m_s)
    )
    history = History()
    period = cfg.control_period_s
    steps = int(round(scenario.duration_s / period))
    reached, t_goal = False, None
    for k in range(steps):
        t = k * period
        plan = ctrl.step(plant.state, t, vessels_at(scenario, t))
        ctrl.prepare()
        state = plant.step(plan.thrust_n, period)
        t_next = (k + 1) * period
        cross = ctrl.guidance.progress(state[0], state[1]).cross_track_m
        obs_xy = np.array([o.position_at(t_next) for o in scenario.obstacles]).reshape(-1, 2)
        history.add(
            t_next,
            state,
            plan.thrust_n,
            plan.solve_ms,
            plan.status,
            plan.iterations,
            cross,
            obs_xy,
            plan.fallback_to_ipopt,
        )
        if within_goal(scenario, state) and ctrl.at_rest(state):
            reached, t_goal = True, t_next
            break
    result = result_json(scenario, history, "simulate", reached, t_goal, {"solver": solver.backend})
    return SimulationRun(scenario, history, result)
