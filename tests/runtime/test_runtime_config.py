"""The runtime config (`seadrone run --config`): the documented example loads, a broken file is
refused with file, key and reason (exit 2, nothing started), and the HIL config writer emits
files the loader takes back unchanged."""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from seadrone.firmware_bridge.vessel.settings import SettingsError
from seadrone.runtime.control.state_filter import PositionFilter, PositionFilterConfig
from seadrone.runtime.evaluation.hil import dump_toml, runtime_config_for_scenario
from seadrone.runtime.evaluation.scenario import load_scenario, with_vessel
from seadrone.runtime.service.config import load_runtime_config, parse_runtime_config

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "config" / "example-boat.toml"


def _example_without_paths() -> dict:
    data = tomllib.loads(EXAMPLE.read_text())
    # The example logs under /var/lib/seadrone (the Pi's); not present on a test machine.
    data["link"].pop("tlog_path")
    data["link"].pop("signing_key_path")  # explicit: unsigned (the Pi's key is made at deploy)
    data.pop("log")
    return data


def test_example_boat_config_is_valid_and_documents_a_real_boat():
    cfg = parse_runtime_config(_example_without_paths(), EXAMPLE)
    assert cfg.link.endpoint == "/dev/serial0" and cfg.link.baud == 115200
    assert cfg.link.source_system == 255 and cfg.link.vehicle_system == 1
    assert cfg.vehicle.profile.name == "wamv" and cfg.vehicle.mode_name == "MANUAL"
    assert cfg.origin is not None and cfg.origin.latitude_deg == pytest.approx(63.4389)
    assert cfg.controller.control_period_s == 0.1
    assert not cfg.vehicle.apply_recommended_params


@pytest.mark.parametrize(
    ("edit", "key", "reason"),
    [
        (lambda d: d["link"].update(baudrate=1), "link.baudrate", "unknown key"),
        (lambda d: d["vehicle"].update(mode="AUTO"), "vehicle.mode", "must be one of"),
        (lambda d: d["origin"].update(first_fix=True), "origin.first_fix", "not both"),
        (lambda d: d["mission"]["goal"].pop("x"), "mission.goal.x", "missing"),
        (lambda d: d["safety"].update(max_telemetry_age_s=-1.0), "safety.max_telemetry_age_s", ">"),
        (
            lambda d: d["controller"].update(cruise_speed_m_s=math.nan),
            "controller.cruise",
            "finite",
        ),
        (lambda d: d.update(loop={"deadline_s": 0.05}), "loop.deadline_s", "control period"),
        (lambda d: d["link"].update(endpoint="udpout:nohost"), "link.endpoint", "HOST:PORT"),
        (lambda d: d["perception"].update(fov_deg=400.0), "perception.fov_deg", "<="),
        (
            lambda d: d["perception"].update(moving_confidence=0.9),
            "perception.moving_confidence",
            ">=",
        ),
    ],
)
def test_broken_runtime_config_is_refused_naming_key_and_reason(edit, key, reason):
    data = _example_without_paths()
    edit(data)
    with pytest.raises(SettingsError) as e:
        parse_runtime_config(data, EXAMPLE)
    assert str(e.value).startswith(f"{EXAMPLE}: {key}")
    assert reason in str(e.value)


def test_seadrone_run_with_a_bad_config_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[link]\nendpoint = "/dev/serial0"\nbuad = 115200\n')
    proc = subprocess.run(
        [sys.executable, "-m", "seadrone.cli", "run", "--config", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"seadrone: {bad}: link.buad: unknown key"


def test_hil_config_writer_round_trips_through_the_loader(tmp_path):
    sc = with_vessel(
        load_scenario(REPO / "scenarios/thesis/stationary_obstacle_180kg.toml"), "wamv"
    )
    data = runtime_config_for_scenario(
        sc, "/dev/pts/9", 57600, "wamv", loop_overrides={"deadline_s": 0.2}
    )
    path = tmp_path / "runtime.toml"
    path.write_text(dump_toml(data))
    cfg = load_runtime_config(path)
    assert cfg.link.endpoint == "/dev/pts/9" and cfg.link.baud == 57600
    assert cfg.loop.deadline_s == 0.2
    assert cfg.mission.points[0].x_m == 45.0 and cfg.mission.points[0].y_m == 40.0
    assert cfg.mission.goal_yaw_rad == pytest.approx(math.radians(45.0))
    assert cfg.safety.min_separation_m == sc.min_separation_m


def test_position_filter_smooths_fix_noise_without_lagging_a_moving_boat():
    rng = np.random.default_rng(3)
    f = PositionFilter(PositionFilterConfig(position_gain=0.15))
    v = np.array([1.5, 0.0])
    errors = []
    for k in range(400):
        t = 0.1 * k
        truth = v * t
        fix = truth + rng.normal(0.0, 0.2, 2)
        x, y = f.update(fix[0], fix[1], v, t, t + 0.05)  # used half a period later
        errors.append(np.hypot(x - (truth[0] + v[0] * 0.05), y - truth[1]))
    steady = np.array(errors[100:])
    assert steady.mean() < 0.1  # raw fixes: 0.25 m mean error
    # A jump the boat cannot have made is rejected (the estimate coasts on); a sustained,
    # self-consistent one is accepted after reacquire_fixes (state_filter.py's docstring).
    x, _ = f.update(100.0, 0.0, v, 40.1, 40.1)
    assert x == pytest.approx(60.15, abs=0.2) and f.rejected == 1 and f.restarts == 0
    for k in range(2, 6):
        t = 40.0 + 0.1 * k
        x, _ = f.update(100.0 + v[0] * 0.1 * (k - 1), 0.0, v, t, t)
    assert f.restarts == 1 and x == pytest.approx(100.6)


def test_the_sensors_coverage_reaches_the_runtimes_fusion_from_the_scenario(tmp_path):
    # HIL writes the stub's sensor (field of view, range) into the runtime's [perception]:
    # the fusion keeps a stationary track outside it (docs/perception.md).
    sc = load_scenario(REPO / "scenarios/perception/buoy_channel_no_ais.toml")
    data = runtime_config_for_scenario(sc, "/dev/pts/9", 57600, "wamv")
    path = tmp_path / "runtime.toml"
    path.write_text(dump_toml(data))
    cfg = load_runtime_config(path)
    assert cfg.fusion.sensor_fov_deg == 120.0 and cfg.fusion.sensor_range_m == 80.0
    assert cfg.perception.position_sigma_m == sc.perception.position_sigma_m  # and its noise
    example = parse_runtime_config(_example_without_paths(), EXAMPLE).fusion
    assert example.sensor_fov_deg == 120.0 and example.stationary_confidence == 0.99
    data.pop("perception")
    path.write_text(dump_toml(data))
    assert math.isinf(load_runtime_config(path).fusion.sensor_range_m)  # unknown: all in view
