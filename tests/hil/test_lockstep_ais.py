"""A COLREG encounter flown by the real runtime in lockstep with AIS as ArduPilot sends it
(issue 12 item 3 "Must show"): AIS_VESSEL only with AIS_TYPE set and requested by the
runtime, one vessel per message, each vessel reporting at its ITU-R M.1371 interval (10 s
under way here) and re-sent with ``tslc``; no collision, separation kept, and the same
encounter and the same rule checks (the roles) as in ``simulate``."""

from __future__ import annotations

from pathlib import Path
from statistics import median

import pytest

from seadrone.firmware_bridge.mavlink.telemetry import Telemetry
from seadrone.runtime.evaluation import simulate as simulate_module
from seadrone.runtime.evaluation.hil import HilOptions
from seadrone.runtime.evaluation.lockstep import run_lockstep
from seadrone.runtime.evaluation.scenario import load_scenario

pytestmark = pytest.mark.hil

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "colreg" / "crossing_give_way.toml"


def test_crossing_with_rover_style_ais_is_safe_and_has_the_roles_of_simulate(monkeypatch):
    seen: list[tuple[float, int, int, tuple[int, int]]] = []
    update = Telemetry._update_ais

    def spy(self: Telemetry, msg, received_s: float) -> None:
        seen.append((received_s, int(msg.MMSI), int(msg.tslc), (int(msg.lat), int(msg.lon))))
        update(self, msg, received_s)

    monkeypatch.setattr(Telemetry, "_update_ais", spy)
    sc = load_scenario(SCENARIO)
    run = run_lockstep(sc, HilOptions(solver_backend="rti", seed=0))
    r = run.result
    assert r["reached"] and r["collisions"] == 0, r
    assert r["min_separation_m"] >= sc.min_separation_m
    # AIS came because the runtime asked for it, and at AIS's pace: per vessel, a new
    # position every ~10 s (ITU Class A under way), each report sent once more at most when
    # nothing new arrived for 30 s, dated by tslc
    assert seen, "no AIS_VESSEL reached the runtime"
    assert any('"event": "ais"' in line and "first AIS_VESSEL" in line for line in run.runtime_log)
    for mmsi in {s[1] for s in seen}:
        reports = [s for s in seen if s[1] == mmsi]
        positions = [s for i, s in enumerate(reports) if i == 0 or s[3] != reports[i - 1][3]]
        gaps = [b[0] - a[0] for a, b in zip(positions, positions[1:], strict=False)]
        assert gaps and 2.0 <= median(gaps) <= 12.0, gaps
        assert all(0 <= s[2] <= 31 for s in reports)
    # the encounter and the rule checks that apply to it are those of `simulate`
    ref = simulate_module.simulate(sc, backend="sqp").result
    assert [o["encounter"] for o in r["obstacles"]] == [o["encounter"] for o in ref["obstacles"]]
    for got, want in zip(r["obstacles"], ref["obstacles"], strict=True):
        assert set(got["colreg"]["checks"]) == set(want["colreg"]["checks"])
        assert got["colreg"]["violations"] == 0 == want["colreg"]["violations"], (got, want)
        assert got["min_separation_m"] >= sc.min_separation_m
