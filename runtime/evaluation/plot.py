"""A figure like the thesis's: path with obstacles and clearance circles, heading, thrusts.

matplotlib is an optional extra (``pip install seadrone-mpc[plot]``); without it ``--plot``
fails with a clear message and nothing else is affected.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from seadrone.firmware_bridge.vessel.settings import atomic_path
from seadrone.runtime.evaluation.results import History
from seadrone.runtime.evaluation.scenario import Scenario


class PlotUnavailable(RuntimeError):
    pass


def plot_run(scenario: Scenario, history: History, path: str | Path, title: str = "") -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise PlotUnavailable("--plot needs matplotlib: pip install 'seadrone-mpc[plot]'") from None
    states = np.array(history.states) if history.states else np.array([scenario.start_state])
    t = np.array(history.t_s) if history.t_s else np.zeros(1)
    thrusts = np.array(history.thrusts_n) if history.thrusts_n else np.zeros((1, 2))
    fig = plt.figure(figsize=(11, 6.5))
    ax = fig.add_subplot(1, 2, 1)
    route = np.array([scenario.start_state[:2]] + [(w.x_m, w.y_m) for w in scenario.waypoints])
    ax.plot(route[:, 0], route[:, 1], "k:", lw=1, label="route")
    ax.plot(states[:, 0], states[:, 1], "b-", lw=1.5, label="own ship")
    own_r = scenario.profile.hull_radius_m
    for j, o in enumerate(scenario.obstacles):
        obs = np.array([h[j] for h in history.obstacles_xy]) if history.obstacles_xy else None
        if obs is not None and o.speed_m_s > 0:
            ax.plot(obs[:, 0], obs[:, 1], "r--", lw=1)
        x0, y0 = obs[-1] if obs is not None and o.speed_m_s > 0 else (o.x_m, o.y_m)
        ax.add_patch(plt.Circle((o.x_m, o.y_m), o.radius_m, color="r", alpha=0.5))
        clear = o.radius_m + own_r + scenario.min_separation_m
        ax.add_patch(plt.Circle((x0, y0), clear, color="r", fill=False, ls="--", lw=0.8))
    gx, gy = scenario.goal.x_m, scenario.goal.y_m
    ax.plot([gx], [gy], "g*", ms=12, label="goal")
    step = max(1, len(states) // 25)
    for s in states[::step]:
        ax.arrow(
            s[0],
            s[1],
            1.5 * math.cos(s[2]),
            1.5 * math.sin(s[2]),
            head_width=0.6,
            color="b",
            alpha=0.4,
            length_includes_head=True,
        )
    ax.set_aspect("equal")
    ax.set_xlabel("east x [m]")
    ax.set_ylabel("north y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title or scenario.name)
    ah = fig.add_subplot(3, 2, 2)
    ah.plot(t, np.degrees(np.unwrap(states[:, 2])) if len(states) == len(t) else [], "b-")
    if scenario.goal.yaw_rad is not None:
        ah.axhline(math.degrees(scenario.goal.yaw_rad), color="g", ls=":")
    ah.set_ylabel("yaw ENU [deg]")
    ah.grid(True, alpha=0.3)
    av = fig.add_subplot(3, 2, 4, sharex=ah)
    if len(states) == len(t):
        av.plot(t, states[:, 3], label="u surge")
        av.plot(t, states[:, 4], label="v sway")
    av.set_ylabel("speed [m/s]")
    av.legend(fontsize=8)
    av.grid(True, alpha=0.3)
    at = fig.add_subplot(3, 2, 6, sharex=ah)
    if len(thrusts) == len(t):
        at.plot(t, thrusts[:, 0], "r-", label="port")
        at.plot(t, thrusts[:, 1], "g-", label="starboard")
    at.set_ylabel("thrust [N]")
    at.set_xlabel("time [s]")
    at.legend(fontsize=8)
    at.grid(True, alpha=0.3)
    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format=Path(path).suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
