"""A damaged solver library is refused before dlopen (issue 13, item 5): a truncated or
corrupted file is a SolverLoadError (the CLI's exit 3, one line), never a SIGBUS/SIGSEGV."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from seadrone.firmware_bridge.vessel.profile import load_profile
from seadrone.runtime.control.solver import DEFAULT_FAST_LIBRARY, DEFAULT_LIBRARY, MpcSolver
from seadrone.runtime.control.solver_types import SolverLoadError, verify_library
from seadrone.runtime.evaluation.hil import dump_toml

REPO = Path(__file__).resolve().parents[2]
WAMV = load_profile("wamv")


def _copy(tmp_path: Path, lib: Path, with_checksum: bool) -> Path:
    out = tmp_path / lib.name
    shutil.copyfile(lib, out)
    if with_checksum:
        digest = hashlib.sha256(out.read_bytes()).hexdigest()
        (tmp_path / (lib.name + ".sha256")).write_text(f"{digest}  {lib.name}\n")
    return out


@pytest.mark.parametrize("lib", [DEFAULT_LIBRARY, DEFAULT_FAST_LIBRARY], ids=["ipopt", "sqp"])
def test_the_built_libraries_pass_and_a_truncated_one_is_refused(tmp_path, lib):
    verify_library(lib)
    for keep in (0.5, 0.9, 0.999):
        bad = _copy(tmp_path, lib, with_checksum=False)
        size = bad.stat().st_size
        with bad.open("r+b") as f:
            f.truncate(int(size * keep))
        with pytest.raises(SolverLoadError, match="truncated|ELF"):
            verify_library(bad)


def test_a_corrupted_byte_is_refused_by_the_build_time_checksum(tmp_path):
    bad = _copy(tmp_path, DEFAULT_LIBRARY, with_checksum=True)
    verify_library(bad)  # the copy with its checksum is fine
    data = bytearray(bad.read_bytes())
    data[len(data) // 2] ^= 0xFF
    bad.write_bytes(bytes(data))
    with pytest.raises(SolverLoadError, match="SHA-256"):
        MpcSolver.load(WAMV, library=bad)
    (tmp_path / "junk.so").write_bytes(b"\x00" * 4096)
    with pytest.raises(SolverLoadError, match="no ELF header"):
        MpcSolver.load(WAMV, library=tmp_path / "junk.so")


def test_seadrone_run_with_a_truncated_library_exits_3_with_one_line(tmp_path):
    bad = _copy(tmp_path, DEFAULT_LIBRARY, with_checksum=False)
    with bad.open("r+b") as f:
        f.truncate(bad.stat().st_size // 3)
    data = tomllib.loads((REPO / "config" / "example-boat.toml").read_text())
    data["link"].pop("tlog_path")
    data["link"].pop("signing_key_path")  # explicit: unsigned (the Pi's key is made at deploy)
    data.pop("log")
    cfg = tmp_path / "boat.toml"
    cfg.write_text(dump_toml(data))
    env = dict(os.environ, SEADRONE_SOLVER_LIB=str(bad))
    proc = subprocess.run(
        [sys.executable, "-m", "seadrone.cli", "run", "--config", str(cfg)],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert proc.returncode == 3, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("seadrone:")]
    assert len(lines) == 1 and "truncated" in lines[0]
    assert "Traceback" not in proc.stderr
