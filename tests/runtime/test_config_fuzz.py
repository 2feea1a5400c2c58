"""Seeded hypothesis fuzz of runtime configs (issue 13, item 5): 2,400 mutated configs from
config/example-boat.toml (keys deleted, renamed or added; values replaced by other types,
extremes, NaN, huge integers, hostile paths; the text truncated, re-encoded, sprinkled with
bytes): 0 tracebacks (only SettingsError), and every accepted config builds what
``run_runtime`` builds before the link opens (logging, solver, Link, Telemetry, session,
mission feed, ControlLoop) and the route and controller it builds at engagement."""

from __future__ import annotations

import copy
import logging
import math
import tomllib
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from seadrone.firmware_bridge.mavlink.link import Link
from seadrone.firmware_bridge.mavlink.telemetry import Telemetry, TelemetrySettings
from seadrone.firmware_bridge.vessel.frames import GeodeticOrigin
from seadrone.firmware_bridge.vessel.settings import SettingsError
from seadrone.runtime.control.controller import Controller
from seadrone.runtime.control.solver import MpcSolver
from seadrone.runtime.evaluation.hil import dump_toml
from seadrone.runtime.service.config import RuntimeConfig, load_runtime_config
from seadrone.runtime.service.feeds import MissionFeed
from seadrone.runtime.service.log import structured_logging
from seadrone.runtime.service.loop import ControlLoop
from seadrone.runtime.service.session import VehicleSession

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "config" / "example-boat.toml"
EXAMPLES = 2400
BASE = tomllib.loads(EXAMPLE.read_text())


def _paths(d: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    for k, v in d.items():
        out.append((*prefix, k))
        if isinstance(v, dict):
            out.extend(_paths(v, (*prefix, k)))
    return out


KEY_PATHS = _paths(BASE) + [("controller", "weights"), ("filter", "reacquire_fixes")]
HOSTILE_TEXT = [
    "/dev/zero",
    "/proc/self/status",
    "/tmp",
    "/",
    "x" * 300,
    "a\x00b",
    "../../../../etc/passwd",
    "thesis",
    "wamv",
    "",
    "\udcff",
    "é" * 200,
    "udpout:127.0.0.1:1",
    "udpin:0.0.0.0:0",
    "log/run.jsonl",
]
WEIGHT_TABLES = [
    {"position": 1e308},
    {"position": 5.0, "nonsense": 1.0},
    {"terminal_position": 0.0},
    {"thrust": -1.0},
    {"heading": math.nan},
]
values = st.one_of(
    st.integers(min_value=-(2**70), max_value=2**70),
    st.sampled_from([0, 1, -1, 2**63, 10**400, 255, 256, 65535, 9600, 115200]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e-9, 1e-6, 0.02, 0.1, 1.0, 1e308, -0.0, 5e-324]),
    st.booleans(),
    st.text(max_size=20),
    st.sampled_from(HOSTILE_TEXT),
    st.lists(st.integers(), max_size=3),
    st.sampled_from(WEIGHT_TABLES),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=2),
)


def _parent(d: dict[str, Any], path: tuple[str, ...]) -> dict[str, Any] | None:
    for k in path[:-1]:
        nxt = d.get(k)
        if not isinstance(nxt, dict):
            return None
        d = nxt
    return d


@st.composite
def mutated_config(draw: st.DrawFn, tmp: Path) -> bytes:
    data = copy.deepcopy(BASE)
    data["link"]["tlog_path"] = str(tmp / "run.tlog")
    data["link"].pop("signing_key_path")  # explicit: unsigned (the Pi's key is made at deploy)
    data["log"]["path"] = str(tmp / "run.jsonl")
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(KEY_PATHS))
        parent = _parent(data, path)
        if parent is None:
            continue
        op = draw(st.sampled_from(["set", "set", "nudge", "nudge", "delete", "rename", "add"]))
        key = path[-1]
        old = parent.get(key)
        if op == "nudge" and isinstance(old, int | float) and not isinstance(old, bool):
            # A plausible-looking change of a number (x 0.1 .. x 10): reaches the runtime.
            parent[key] = type(old)(old * draw(st.sampled_from([0.1, 0.5, 0.9, 1.1, 2.0, 10.0])))
        elif op in ("set", "nudge"):
            parent[key] = draw(values)
        elif op == "delete":
            parent.pop(key, None)
        elif op == "rename" and key in parent:
            parent[key + draw(st.sampled_from(["_", "s", "X"]))] = parent.pop(key)
        else:
            parent[draw(st.text(min_size=1, max_size=8))] = draw(values)
    try:
        text = dump_toml(data)
    except Exception:  # a value the writer cannot express: use TOML's own syntax
        text = EXAMPLE.read_text()
    raw = text.encode("utf-8", "surrogateescape")
    enc = draw(st.sampled_from(["utf8"] * 6 + ["latin1", "truncate", "bytes", "bom", "utf16"]))
    if enc == "latin1":
        raw = text.encode("latin-1", "replace")
    elif enc == "truncate":
        raw = raw[: draw(st.integers(0, len(raw)))]
    elif enc == "bytes":
        at = draw(st.integers(0, len(raw)))
        raw = raw[:at] + draw(st.binary(min_size=1, max_size=8)) + raw[at:]
    elif enc == "bom":
        raw = b"\xef\xbb\xbf" + raw
    elif enc == "utf16":
        raw = text.encode("utf-16", "surrogatepass")
    return raw


_SOLVERS: dict[tuple[Any, ...], MpcSolver] = {}


def _build_like_run_runtime(config: RuntimeConfig) -> None:
    """What ``run_runtime`` constructs before ``link.open()``, then the engagement's route
    and controller (without a link: nothing is opened or sent)."""
    with structured_logging(config.log.path, config.log.file_level, config.log.stderr_level):
        key = (
            config.vehicle.profile,
            tuple(sorted(config.controller.weights.items())),
            config.solver.backend,
        )
        solver = _SOLVERS.get(key)
        if solver is None:
            solver = MpcSolver.load(
                config.vehicle.profile,
                weights=config.controller.weights or None,
                backend=config.solver.backend,
            )
            _SOLVERS[key] = solver
        link = Link(config.link)
        s = config.safety
        telemetry = Telemetry(
            TelemetrySettings(
                origin=config.origin,
                max_position_age_s=s.max_telemetry_age_s,
                max_attitude_age_s=s.max_telemetry_age_s,
                max_local_age_s=s.max_telemetry_age_s,
            )
        )
        session = VehicleSession(link, config, False)
        feed = MissionFeed(link, config) if config.mission.source == "vehicle" else None
        loop = ControlLoop(config, solver, link, telemetry, session, mission_feed=feed)
        if config.mission.source == "local":
            origin = config.origin or GeodeticOrigin(63.4389, 10.3995, 0.0)
            route = config.mission_route((0.0, 0.0, 0.0, 0.0, 0.0, 0.0), origin)
            Controller.for_route(route, config.vehicle.profile, solver, config.controller)
        assert loop.period_s == config.controller.control_period_s


def test_2400_mutated_configs_give_no_traceback_and_every_accepted_one_builds(tmp_path):
    """2,400 seeded hypothesis examples (derandomized)."""
    counts = {"accepted": 0, "refused": 0}
    path = tmp_path / "boat.toml"

    @settings(
        max_examples=EXAMPLES,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    @given(mutated_config(tmp_path))
    def one(raw: bytes) -> None:
        path.write_bytes(raw)
        try:
            config = load_runtime_config(path)
        except SettingsError as e:
            assert str(e).startswith(str(path)) and "\n" not in str(e)
            counts["refused"] += 1
            return
        _build_like_run_runtime(config)
        counts["accepted"] += 1

    root = logging.getLogger()
    level = root.level
    try:
        one()
    finally:
        root.setLevel(level)
    assert counts["accepted"] + counts["refused"] >= EXAMPLES
    assert counts["accepted"] >= 200, counts  # the fuzz reaches the runtime, not just parsing
    print(f"config fuzz: {counts}")
