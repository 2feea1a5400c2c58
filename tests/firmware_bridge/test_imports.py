"""firmware_bridge runs on the Pi: it may import only stdlib, numpy, pymavlink, pyserial and
pymap3d; never casadi, never the runtime or design packages (not even indirectly)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import seadrone.firmware_bridge as fb

BRIDGE = Path(fb.__file__).parent
ALLOWED_THIRD_PARTY = {"numpy", "pymavlink", "serial", "pymap3d"}


def direct_imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def test_bridge_modules_import_only_allowed_packages_directly():
    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    for path in sorted(BRIDGE.glob("*.py")):
        outside = direct_imports(path) - stdlib - ALLOWED_THIRD_PARTY
        assert not outside, f"{path.name} imports {sorted(outside)}"


def test_importing_the_bridge_never_loads_casadi_runtime_or_design():
    modules = sorted(
        f"seadrone.firmware_bridge.{p.stem}" for p in BRIDGE.glob("*.py") if p.stem != "__init__"
    )
    code = (
        "import importlib, json, sys\n"
        f"for name in {modules!r}: importlib.import_module(name)\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    loaded = json.loads(
        subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
        ).stdout
    )
    assert not [m for m in loaded if m.split(".")[0] == "casadi"]
    assert not [m for m in loaded if m.startswith(("seadrone.runtime", "seadrone.design"))]
