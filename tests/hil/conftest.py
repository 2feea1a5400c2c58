"""A rig for the runtime's fault tests: the SITL stub in this process (so the test can read its
truth and cut, pause or restore its end of the line), `seadrone run --sim-arm` as a child
process on the other end of a pty, exactly as on the Pi.

Every wait is bounded; everything started here is stopped at teardown.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from seadrone.firmware_bridge.mavlink.codec import Codec
from seadrone.firmware_bridge.mavlink.transport import FdTransport
from seadrone.firmware_bridge.sitl.pty import PtyPair, open_pty_pair
from seadrone.firmware_bridge.sitl.stub import SitlStub
from seadrone.runtime.evaluation.hil import (
    RUNTIME_NICE,
    LineCollector,
    dump_toml,
    prioritise,
    recommended_stub_settings,
    runtime_command,
    runtime_config_for_scenario,
    world_from_scenario,
)
from seadrone.runtime.evaluation.lockstep import LockstepRig, rig_for_scenario
from seadrone.runtime.evaluation.scenario import load_scenario
from tests.firmware_bridge.conftest import mavutil_v2  # noqa: F401  (a fixture)

#: Bounds for waits on a loaded 2-core machine; not timing claims.
WAIT_S = 60.0
GCS_SYSTEM = 255

#: Far enough that the boat is under way for the whole test.
LONG_RUN_SCENARIO = """
name = "hil-fault-long-run"
vessel = "wamv"
duration_s = 600.0

[start]
x = 0.0
y = 0.0
yaw_deg = 90.0

[goal]
x = 0.0
y = 400.0
"""


def full_suite_selected(config: pytest.Config) -> bool:
    """``SEADRONE_HIL_FULL=1`` or a ``-m`` expression that names ``hil_full``."""
    return os.environ.get("SEADRONE_HIL_FULL") == "1" or "hil_full" in str(
        config.getoption("markexpr", "")
    )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "hil_full: the rest of a real-time HIL suite beyond its default subset; runs with "
        "SEADRONE_HIL_FULL=1 (make hil) or -m naming hil_full",
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """``hil_full`` items are skipped unless asked for: each is minutes of real time."""
    if full_suite_selected(config):
        return
    skip = pytest.mark.skip(reason="real-time HIL beyond the default subset: SEADRONE_HIL_FULL=1")
    for item in items:
        if item.get_closest_marker("hil_full") is not None:
            item.add_marker(skip)


def wait_until(predicate: Callable[[], bool], timeout_s: float = WAIT_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())


@dataclass
class Override:
    received_s: float
    port_us: int
    starboard_us: int


class RigTransport:
    """The stub's end of the line, with the switches the fault tests need.

    ``paused``: everything the stub sends is dropped (its telemetry "stops"); ``cut()`` /
    ``restore()``: the pty disappears and a new one appears under the same name. Every
    RC_CHANNELS_OVERRIDE that arrives is also decoded here, with its arrival time.
    """

    def __init__(self, pair: PtyPair) -> None:
        self.pair: PtyPair | None = pair
        self.inner: FdTransport | None = FdTransport(pair.master_fd, "pty")
        self.paused = False
        self.overrides: list[Override] = []
        self._tap = Codec(1, 1)
        self._lock = threading.Lock()
        self._link_name = pair.path

    @property
    def description(self) -> str:
        return "rig"

    @property
    def is_open(self) -> bool:
        return True  # the stub must keep running while the line is cut

    def open(self) -> None:
        pass

    def close(self) -> None:
        self.cut()

    def read(self, timeout_s: float) -> bytes:
        inner = self.inner
        if inner is None:
            time.sleep(min(timeout_s, 0.02))
            return b""
        try:
            data = inner.read(timeout_s)
        except OSError:
            return b""
        now = time.monotonic()
        for msg in self._tap.decode(data):
            if msg.get_type() == "RC_CHANNELS_OVERRIDE" and msg.get_srcSystem() == GCS_SYSTEM:
                with self._lock:
                    self.overrides.append(Override(now, msg.chan1_raw, msg.chan3_raw))
        return data

    def write(self, data: bytes) -> bool:
        inner = self.inner
        if inner is None or self.paused:
            return True  # swallowed: on the wire, silence
        try:
            return inner.write(data)
        except OSError:
            return False

    def cut(self) -> None:
        pair, self.pair, self.inner = self.pair, None, None
        if pair is not None:
            pair.close()

    def restore(self) -> None:
        pair = open_pty_pair(self._link_name)
        self.pair = pair
        self.inner = FdTransport(pair.master_fd, "pty")

    def overrides_since(self, t_s: float) -> list[Override]:
        with self._lock:
            return [o for o in self.overrides if o.received_s >= t_s]


@dataclass
class Rig:
    stub: SitlStub
    line: RigTransport
    proc: subprocess.Popen[str]
    out: LineCollector
    work: Path
    neutral_us: int
    config: dict[str, Any] = field(default_factory=dict)

    def events(self, name: str) -> list[dict[str, Any]]:
        return [e for e in self.out.events() if e.get("event") == name]

    def wait_event(self, name: str, timeout_s: float = WAIT_S) -> dict[str, Any]:
        event = self.out.wait_event(name, timeout_s)
        assert event is not None, f"no {name!r} event; log tail:\n" + "\n".join(
            self.out.lines[-15:]
        )
        return event

    def wait_driving(self, timeout_s: float = WAIT_S) -> None:
        """Until the runtime's overrides move the thrusters."""
        assert wait_until(
            lambda: any(
                o.port_us != self.neutral_us or o.starboard_us != self.neutral_us
                for o in self.line.overrides_since(time.monotonic() - 0.5)
            ),
            timeout_s,
        ), "the runtime never drove the boat:\n" + "\n".join(self.out.lines[-15:])

    def stop(self) -> int | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=15.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=15.0)
        self.out.join(2.0)
        return self.proc.returncode


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Callable[..., Rig]]:
    """``rig(**safety)`` -> a running stub + runtime, driving towards a far goal."""
    rigs: list[Rig] = []

    def start(**safety: Any) -> Rig:
        scenario_path = tmp_path / "long_run.toml"
        scenario_path.write_text(LONG_RUN_SCENARIO)
        sc = load_scenario(scenario_path)
        pair = open_pty_pair(tmp_path / "ttyHIL")
        line = RigTransport(pair)
        stub = SitlStub(world_from_scenario(sc, seed=7), line, recommended_stub_settings())
        config = runtime_config_for_scenario(
            sc,
            pair.path,
            115200,
            "wamv",
            tlog_path=str(tmp_path / "runtime.tlog"),
            log_path=str(tmp_path / "runtime.jsonl"),
            safety_overrides=safety,
        )
        config_path = tmp_path / "runtime.toml"
        config_path.write_text(dump_toml(config))
        stub.start()
        proc = subprocess.Popen(
            runtime_command(config_path, tmp_path / "summary.json"),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert proc.stderr is not None
        prioritise(proc.pid, RUNTIME_NICE)
        r = Rig(stub, line, proc, LineCollector(proc.stderr), tmp_path, sc.profile.pwm.neutral_us)
        r.config = config
        rigs.append(r)
        return r

    yield start
    for r in rigs:
        with contextlib.suppress(Exception):
            r.stop()
        r.stub.stop()


@pytest.fixture
def driving_rig(tmp_path: Path) -> Iterator[Callable[..., LockstepRig]]:
    """``driving_rig(settle_s=0.0, **rig_options)``: the long run in lockstep with seed 7,
    started and driving (asserted), ``settle_s`` more of simulated time; stopped after the test.
    ``rig_options`` go to ``rig_for_scenario`` (e.g. ``safety_overrides``)."""
    rigs: list[LockstepRig] = []

    def start(settle_s: float = 0.0, **rig_options: Any) -> LockstepRig:
        path = tmp_path / f"long_run_{len(rigs)}.toml"
        path.write_text(LONG_RUN_SCENARIO)
        r = rig_for_scenario(load_scenario(path), seed=7, **rig_options)
        rigs.append(r.start())
        assert r.run_until(r.driving, 30.0), "the runtime never drove the boat"
        if settle_s > 0.0:
            r.run_for(settle_s)
        return r

    yield start
    for r in rigs:
        r.stop()
