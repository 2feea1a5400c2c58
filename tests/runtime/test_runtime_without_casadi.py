"""The runtime in a fresh virtual environment that has no casadi: the runtime dependencies only
and a regular, non-editable install of the project (as on the Pi, but from the full payload,
so that the closed loop can be run with ``simulate``), it loads the compiled solver and runs a
closed loop. The boat's own payload, without the evaluation tools, is tests/deploy's.

The dependencies' installed files are linked from this test run's own environment (the same
versions, nothing else beside them) rather than installed again from the package index: what
is under test is that nothing of the project needs casadi, not pip."""

from __future__ import annotations

import importlib.metadata
import json
import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
#: pyproject.toml's [project] dependencies (shapely: the hazard map and the safe region),
#: then theirs (cffi: pycparser; pymavlink: lxml, fastcrc).
RUNTIME_DEPS = ["numpy", "cffi", "pymavlink", "pyserial", "pymap3d", "shapely"]
THEIR_DEPS = ["pycparser", "lxml", "fastcrc"]


def link_distributions(names: list[str], site: Path) -> None:
    """Every top-level entry a distribution installed (packages, modules, ``*.libs``, its
    ``dist-info``), linked into ``site``."""
    for name in names:
        dist = importlib.metadata.distribution(name)
        for top in {Path(str(f)).parts[0] for f in dist.files or ()}:
            src = Path(str(dist.locate_file(top)))
            dst = site / top
            if src.exists() and not dst.exists() and not top.startswith(".."):
                dst.symlink_to(src)


@pytest.fixture(scope="module")
def pi_venv(tmp_path_factory):
    root = tmp_path_factory.mktemp("pi-venv")
    # No pip of its own (ensurepip is most of a venv's creation time): this environment's pip
    # installs into it (pip --python).
    venv.EnvBuilder(with_pip=False).create(root)
    py = root / "bin" / "python"
    site = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    link_distributions(RUNTIME_DEPS + THEIR_DEPS, Path(site))
    pip = [sys.executable, "-m", "pip", "--python", str(py), "install", "-q"]
    pip += ["--disable-pip-version-check"]
    subprocess.run(pip + ["setuptools>=68"], check=True)
    # Installed from deploy/payload.sh's full payload (the boat's leaves out simulate),
    # unpacked outside the checkout, so setuptools' build/ folder stays out of the repository.
    src = root / "payload"
    src.mkdir()
    tarball = root / "payload.tar.gz"
    subprocess.run(
        [str(REPO / "deploy" / "payload.sh"), str(tarball)],
        check=True,
        env={**os.environ, "PAYLOAD_SCOPE": "full"},
    )
    subprocess.run(["tar", "-xzf", str(tarball), "-C", str(src)], check=True)
    subprocess.run(pip + ["--no-deps", "--no-build-isolation", str(src)], check=True, cwd=root)
    return root


@pytest.mark.slow
def test_runtime_runs_a_scenario_where_casadi_is_not_installed(pi_venv, tmp_path):
    py = pi_venv / "bin" / "python"
    probe = subprocess.run([str(py), "-c", "import casadi"], capture_output=True, text=True)
    assert probe.returncode != 0 and "No module named 'casadi'" in probe.stderr
    env = dict(
        os.environ, SEADRONE_SOLVER_LIB=str(REPO / "generated" / "build" / "libseadrone_mpc.so")
    )
    out = tmp_path / "r.json"
    res = subprocess.run(
        [
            str(pi_venv / "bin" / "seadrone"),
            "simulate",
            str(REPO / "scenarios" / "thesis" / "no_obstacle_2.toml"),
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    r = json.loads(out.read_text())
    assert r["reached"] and r["position_error_m"] <= 0.1
    # and nothing on the way imported casadi
    code = (
        "import sys, seadrone.runtime.evaluation.simulate, seadrone.runtime.control.solver,"
        " seadrone.cli;"
        "print('casadi' in sys.modules)"
    )
    flag = subprocess.run(
        [str(py), "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path
    )
    assert flag.stdout.strip() == "False"


def test_no_runtime_module_imports_casadi_or_the_design_stage():
    """Static guard on the layout rule, so a stray import fails here and not on a boat."""
    offenders = []
    for folder in ("runtime", "firmware_bridge"):
        for f in (REPO / folder).rglob("*.py"):
            text = f.read_text()
            if "import casadi" in text or "seadrone.design" in text or "from casadi" in text:
                offenders.append(str(f.relative_to(REPO)))
    assert not offenders
    assert sys.version_info >= (3, 11)
