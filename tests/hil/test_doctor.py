"""`seadrone doctor` against the real SITL stub: over a pty (as the Pi's UART) and over UDP.

Every stub here runs in this process on the master side of a pty (or a UDP socket); the
doctor opens the other end exactly as `seadrone run` would. Every wait is bounded by the
doctor's own `--timeout` (kept short here) and the link's parameter timeouts.
"""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest

from seadrone import cli
from seadrone.exit_codes import ExitCode
from seadrone.firmware_bridge.mavlink.ardupilot import RECOMMENDED_ARDUPILOT_PARAMS
from seadrone.firmware_bridge.mavlink.transport import FdTransport, Transport, UdpTransport
from seadrone.firmware_bridge.sitl.pty import open_pty_pair
from seadrone.firmware_bridge.sitl.stub import SitlStub, StubSettings, StubWorld
from seadrone.runtime.control.solver import DEFAULT_FAST_LIBRARY, FAST_LIBRARY_ENV
from seadrone.runtime.evaluation.hil import dump_toml
from seadrone.runtime.service import doctor as doctor_module
from seadrone.runtime.service.config import load_runtime_config
from seadrone.runtime.service.doctor import (
    Status,
    check_clock,
    check_disk,
    check_solver,
    judge_override_time,
)
from seadrone.runtime.service.doctor import _timing_check as REAL_TIMING_CHECK

pytestmark = pytest.mark.hil

REPO = Path(__file__).resolve().parents[2]

HEARTBEAT_TIMEOUT_S = 3.0  # the stub's heartbeat is 1 Hz


@pytest.fixture(autouse=True)
def speed_is_not_asserted_here(monkeypatch):
    """A test must not assert wall-clock speed (a loaded machine once gave a 276 ms median
    against the 100 ms period): here the solver timing verdicts judge against an unlimited
    budget, so the checks' structure, statuses and solves are what is asserted. The doctor
    itself is untouched (on a Pi it judges against the period); the verdict rule is
    asserted with synthetic times in test_the_solver_timing_verdict_*; speed is `make
    bench`'s."""
    real = doctor_module._timing_check

    def unlimited(name, head, steps, _budget_ms, data, elapsed_s):
        return real(name, head, steps, math.inf, data, elapsed_s)

    monkeypatch.setattr(doctor_module, "_timing_check", unlimited)


#: The vehicle check's lines (vehicle_check.py) for a boat set up as recommended.
PARAMETERS = (
    "RC_OVERRIDE_TIME",
    "SYSID_MYGCS",
    "FS_GCS_ENABLE",
    "FS_THR_ENABLE",
    "FS_ACTION",
    "FS_TIMEOUT",
    "PILOT_STEER_TYPE",
    "SERVO1_FUNCTION",
    "SERVO3_FUNCTION",
    "MOT_SLEWRATE",
    *(f"RC{n}_{k}" for n in (1, 3) for k in ("MIN", "TRIM", "MAX", "DZ", "REVERSED")),
    *(f"SERVO{n}_{k}" for n in (1, 3) for k in ("MIN", "TRIM", "MAX", "REVERSED")),
)


def write_config(tmp_path: Path, endpoint: str, **tables: Mapping[str, Any]) -> Path:
    (tmp_path / "log").mkdir(exist_ok=True)
    data: dict[str, Any] = {
        "name": "doctor-test",
        "link": {"endpoint": endpoint, "baud": 115200},
        "vehicle": {"profile": "wamv"},
        "origin": {"latitude_deg": 63.4389, "longitude_deg": 10.3995},
        "mission": {"goal": {"x": 30.0, "y": 40.0}},
        "log": {"path": str(tmp_path / "log" / "run.jsonl")},
    }
    for name, table in tables.items():
        data[name] = {**data.get(name, {}), **table}
    path = tmp_path / "doctor.toml"
    path.write_text(dump_toml(data))
    return path


def doctor(
    config: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], timeout_s: float
) -> tuple[int, dict[str, Any], list[str]]:
    """Run `seadrone doctor` through its own parser; return the exit code, the JSON report
    and the printed lines."""
    ap = cli.build_parser()
    out = tmp_path / "doctor.json"
    args = ap.parse_args(
        ["doctor", "--config", str(config), "--timeout", str(timeout_s), "--json", str(out)]
    )
    code = args.func(args)
    lines = capsys.readouterr().out.splitlines()
    return code, json.loads(out.read_text()), lines


def by_name(report: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {c["name"]: c for c in report["checks"]}


def line_of(lines: list[str], name: str) -> str:
    (line,) = [ln for ln in lines if ln.split()[1:2] == [name.split()[0]] and name in ln]
    return line


def stub_settings(**params: float) -> StubSettings:
    return StubSettings(params={**RECOMMENDED_ARDUPILOT_PARAMS, **params})


@contextmanager
def serving(transport: Transport, settings: StubSettings) -> Iterator[SitlStub]:
    stub = SitlStub(StubWorld(), transport, settings).start()
    try:
        yield stub
    finally:
        stub.stop()


@contextmanager
def stub_on_pty(tmp_path: Path, settings: StubSettings) -> Iterator[str]:
    pair = open_pty_pair(tmp_path / "ttyDOCTOR")
    try:
        with serving(FdTransport(pair.master_fd, "pty"), settings):
            yield pair.path
    finally:
        pair.close()


def test_every_check_passes_against_the_stub_set_up_as_recommended(tmp_path, capsys):
    with stub_on_pty(tmp_path, stub_settings()) as path:
        config = write_config(tmp_path, path)
        code, report, lines = doctor(config, tmp_path, capsys, HEARTBEAT_TIMEOUT_S)
    checks = by_name(report)
    assert code == ExitCode.OK and report["ok"], "\n".join(lines)
    for name in ("serial device", "heartbeat", "vehicle type", *PARAMETERS, "clock", "disk"):
        assert checks[name]["status"] == "PASS", checks[name]
    # the solve time depends on the machine's load: over the period is a WARN, not a FAIL
    assert checks["solver"]["status"] in ("PASS", "WARN"), checks["solver"]
    assert checks["solver"]["data"]["cold_status"] == "solved"
    assert checks["solver"]["data"]["budget_ms"] == pytest.approx(100.0)
    assert len(checks["solver"]["data"]["steps_ms"]) >= 1
    assert "vehicle type" in lines[3] and "ArduPilot boat" in lines[3]
    # one printed line per check, each starting with its status, then the verdict
    assert len(lines) == len(report["checks"]) + 2
    for c in report["checks"]:
        assert any(ln.startswith(c["status"]) and c["name"] in ln for ln in lines)
    assert lines[-1].startswith("ready for `seadrone run`")


@pytest.mark.parametrize(
    ("param", "value", "words"),
    [
        ("PILOT_STEER_TYPE", 0, "set PILOT_STEER_TYPE = 1"),
        ("SERVO1_FUNCTION", 0, "set SERVO1_FUNCTION = 73"),
        ("RC_OVERRIDE_TIME", 0, "ignores every RC override"),
        ("SYSID_MYGCS", 254, "set SYSID_MYGCS = 255"),
    ],
)
def test_a_wrong_parameter_fails_its_own_line(tmp_path, capsys, param, value, words):
    with stub_on_pty(tmp_path, stub_settings(**{param: value})) as path:
        code, report, lines = doctor(
            write_config(tmp_path, path), tmp_path, capsys, HEARTBEAT_TIMEOUT_S
        )
    checks = by_name(report)
    assert code == ExitCode.FAILED and not report["ok"]
    assert checks[param]["status"] == "FAIL" and checks[param]["data"]["value"] == value
    line = line_of(lines, param)
    assert line.startswith("FAIL") and words in line, line
    # The other lines pass (SERVO1's range is not read once SERVO1 is no thruster).
    others = [p for p in PARAMETERS if p != param and p in checks]
    assert len(others) >= len(PARAMETERS) - 5
    assert all(checks[p]["status"] == "PASS" for p in others), lines
    assert lines[-1].startswith("NOT ready")


def test_a_dead_band_warns_and_a_recommended_value_the_runtime_applies_warns(tmp_path, capsys):
    settings = stub_settings(RC1_DZ=30, RC_OVERRIDE_TIME=3.0)
    with stub_on_pty(tmp_path, settings) as path:
        config = write_config(tmp_path, path, vehicle={"apply_recommended_params": True})
        code, report, lines = doctor(config, tmp_path, capsys, HEARTBEAT_TIMEOUT_S)
    checks = by_name(report)
    assert code == ExitCode.OK, "\n".join(lines)
    assert checks["RC1_DZ"]["status"] == "WARN" and checks["RC3_DZ"]["status"] == "PASS"
    assert checks["RC_OVERRIDE_TIME"]["status"] == "WARN"  # 3 s would fail, but it is set
    assert "apply_recommended_params" in line_of(lines, "RC_OVERRIDE_TIME")


def test_the_stub_in_its_own_process_is_the_line_s_far_end_not_a_competitor(tmp_path, capsys):
    """`seadrone sitl --pty` keeps the slave open as well as the master: that is the peer."""
    link = tmp_path / "ttySITL"
    scenario = REPO / "scenarios" / "thesis" / "no_obstacle_1.toml"
    cmd = [sys.executable, "-m", "seadrone.cli", "sitl", str(scenario), "--pty", str(link)]
    proc = subprocess.Popen(
        [*cmd, "--duration", "60"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == f"stub: serving pty:{link}"
        code, report, lines = doctor(
            write_config(tmp_path, str(link)), tmp_path, capsys, HEARTBEAT_TIMEOUT_S
        )
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    assert code == ExitCode.OK, "\n".join(lines)
    assert by_name(report)["serial device"]["status"] == "PASS"


def test_a_device_another_process_has_open_fails_naming_that_process(tmp_path, capsys):
    with stub_on_pty(tmp_path, stub_settings()) as path, open(path, "rb") as held:
        other = subprocess.Popen(["sleep", "60"], stdin=held)
        try:
            code, report, lines = doctor(
                write_config(tmp_path, path), tmp_path, capsys, HEARTBEAT_TIMEOUT_S
            )
        finally:
            other.kill()
            other.wait(timeout=10)
    assert code == ExitCode.FAILED
    line = line_of(lines, "serial device")
    assert line.startswith("FAIL") and f"in use by pid {other.pid}: sleep 60" in line, line
    assert by_name(report)["heartbeat"]["status"] == "FAIL"


def test_a_missing_serial_device_fails_naming_the_device(tmp_path, capsys):
    missing = tmp_path / "ttyNOTHERE"
    t0 = time.monotonic()
    code, report, lines = doctor(
        write_config(tmp_path, str(missing)), tmp_path, capsys, HEARTBEAT_TIMEOUT_S
    )
    checks = by_name(report)
    assert code == ExitCode.FAILED
    assert checks["serial device"]["status"] == "FAIL"
    line = line_of(lines, "serial device")
    assert line.startswith("FAIL") and f"{missing} does not exist" in line
    assert checks["heartbeat"]["status"] == "FAIL" and "not tried" in checks["heartbeat"]["detail"]
    assert "RC_OVERRIDE_TIME" not in checks  # nothing to ask
    assert time.monotonic() - t0 < HEARTBEAT_TIMEOUT_S + 10.0  # no heartbeat wait


def test_no_heartbeat_fails_within_the_timeout(tmp_path, capsys):
    timeout_s = 1.5
    with open_pty_pair(tmp_path / "ttySILENT") as pair:  # nothing serves the master
        code, report, lines = doctor(write_config(tmp_path, pair.path), tmp_path, capsys, timeout_s)
    checks = by_name(report)
    assert code == ExitCode.FAILED
    assert checks["serial device"]["status"] == "PASS"
    hb = checks["heartbeat"]
    assert hb["status"] == "FAIL"
    assert timeout_s <= hb["elapsed_s"] < timeout_s + 1.0
    line = line_of(lines, "heartbeat")
    assert line.startswith("FAIL") and "no heartbeat from system 1 within 1.5 s" in line
    assert "nothing was received" in line  # the hint
    assert "vehicle type" not in checks


def test_every_check_passes_against_the_stub_over_udp(tmp_path, capsys):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    transport = UdpTransport("127.0.0.1", port, listen=True)
    transport.open()
    try:
        with serving(transport, stub_settings()):
            config = write_config(tmp_path, f"udpout:127.0.0.1:{port}")
            code, report, lines = doctor(config, tmp_path, capsys, HEARTBEAT_TIMEOUT_S)
    finally:
        transport.close()
    checks = by_name(report)
    assert code == ExitCode.OK, "\n".join(lines)
    assert "UDP endpoint" in checks["serial device"]["detail"]
    assert all(checks[p]["status"] == "PASS" for p in PARAMETERS)


def test_a_bad_config_exits_2_naming_file_and_key(tmp_path, capsys):
    config = tmp_path / "bad.toml"
    config.write_text(
        "[link]\nbaud = 115200\n[origin]\nfirst_fix = true\n[mission.goal]\nx = 1\ny = 2\n"
    )
    ap = cli.build_parser()
    args = ap.parse_args(["doctor", "--config", str(config)])
    assert args.func(args) == ExitCode.BAD_INPUT
    err = capsys.readouterr().err.strip()
    assert err == f"seadrone: {config}: link.endpoint: missing"


@pytest.mark.parametrize("backend", ["sqp", "rti"])
def test_the_fast_backends_are_loaded_and_answer_the_reference_steps(tmp_path, backend):
    if not DEFAULT_FAST_LIBRARY.exists():
        pytest.skip("no fast solver library (make build)")
    config = load_runtime_config(
        write_config(tmp_path, "udpout:127.0.0.1:9", solver={"backend": backend})
    )
    solver, fast = check_solver(config)
    assert solver.name == "solver" and solver.status is not Status.FAIL, solver
    assert fast.name == "fast solver" and fast.status is not Status.FAIL, fast
    assert fast.data["fast_steps"] >= 1


def test_a_missing_fast_library_fails_the_fast_line_only(tmp_path, monkeypatch):
    missing = tmp_path / "libseadrone_sqp.so"
    monkeypatch.setenv(FAST_LIBRARY_ENV, str(missing))
    config = load_runtime_config(
        write_config(tmp_path, "udpout:127.0.0.1:9", solver={"backend": "sqp"})
    )
    solver, fast = check_solver(config)
    assert solver.status is not Status.FAIL, solver
    assert fast.status is Status.FAIL and str(missing) in fast.detail
    assert "make build" in fast.action


def test_override_time_rules():
    assert judge_override_time(0.5, 0.5).status is Status.PASS
    assert judge_override_time(1.0, 0.5).status is Status.PASS
    assert judge_override_time(2.0, 0.5).status is Status.WARN
    for bad in (0.0, -1.0, 3.5):
        assert judge_override_time(bad, 0.5).status is Status.FAIL


def test_clock_before_the_build_fails():
    built = datetime(2025, 6, 1, tzinfo=UTC)
    assert check_clock(datetime(1970, 1, 1, 0, 1, tzinfo=UTC), built).status is Status.FAIL
    assert check_clock(datetime(2025, 6, 2, tzinfo=UTC), built).status is Status.PASS


def test_disk_checks_free_space_and_writability(tmp_path):
    config = load_runtime_config(write_config(tmp_path, "udpout:127.0.0.1:9"))
    (ok,) = check_disk(config)
    assert ok.status is Status.PASS and str(tmp_path / "log") in ok.detail
    (full,) = check_disk(config, min_free_bytes=2**62)
    assert full.status is Status.FAIL and "need" in full.detail
    (tmp_path / "log").chmod(0o500)
    try:
        (ro,) = check_disk(config)
    finally:
        (tmp_path / "log").chmod(0o700)
    if ro.status is Status.PASS:
        pytest.skip("running as root: every directory is writable")
    assert ro.status is Status.FAIL and "not writable" in ro.detail


def _plan(solve_ms: float, ok: bool = True) -> Any:
    from types import SimpleNamespace

    return SimpleNamespace(solve_ms=solve_ms, ok=ok, reason="" if ok else "injected")


@pytest.mark.parametrize(
    ("step_ms", "status"), [((5.0, 6.0, 7.0), "PASS"), ((150.0, 160.0, 170.0), "FAIL")]
)
def test_the_solver_timing_verdict_is_the_median_against_the_period(step_ms, status):
    """The doctor's speed rule on a real Pi, with synthetic times (no wall clock)."""
    c = REAL_TIMING_CHECK("solver", "cold 5 ms", [_plan(ms) for ms in step_ms], 100.0, {}, 0.1)
    assert c.status.value == status, c
    if status == "FAIL":
        assert "too slow" in c.action


def test_the_solver_timing_verdict_fails_unsolved_steps_whatever_their_speed():
    c = REAL_TIMING_CHECK("solver", "cold", [_plan(1.0), _plan(1.0, ok=False)], 100.0, {}, 0.1)
    assert c.status.value == "FAIL" and "not solved" in c.detail
