"""Prediction against measurement for one validation log (``seadrone identify --plot-dir``).

matplotlib is optional (``pip install seadrone-mpc[plot]``): without it the plot is skipped
with :class:`PlotUnavailable` and nothing else is affected.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from seadrone.firmware_bridge.vessel.settings import atomic_path
from seadrone.runtime.evaluation.plot import PlotUnavailable

_UNITS = {"x": "m", "y": "m", "yaw": "deg", "u": "m/s", "v": "m/s", "r": "deg/s"}


def plot_validation(
    name: str,
    t_s: np.ndarray,
    measured: Mapping[str, np.ndarray],
    predicted: Mapping[str, np.ndarray],
    nrmse: Mapping[str, float],
    path: str | Path,
) -> None:
    """Six panels (x, y, yaw, u, v, r over ground): measured and the fitted model's free run."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise PlotUnavailable("plots need matplotlib: pip install 'seadrone-mpc[plot]'") from None
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    for ax, k in zip(axes.ravel(), _UNITS, strict=True):
        f = np.degrees if k in ("yaw", "r") else (lambda a: a)
        ax.plot(t_s, f(measured[k]), "k.", ms=1.5, label="measured")
        ax.plot(t_s, f(predicted[k]), "r-", lw=1.2, label="fitted model, free run")
        ax.set_ylabel(f"{k} [{_UNITS[k]}]")
        ax.set_title(f"{k}: NRMSE {100 * nrmse[k]:.1f} %", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"validation: {name}")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


__all__ = ["PlotUnavailable", "plot_validation"]
