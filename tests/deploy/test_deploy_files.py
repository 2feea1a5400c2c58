"""Fast checks of the deploy files (part of `make test`; the real runs are `make deploy-test`
and `make pi-check`): shell syntax, the unit file, the payload's determinism, the probes."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy"
SCRIPTS = sorted(DEPLOY.glob("*.sh"))
UNIT = DEPLOY / "seadrone.service"


def test_the_deploy_scripts_exist():
    names = {p.name for p in SCRIPTS}
    assert {
        "deploy.sh",
        "remote-install.sh",
        "pi-check.sh",
        "deploy-test.sh",
        "payload.sh",
    } <= names


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_shell_syntax_and_strict_mode(script):
    subprocess.run(["bash", "-n", str(script)], check=True)
    text = script.read_text()
    assert text.startswith("#!/usr/bin/env bash\n")
    assert "set -euo pipefail" in text
    assert os.access(script, os.X_OK), f"{script.name} is not executable"


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_shellcheck_when_available(script):
    if not shutil.which("shellcheck"):
        pytest.skip("shellcheck not installed")
    subprocess.run(["shellcheck", "-S", "warning", str(script)], check=True)


def _unit() -> dict[str, list[str]]:
    section, keys = "", {}
    for raw in UNIT.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("["):
            section = line.strip("[]")
            continue
        k, _, v = line.partition("=")
        keys.setdefault(f"{section}.{k}", []).append(v)
    return keys


def test_the_unit_says_what_the_issue_asks():
    u = _unit()
    assert u["Service.Type"] == ["notify"]
    assert u["Service.Restart"] == ["on-failure"]
    assert u["Service.User"] == ["seadrone"]
    assert "dialout" in u["Service.SupplementaryGroups"][0].split()
    assert u["Service.ExecStart"] == [
        "/opt/seadrone/venv/bin/seadrone run --config /etc/seadrone/seadrone.toml"
    ]
    assert u["Service.StandardOutput"] == ["journal"] and u["Service.StandardError"] == ["journal"]
    watchdog = u["Service.WatchdogSec"][0]
    assert watchdog.endswith("s") and 0 < float(watchdog[:-1]) <= 10
    assert "SEADRONE_SOLVER_LIB=/opt/seadrone/lib/libseadrone_mpc.so" in u["Service.Environment"]
    assert u["Install.WantedBy"] == ["multi-user.target"]


def test_the_unit_runs_the_loop_at_the_real_time_priority_the_soak_was_measured_at():
    """docs/results.md "Soak" measures under ``chrt -r 10``; the unit must ship the same, and
    nothing in it may refuse it (RestrictRealtime=) or pretend otherwise (Nice= is moot)."""
    u = _unit()
    assert u["Service.CPUSchedulingPolicy"] == ["rr"]
    assert u["Service.CPUSchedulingPriority"] == ["10"]
    assert "Service.RestrictRealtime" not in u and "Service.Nice" not in u
    assert "chrt -r 10" in (REPO / "docs" / "results.md").read_text()


def test_systemd_analyze_verify(tmp_path):
    """The unit as installed, with stand-ins for the executable and the user's files."""
    if not shutil.which("systemd-analyze"):
        pytest.skip("systemd-analyze not installed")
    if not Path("/opt/seadrone/venv/bin/seadrone").exists():
        # verify checks that ExecStart exists: point it at a stand-in, keep everything else
        exe = tmp_path / "seadrone"
        exe.write_text("#!/bin/sh\nexit 0\n")
        exe.chmod(0o755)
        text = UNIT.read_text().replace("/opt/seadrone/venv/bin/seadrone", str(exe))
    else:
        text = UNIT.read_text()
    unit = tmp_path / "seadrone.service"
    unit.write_text(text)
    res = subprocess.run(
        ["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0, res.stderr
    # complaints about our unit (not about the host's other units) would show its name
    ours = [ln for ln in res.stderr.splitlines() if "seadrone.service" in ln]
    assert not ours, ours


def test_the_payload_is_deterministic_and_has_what_the_pi_needs(tmp_path):
    a, b = tmp_path / "a.tar.gz", tmp_path / "b.tar.gz"
    ha = subprocess.run(
        [str(DEPLOY / "payload.sh"), str(a)], check=True, capture_output=True, text=True
    )
    hb = subprocess.run(
        [str(DEPLOY / "payload.sh"), str(b)], check=True, capture_output=True, text=True
    )
    assert ha.stdout.strip() == hb.stdout.strip() == hashlib.sha256(a.read_bytes()).hexdigest()
    with tarfile.open(a) as t:
        names = set(t.getnames())
        assert all(m.mtime == 0 and m.uid == 0 for m in t.getmembers())
    for need in (
        "pyproject.toml",
        "scripts/build-solver",
        "generated/seadrone_mpc.c",
        "generated/seadrone_mpc.h",
        "generated/manifest.json",
        "runtime/control/solver.py",
        "runtime/service/sdnotify.py",
        "deploy/remote-install.sh",
        "deploy/seadrone.service",
        "deploy/reference_solve.py",
    ):
        assert need in names, need
    assert not any(n.startswith("generated/build") or "__pycache__" in n for n in names)
    assert not any(n.endswith(".so") for n in names)


def test_deploy_refuses_a_missing_or_odd_target():
    for args in (["deploy"], ["deploy", "root@host;rm -rf /"], ["sideways", "pi@pi"]):
        res = subprocess.run(
            [str(DEPLOY / "deploy.sh"), *args], capture_output=True, text=True, timeout=30
        )
        assert res.returncode != 0
        assert res.stderr.startswith("deploy: error:")
        assert "Traceback" not in res.stderr


def test_make_deploy_without_pi_says_how():
    res = subprocess.run(["make", "-s", "-C", str(REPO), "deploy"], capture_output=True, text=True)
    assert res.returncode != 0 and "make deploy PI=user@host" in res.stderr


def test_reference_solve_prints_the_solution(tmp_path):
    lib = REPO / "generated" / "build" / "libseadrone_mpc.so"
    if not lib.exists():
        pytest.skip("no solver library (make build)")
    res = subprocess.run(
        [sys.executable, str(DEPLOY / "reference_solve.py"), "--library", str(lib)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    if res.returncode == 3:
        pytest.skip(f"library does not match the manifest: {res.stderr.strip()}")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["ok"] and out["status"] == "solved"
    assert out["n_w"] == len(out["w"]) > 0
    assert out["w"][:6] == [2.0, 1.0, 0.4, 1.2, 0.05, 0.02]  # the initial state is fixed


WORKSTATION_ONLY = ("design/", "runtime/evaluation/", "firmware_bridge/sitl/", "deploy/tick_probe")


def test_the_boat_payload_leaves_out_the_workstation_and_its_wheel_lists_none_of_it(tmp_path):
    """What `make deploy` ships has no design stage, evaluation tools or SITL stub, and the
    wheel the Pi builds from it (setup.py lists the packages that are there) installs without
    them; pi-check's full payload still carries them."""
    boat, full = tmp_path / "boat.tar.gz", tmp_path / "full.tar.gz"
    subprocess.run([str(DEPLOY / "payload.sh"), str(boat)], check=True, capture_output=True)
    subprocess.run(
        [str(DEPLOY / "payload.sh"), str(full)],
        check=True,
        capture_output=True,
        env={**os.environ, "PAYLOAD_SCOPE": "full"},
    )
    with tarfile.open(boat) as t:
        names = t.getnames()
        t.extractall(tmp_path / "src", filter="data")
    with tarfile.open(full) as t:
        full_names = t.getnames()
    assert not [n for n in names if n.startswith(WORKSTATION_ONLY)]
    assert [n for n in full_names if n.startswith("runtime/evaluation/")]
    wheel_dir = tmp_path / "wheel"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheel_dir)]
        + [str(tmp_path / "src")],
        check=True,
        capture_output=True,
        timeout=300,
    )
    (wheel,) = wheel_dir.glob("seadrone_mpc-*.whl")
    with zipfile.ZipFile(wheel) as z:
        packaged = {n.rsplit("/", 1)[0] for n in z.namelist() if n.startswith("seadrone/")}
    assert "seadrone/runtime/service" in packaged and "seadrone/runtime/control" in packaged
    assert not [
        p
        for p in packaged
        if p.startswith(
            ("seadrone/design", "seadrone/runtime/evaluation", "seadrone/firmware_bridge/sitl")
        )
    ]
