"""Types shared by the two solver bindings (Ipopt in ``solver.py``, SQP/RTI in
``fast_solver.py``): the manifest, warm-start data, load errors, the cffi cdef reader."""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from seadrone.generated import GENERATED_DIR

#: The MPC backends (README "Solver backends"): generated Ipopt, the fast SQP, and RTI.
BACKENDS = ("ipopt", "sqp", "rti")

MANIFEST = GENERATED_DIR / "manifest.json"
# A real infinity: Ipopt reads it as "no bound" (anything beyond 1e19 is), and qrqp, which
# takes 1e20 for a real (if distant) bound, needs it to keep unbounded rows out of its
# active set.
INF = math.inf


class SolverLoadError(RuntimeError):
    """The solver library or its manifest is missing or does not match."""


@dataclass(frozen=True)
class Manifest:
    """What ``make codegen`` promised about the generated solver."""

    path: Path
    data: dict[str, Any]

    @classmethod
    def load(cls, path: Path = MANIFEST) -> Manifest:
        try:
            return cls(path, json.loads(path.read_text()))
        except FileNotFoundError:
            raise SolverLoadError(f"{path}: manifest not found (run `make codegen`)") from None
        except json.JSONDecodeError as e:
            raise SolverLoadError(f"{path}: not valid JSON ({e})") from None

    @property
    def steps(self) -> int:
        return int(self.data["horizon"]["steps"])

    @property
    def step_s(self) -> float:
        return float(self.data["horizon"]["step_s"])

    @property
    def slots(self) -> int:
        return int(self.data["obstacle_slots"])

    def dim(self, name: str) -> int:
        return int(self.data["dimensions"][name])

    def block(self, section: str, name: str) -> slice:
        start, size = self.data[section][name]
        return slice(int(start), int(start) + int(size))

    @property
    def weights(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.data["weights"].items()}


def cdef_from_header(text: str) -> str:
    """The generated header as cffi reads it: drop comments and non-integer directives."""
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    keep = []
    for line in text.splitlines():
        if line.startswith("#") and not re.match(r"#define\s+\w+\s+\d+\s*$", line):
            continue
        keep.append(line)
    return "\n".join(keep)


@dataclass
class WarmStart:
    w: np.ndarray
    lam_w: np.ndarray
    lam_g: np.ndarray
    age_s: float = 0.0  # time since this solution was computed
