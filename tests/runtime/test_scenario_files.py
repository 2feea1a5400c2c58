"""Scenario files: good ones load, wrong ones get one clear message, exit code 2, no traceback."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from seadrone.firmware_bridge.vessel.settings import SettingsError
from seadrone.runtime.evaluation.scenario import load_scenario

THESIS = Path(__file__).resolve().parents[2] / "scenarios" / "thesis"

GOOD = """
name = "t"
duration_s = 60.0
[start]
x = 0.0
y = 0.0
yaw_deg = 90.0
[goal]
x = 10.0
y = 0.0
"""


@pytest.mark.parametrize("path", sorted(THESIS.glob("*.toml")), ids=lambda p: p.stem)
def test_every_thesis_scenario_file_loads(path):
    sc = load_scenario(path)
    assert sc.duration_s > 0 and sc.waypoints


def test_course_and_yaw_conventions_are_converted_at_load(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(
        GOOD + "[[obstacles]]\nx = 1.0\ny = 2.0\nradius = 1.0\nspeed = 1.0\ncourse_deg = 90.0\n"
        "[environment]\ncurrent_speed = 0.5\ncurrent_toward_deg = 0.0\n"
    )
    sc = load_scenario(f)
    vx, vy = sc.obstacles[0].velocity_enu_m_s  # course 090 = towards east
    assert vx == pytest.approx(1.0) and vy == pytest.approx(0.0, abs=1e-12)
    assert sc.current_enu_m_s[0] == pytest.approx(0.0, abs=1e-12)  # toward north
    assert sc.current_enu_m_s[1] == pytest.approx(0.5)
    assert sc.start_state[2] == pytest.approx(math.pi / 2)


def test_vessel_override_changes_only_the_given_fields():
    sc = load_scenario(THESIS / "stationary_obstacle_250kg.toml")
    assert sc.profile.mass_kg == 250.0 and sc.profile.inertia_z_kg_m2 == 495.0
    assert sc.profile.arm_m == 2.4


BAD = {
    "unknown_key": (
        GOOD + "[[obstacles]]\nx = 1.0\ny = 1.0\nradius = 1.0\nsped = 1.0\n",
        "obstacles[0].sped",
        "unknown key",
    ),
    "typo_of_required": (
        GOOD + "[[obstacles]]\nx = 1.0\ny = 1.0\nraduis = 1.0\n",
        "obstacles[0].radius",
        "unknown key 'raduis'",
    ),
    "missing_field": (GOOD.replace("yaw_deg = 90.0\n", ""), "start.yaw_deg", "missing"),
    "course_and_yaw": (
        GOOD + "[[obstacles]]\nx = 1.0\ny = 1.0\nradius = 1.0\ncourse_deg = 1.0\nyaw_deg = 2.0\n",
        "obstacles[0].course_deg",
        "not both",
    ),
    "nan": (GOOD.replace("x = 10.0", "x = nan"), "goal.x", "finite"),
    "negative_radius": (
        GOOD + "[[obstacles]]\nx = 1.0\ny = 1.0\nradius = -1.5\n",
        "obstacles[0].radius",
        ">= 0",
    ),
    "unknown_profile": ('vessel = "nope"\n' + GOOD, "vessel", "unknown profile"),
    "bad_toml": ("name = [\n", "", "not valid TOML"),
    "goal_and_waypoints": (GOOD + "[[waypoints]]\nx = 1.0\ny = 1.0\n", "waypoints", "not both"),
    "bad_override": (
        GOOD + "[vessel_override.rigid_body]\nmass_kg = -5.0\n",
        "rigid_body.mass_kg",
        "> 0",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_wrong_scenario_is_refused_naming_file_key_and_reason(tmp_path, case):
    text, key, reason = BAD[case]
    f = tmp_path / f"{case}.toml"
    f.write_text(text)
    with pytest.raises(SettingsError) as e:
        load_scenario(f)
    msg = str(e.value)
    assert str(f) in msg and key in msg and reason in msg


@pytest.mark.parametrize("case", ["unknown_key", "nan", "negative_radius"])
def test_the_command_line_exits_2_with_one_line_and_no_traceback(tmp_path, case):
    text, key, _ = BAD[case]
    f = tmp_path / f"{case}.toml"
    f.write_text(text)
    out = tmp_path / "result.json"
    res = subprocess.run(
        [sys.executable, "-m", "seadrone.cli", "simulate", str(f), "--json", str(out)],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert key in res.stderr and str(f) in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert not out.exists()  # nothing half-run, nothing written
