"""Shared fixtures. The compiled solver is built by `make build` (make test depends on it)."""

from __future__ import annotations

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
