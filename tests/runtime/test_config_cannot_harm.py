"""Configs that cannot crash or harm (issue 13, item 5): bounded reads, clear decoding errors,
paths that no file can have, harmful numbers and unknown weights are all one SettingsError
naming file, key and reason."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from seadrone.firmware_bridge.vessel.settings import SettingsError, load_toml
from seadrone.runtime.evaluation.hil import dump_toml
from seadrone.runtime.service.config import load_runtime_config

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "config" / "example-boat.toml"


def base() -> dict:
    data = tomllib.loads(EXAMPLE.read_text())
    data["link"].pop("tlog_path")
    data["link"].pop("signing_key_path")  # explicit: unsigned (the Pi's key is made at deploy)
    data.pop("log")
    return data


def write(tmp_path: Path, data: dict) -> Path:
    p = tmp_path / "boat.toml"
    p.write_text(dump_toml(data))
    return p


@pytest.mark.parametrize(
    ("edit", "key", "reason"),
    [
        (lambda d: d["vehicle"].update(profile="/dev/zero"), "vehicle.profile", "regular file"),
        (lambda d: d["vehicle"].update(profile="x" * 300), "vehicle.profile", "longer than 255"),
        (lambda d: d["vehicle"].update(profile="a\x00b.toml"), "vehicle.profile", "NUL"),
        (lambda d: d["controller"].update(control_period_s=1e-6), "controller.control", "[0.02"),
        (lambda d: d["link"].update(heartbeat_period_s=1e-9), "link.heartbeat", "[0.2"),
        (lambda d: d["link"].update(vehicle_timeout_s=1e308), "link.vehicle_timeout", "10"),
        (
            lambda d: d["controller"].update(weights={"position": 1e308}),
            "weights.position",
            "1e+06",
        ),
        (lambda d: d["controller"].update(weights={"speed": 1.0}), "weights.speed", "not a weight"),
        (lambda d: d.update(log={"path": "/proc/self/status"}), "log.path", "not a place"),
        (lambda d: d.update(log={"path": "/tmp"}), "log.path", "directory"),
        (lambda d: d["link"].update(tlog_path="/tmp"), "link.tlog_path", "directory"),
        (lambda d: d["controller"].update(grid_m=1e-300), "controller.grid_m", "[0.01"),
        (lambda d: d["controller"].update(cruise_speed_m_s=10**400), "cruise_speed", "finite"),
        (
            lambda d: (d["controller"].update(control_period_s=0.02), d["link"].update(baud=9600)),
            "controller.control_period_s",
            "baud",
        ),
    ],
)
def test_harmful_values_are_refused_with_file_key_and_reason(tmp_path, edit, key, reason):
    data = base()
    edit(data)
    path = write(tmp_path, data)
    with pytest.raises(SettingsError) as e:
        load_runtime_config(path)
    assert e.value.source == str(path) and key in e.value.key and reason in e.value.reason


def test_reads_are_bounded_and_decoded_with_a_clear_error(tmp_path):
    big = tmp_path / "big.toml"
    big.write_bytes(b"# " + b"x" * (2 << 20) + b"\n")
    with pytest.raises(SettingsError, match="larger than"):
        load_toml(big)
    latin = tmp_path / "latin.toml"
    latin.write_bytes('name = "b\xe5t"\n'.encode("latin-1"))
    with pytest.raises(SettingsError, match="not UTF-8"):
        load_toml(latin)
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(SettingsError, match="TOML"):
        load_toml(deep)
    with pytest.raises(SettingsError, match="regular file"):
        load_toml("/dev/zero")
    with pytest.raises(SettingsError, match="regular file"):
        load_toml(tmp_path)


def test_the_cli_prints_one_line_and_exits_2_for_dev_zero(tmp_path):
    data = base()
    data["vehicle"]["profile"] = "/dev/zero"
    path = write(tmp_path, data)
    proc = subprocess.run(
        [sys.executable, "-m", "seadrone.cli", "run", "--config", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "vehicle.profile" in proc.stderr
