"""The exit codes of every ``seadrone`` command (README "Exit codes")."""

from __future__ import annotations

import enum


class ExitCode(enum.IntEnum):
    OK = 0
    FAILED = 1  # the command ran and what it checks failed (a collision, a doctor check)
    BAD_INPUT = 2  # a file or argument broke its contract: one line names file, key, reason
    SOLVER = 3  # the solver library is missing or damaged
    MISSING_EXTRA = 4  # an optional dependency (casadi, matplotlib) is not installed
