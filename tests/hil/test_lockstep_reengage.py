"""A re-engage after a pause keeps the COLREG planner's held roles (issue 11, item 4): the
loop restarts the solver cold (``Controller.restart``) instead of building a new
``Controller``, which would have thrown the planner's roles and latched sides away.

The real loop in lockstep with the stub (runtime/evaluation/lockstep.py) flies the give-way
crossing until the planner holds a give-way role for the AIS vessel, then the stub's
telemetry stops for longer than the re-engage limit (1 s) and comes back.
"""

from __future__ import annotations

from pathlib import Path

from seadrone.runtime.evaluation.lockstep import rig_for_scenario
from seadrone.runtime.evaluation.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "colreg" / "crossing_give_way.toml"
PAUSE_S = 2.0  # > the loop's 1 s re-engage limit, < the 3 s vehicle timeout


def test_reengage_after_a_pause_keeps_the_colreg_planners_held_roles():
    r = rig_for_scenario(load_scenario(SCENARIO), seed=1, solver_backend="rti").start()
    try:
        r.stub.hold()
        assert r.run_until(lambda: r.loop.controller is not None, 30.0)
        r.stub.release()
        controller = r.loop.controller
        assert controller is not None and controller.colreg is not None
        planner = controller.colreg

        def holds_a_role() -> bool:
            return bool(planner._obligated)

        assert r.run_until(holds_a_role, 60.0), "the planner never took the give-way role"
        held = planner._obligated
        acting = dict(planner._acting)
        r.run_for(1.0)
        r.line.paused = True
        r.run_for(PAUSE_S)
        assert r.events("neutral")[-1]["reason"] == "stale_telemetry"
        r.line.paused = False
        assert r.run_until(
            lambda: any(e["msg"] == "control re-engaged" for e in r.events("engaged")), 5.0
        )
        (again,) = [e for e in r.events("engaged") if e["msg"] == "control re-engaged"]
        assert again["paused_s"] > 1.0
        # The same controller and planner, holding the same give-way role for the vessel.
        assert r.loop.controller is controller and controller.colreg is planner
        assert planner._obligated == held, (planner._obligated, held)
        assert dict(planner._acting) == acting
        r.run_for(5.0)
        assert planner._obligated == held
    finally:
        r.stop()
