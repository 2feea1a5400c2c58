"""Closed-loop runs shared by the test modules of one pytest process (one xdist worker).

``closed_loop(path, vessel, backend)`` simulates a scenario file once per process: the thesis
scenarios' tests and the fast backends' comparison with Ipopt read the same Ipopt runs, and
every run's traffic-free twin (behind ``time_lost_s``) comes from one memo. tests/conftest.py
puts the tests that read one scenario's runs on one worker (group ``closed-loop|<stem>``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

ClosedLoop = Callable[..., dict[str, Any]]


@pytest.fixture(scope="session")
def closed_loop() -> ClosedLoop:
    from seadrone.runtime.evaluation.scenario import load_scenario, with_vessel
    from seadrone.runtime.evaluation.simulate import simulate, traffic_free_times

    twins = traffic_free_times()
    cache: dict[tuple[str, str, str], dict[str, Any]] = {}

    def run(path: Path, vessel: str | None, backend: str) -> dict[str, Any]:
        """``vessel`` None: the scenario file's own."""
        key = (str(Path(path).resolve()), str(vessel), backend)
        if key not in cache:
            sc = load_scenario(path)
            sc = sc if vessel is None else with_vessel(sc, vessel)
            cache[key] = simulate(sc, backend=backend, traffic_free=twins).result
        return cache[key]

    return run
