"""The import graph is a contract (docs/architecture.md): which package may import which,
no import circles, and no function-level imports that would hide either. Read from the code
by ``scripts/import_graph.py``; the bridge's own import test runs it in a subprocess too."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("import_graph", REPO / "scripts/import_graph.py")
assert _spec is not None and _spec.loader is not None
graph = importlib.util.module_from_spec(_spec)
sys.modules["import_graph"] = graph
_spec.loader.exec_module(graph)

FB = "seadrone.firmware_bridge"
RT = "seadrone.runtime"
#: package -> the project packages it may import (besides itself).
ALLOWED = {
    "seadrone.generated": set(),
    f"{FB}.vessel": set(),
    f"{FB}.mavlink": {f"{FB}.vessel"},
    f"{FB}.sitl": {f"{FB}.vessel", f"{FB}.mavlink"},
    f"{RT}.control": {f"{FB}.vessel", "seadrone.generated"},
    f"{RT}.service": {f"{FB}.vessel", f"{FB}.mavlink", f"{RT}.control", "seadrone.generated"},
    f"{RT}.evaluation": {
        f"{FB}.vessel",
        f"{FB}.mavlink",
        f"{FB}.sitl",
        f"{RT}.control",
        f"{RT}.service",
        "seadrone.generated",
    },
    "seadrone.design": {f"{FB}.vessel", "seadrone.generated"},
}
#: The design modules that drive the runtime: the benchmark, and the identification proof
#: (issue 16: it flies manoeuvres with the lockstep harness and fits them with casadi).
BENCH = "seadrone.design.bench"
BENCH_EXTRA = {f"{RT}.control", f"{RT}.evaluation"}
#: module -> what it may import beyond its package's rule; identify_proof also reads the
#: flight logs it flies (firmware_bridge.mavlink.flight_log).
RUNTIME_DRIVERS = {
    BENCH: BENCH_EXTRA,
    # the bench's acados stack drives the runtime's controller with acados in its place
    "seadrone.design.bench_acados": {f"{RT}.control"},
    "seadrone.design.identify_proof": BENCH_EXTRA | {f"{FB}.mavlink"},
}
#: Third-party packages each part may use (stdlib always). The Pi's parts stay light.
PI_THIRD_PARTY = {"numpy", "pymavlink", "serial", "pymap3d"}
THIRD_PARTY = {
    "seadrone.generated": set(),
    f"{FB}.vessel": {"numpy", "pymap3d"},
    f"{FB}.mavlink": PI_THIRD_PARTY,
    f"{FB}.sitl": PI_THIRD_PARTY,
    f"{RT}.control": PI_THIRD_PARTY | {"cffi", "shapely"},
    f"{RT}.service": PI_THIRD_PARTY | {"cffi", "shapely"},
    # pyarrow, tqdm (extra `mc`) and ray (extra `scale`): the Monte-Carlo's store, progress
    # bar and cluster engine, optional; the Pi installs none of them.
    f"{RT}.evaluation": PI_THIRD_PARTY
    | {"cffi", "shapely", "matplotlib", "pyarrow", "tqdm", "ray"},
    # shapely: the bench's hazard case builds its HazardMap (design/bench.py).
    "seadrone.design": {"numpy", "casadi", "shapely"},
}
#: Only the command line loads its commands lazily (start-up time, and no casadi for the
#: runtime's commands); everywhere else an import is at the top of the module.
LAZY_IMPORTS_ALLOWED = {"seadrone.cli"}

FOUND = graph.imports()
STDLIB = set(sys.stdlib_module_names) | {"__future__"}


def _project(i) -> bool:
    return i.target.startswith("seadrone")


def test_each_package_imports_only_the_packages_below_it():
    bad = []
    for i in filter(_project, FOUND):
        src, dst = graph.package_of(i.source), graph.package_of(i.target)
        if src in (None, "seadrone.cli") or dst in (src, "seadrone.exit_codes"):
            continue
        allowed = ALLOWED[src] | RUNTIME_DRIVERS.get(i.source, set())
        if dst not in allowed:
            bad.append(f"{i.source}:{i.lineno} imports {i.target} ({src} -> {dst})")
    assert not bad, "\n".join(bad)


def test_each_package_uses_only_its_third_party_packages():
    bad = []
    for i in FOUND:
        top = i.target.split(".")[0]
        src = graph.package_of(i.source)
        if top in STDLIB or top == "seadrone" or src in (None, "seadrone.cli"):
            continue
        if top not in THIRD_PARTY[src]:
            bad.append(f"{i.source}:{i.lineno} imports {i.target}")
    assert not bad, "\n".join(bad)


def test_no_import_circles_between_modules():
    edges: dict[str, set[str]] = {}
    for i in filter(_project, FOUND):
        if not i.type_only and i.target != i.source:
            edges.setdefault(i.source, set()).add(i.target)
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def walk(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                cycles.append([*path[path.index(nxt) :], nxt] if nxt in path else [node, nxt])
            elif nxt not in state:
                walk(nxt, [*path, nxt])
        state[node] = 2

    for m in sorted(edges):
        if m not in state:
            walk(m, [m])
    assert not cycles, "\n".join(" -> ".join(c) for c in cycles)


def test_project_imports_are_at_module_level_outside_the_cli():
    lazy = [
        f"{i.source}:{i.lineno} imports {i.target}"
        for i in filter(_project, FOUND)
        if i.in_function and i.source not in LAZY_IMPORTS_ALLOWED
    ]
    assert not lazy, "\n".join(lazy)


def test_the_architecture_page_holds_the_current_import_graph():
    assert graph.main(["--check"]) == 0


def test_importing_the_boat_side_never_loads_casadi_evaluation_sitl_or_design():
    """What ships to the Pi (control, service, mavlink, vessel), imported in a fresh
    interpreter, pulls in none of the workstation's code."""
    boat = sorted(
        m
        for m in graph.modules()
        if graph.package_of(m)
        in (f"{RT}.control", f"{RT}.service", f"{FB}.mavlink", f"{FB}.vessel")
    )
    code = (
        "import importlib, json, sys\n"
        f"for name in {boat!r}: importlib.import_module(name)\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    loaded = json.loads(
        subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
        ).stdout
    )
    workstation = (f"{RT}.evaluation", f"{FB}.sitl", "seadrone.design", "casadi", "matplotlib")
    assert not [m for m in loaded if m.startswith(workstation)]


def test_mypy_checks_calls_across_the_package_boundary(tmp_path):
    """`make lint` runs mypy on the installed names (scripts/mypy-view), so a bad call from
    the boat service into the bridge is an error, not an ``Any``."""
    view = tmp_path / "view"
    subprocess.run([str(REPO / "scripts/mypy-view"), str(view)], check=True, timeout=60)
    probe = view / "seadrone" / "_boundary_probe.py"
    probe.write_text(
        "from seadrone.firmware_bridge.mavlink.actuators import ThrustCommander\n\n\n"
        "def bad(commander: ThrustCommander) -> None:\n"
        '    commander.send_thrust("port", None, gate=42, bogus=1)\n'
    )
    out = subprocess.run(
        [sys.executable, "-m", "mypy", "--config-file", str(REPO / "pyproject.toml")]
        + ["--follow-imports=silent", "--cache-dir", str(tmp_path / "cache")]
        + ["-m", "seadrone._boundary_probe"],
        cwd=view,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 1, out.stdout + out.stderr
    assert 'Argument 1 to "send_thrust"' in out.stdout
    assert 'Unexpected keyword argument "bogus"' in out.stdout
