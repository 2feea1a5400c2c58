"""Shared fixtures. The compiled solver is built by `make build` (make test depends on it)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
THESIS = REPO / "scenarios" / "thesis"


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def wamv():
    from seadrone.firmware_bridge.vessel.profile import load_profile

    return load_profile("wamv")


@pytest.fixture(scope="session")
def thesis_profile():
    from seadrone.firmware_bridge.vessel.profile import load_profile

    return load_profile("thesis")


# --- running on two cores (`make test` runs pytest -n 2 --dist loadgroup, pytest-xdist) -----

#: Wall-clock runs (a pty or UDP link to a stub, `seadrone run` as a child process, MAVProxy,
#: MAVSDK): one at a time on one worker, so that the other worker's CPU-bound tests are all
#: they compete with — as when the suite ran on one core.
REALTIME_MODULES = {
    "tests/hil/test_doctor.py",
    "tests/hil/test_faults.py",
    "tests/hil/test_hil_colreg.py",
    "tests/hil/test_hil_scenarios.py",
    "tests/hil/test_mission.py",
    "tests/hil/test_sighup.py",
    "tests/hil/test_sitl_command.py",
    "tests/firmware_bridge/test_closed_loop.py",
    "tests/firmware_bridge/test_link.py",
    "tests/firmware_bridge/test_mavproxy.py",
    "tests/firmware_bridge/test_mavsdk.py",
    "tests/firmware_bridge/test_rover_failsafe.py",
    "tests/firmware_bridge/test_serial_pty.py",
    "tests/firmware_bridge/test_stub_udp.py",
    "tests/firmware_bridge/test_tlog_survives.py",
    "tests/firmware_bridge/test_udpin_peer.py",
}
#: Tests that share a run through a module-level cache rather than a fixture: id prefix -> group.
SHARED_RUN_TESTS = {
    "tests/hil/test_lockstep_scenarios.py::test_thesis_scenario": "lockstep-thesis",
    "tests/hil/test_lockstep_scenarios.py::test_lockstep_run_is_deterministic": "lockstep-thesis",
}


#: Tests that read one run of a module's cache by name, without a parameter naming it: the
#: run's key as the parametrized tests spell it (a missing entry costs time, not correctness).
RUN_OF_TEST = {
    "tests/runtime/test_thesis_scenarios.py::test_the_crossing_vessel": (
        "moving_obstacle_crossing-thesis"
    ),
    "tests/runtime/test_thesis_scenarios.py::test_the_head_on_vessel": "head_on-thesis",
    "tests/runtime/test_path_following.py::test_lawnmower_survey_tracks": "lawnmower",
    "tests/runtime/test_path_following.py::test_lawnmower_survey_in_a": "lawnmower_current",
    "tests/runtime/test_path_following.py::test_without_the_estimate": "sharp_turn_current",
    "tests/runtime/test_path_following.py::test_a_closed_route": "figure_eight",
    "tests/runtime/test_colreg_scenarios.py::test_stand_on_with_a_give_way": "crossing_stand_on",
    # One run_imazu call of every sampled case behind the module's fixture.
    "tests/runtime/test_imazu.py::test_sampled_case": "sample",
    "tests/runtime/test_imazu.py::test_overtaking_alone": "sample",
}


def _uses_a_module_fixture(item: pytest.Item) -> bool:
    """A module-scoped fixture (an expensive run, or a cache of runs, shared by the module's
    tests)."""
    info = getattr(item, "_fixtureinfo", None)
    defs = info.name2fixturedefs.values() if info is not None else ()
    return any(d and d[-1].scope == "module" for d in defs)


def _run_key(item: pytest.Item) -> str:
    """Which of a module's cached runs a test reads: its parameters (a scenario file by its
    stem), or RUN_OF_TEST; tests that read the same run then share a worker."""
    for prefix, key in RUN_OF_TEST.items():
        if item.nodeid.startswith(prefix):
            return key
    params = getattr(getattr(item, "callspec", None), "params", {})
    order = {"path": 0, "name": 0}  # the scenario first, then e.g. the vessel
    names = [
        v.stem if isinstance(v, Path) else str(v)
        for _, v in sorted(params.items(), key=lambda kv: (order.get(kv[0], 1), kv[0]))
    ]
    return "-".join(names)


def _closed_loop_group(item: pytest.Item) -> str:
    """Tests reading tests/runtime/conftest.py's shared runs: one group per scenario file
    (its runs on every profile and backend), so that a run is simulated once."""
    params = getattr(getattr(item, "callspec", None), "params", {})
    if "path" in params:
        return f"closed-loop|{Path(params['path']).stem}"
    if "name" in params:
        return f"closed-loop|{params['name']}"
    return f"closed-loop|{_run_key(item).split('-')[0]}"


def _group(item: pytest.Item) -> str | None:
    module = item.nodeid.split("::")[0]
    if module in REALTIME_MODULES:
        return "realtime"
    if "closed_loop" in getattr(item, "fixturenames", ()):
        return _closed_loop_group(item)
    if _uses_a_module_fixture(item):
        return f"{module}|{_run_key(item)}"
    return next((g for p, g in SHARED_RUN_TESTS.items() if item.nodeid.startswith(p)), None)


# --- make test and make test-full ----------------------------------------------------------

#: ``make test`` runs one representative of each family of closed-loop runs (each backend,
#: encounter type and message path at least once); ``full`` marks the other members, which
#: run with ``SEADRONE_FULL=1`` (``make test-full``) or a ``-m`` expression naming ``full``.
#: docs/results.md "The test suite's own time" lists them.
FULL_ENV = "SEADRONE_FULL"


def full_unless(in_make_test: bool) -> tuple[pytest.MarkDecorator, ...]:
    """A family member's marks: none for make test's representative, ``full`` for the rest."""
    return () if in_make_test else (pytest.mark.full,)


def full_selected(config: pytest.Config) -> bool:
    expr = str(config.getoption("markexpr", ""))
    return os.environ.get(FULL_ENV) == "1" or re.search(r"\bfull\b", expr) is not None


def pytest_collection_modifyitems(config, items):
    if not full_selected(config):
        skip = pytest.mark.skip(reason=f"beyond make test's representatives: {FULL_ENV}=1")
        for item in items:
            if item.get_closest_marker("full") is not None:
                item.add_marker(skip)
    if not config.pluginmanager.hasplugin("xdist"):
        return
    for item in items:
        group = _group(item)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
