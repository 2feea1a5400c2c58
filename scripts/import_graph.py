#!/usr/bin/env python3
"""The project's import graph, read from the code (``ast``), never drawn by hand.

``scripts/import_graph.py`` prints the package-level graph as the text block that
``docs/architecture.md`` holds; ``--check`` exits 1 when that file is not current.
``tests/test_architecture.py`` enforces the rules below on the module-level graph.
"""

from __future__ import annotations

import ast
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
#: Installed package name -> folder in the repository (pyproject's package-dir).
FOLDERS = {
    "seadrone.design": "design",
    "seadrone.runtime": "runtime",
    "seadrone.firmware_bridge": "firmware_bridge",
    "seadrone.generated": "generated",
    "seadrone": "seadrone",
}
#: The packages the graph is drawn between (a module belongs to the longest that prefixes it).
PACKAGES = (
    "seadrone.cli",
    "seadrone.exit_codes",
    "seadrone.design",
    "seadrone.generated",
    "seadrone.firmware_bridge.vessel",
    "seadrone.firmware_bridge.mavlink",
    "seadrone.firmware_bridge.sitl",
    "seadrone.runtime.control",
    "seadrone.runtime.service",
    "seadrone.runtime.evaluation",
)
DOC = REPO / "docs" / "architecture.md"
BEGIN, END = "<!-- import-graph:begin -->", "<!-- import-graph:end -->"


@dataclass(frozen=True)
class Import:
    source: str  # importing module
    target: str  # imported module (project modules resolved to the module, not the name)
    lineno: int
    in_function: bool
    type_only: bool  # under ``if TYPE_CHECKING:``


def modules() -> dict[str, Path]:
    """Every project module by its installed dotted name."""
    out: dict[str, Path] = {}
    for package, folder in FOLDERS.items():
        root = REPO / folder
        for path in sorted(root.rglob("*.py")):
            rel = path.relative_to(root).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            name = ".".join([package, *parts])
            if package == "seadrone" and parts and parts[0] in ("design", "runtime"):
                continue
            out[name] = path
    return out


def _resolve(name: str, known: dict[str, Path]) -> str:
    """``from a.b import c``: ``a.b.c`` when that is a module, else ``a.b``."""
    return name if name in known else name.rsplit(".", 1)[0]


def imports(known: dict[str, Path] | None = None) -> list[Import]:
    known = known or modules()
    out: list[Import] = []
    for mod, path in known.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        out.extend(_imports_of(mod, tree, known))
    return out


def _imports_of(mod: str, tree: ast.AST, known: dict[str, Path]) -> list[Import]:
    found: list[Import] = []

    def visit(node: ast.AST, in_function: bool, type_only: bool) -> None:
        for child in ast.iter_child_nodes(node):
            fn = in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            tc = type_only or (
                isinstance(child, ast.If)
                and isinstance(child.test, ast.Name)
                and child.test.id == "TYPE_CHECKING"
            )
            if isinstance(child, ast.Import):
                for a in child.names:
                    found.append(Import(mod, a.name, child.lineno, in_function, type_only))
            elif isinstance(child, ast.ImportFrom) and child.module and child.level == 0:
                for a in child.names:
                    target = child.module
                    if target.startswith("seadrone"):
                        target = _resolve(f"{child.module}.{a.name}", known)
                    found.append(Import(mod, target, child.lineno, in_function, type_only))
            visit(child, fn, tc)

    visit(tree, False, False)
    return found


def package_of(module: str) -> str | None:
    best = None
    for p in PACKAGES:
        if (module == p or module.startswith(p + ".")) and (best is None or len(p) > len(best)):
            best = p
    return best


def package_graph(found: list[Import]) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = defaultdict(set)
    for i in found:
        a, b = package_of(i.source), package_of(i.target)
        if a and b and a != b:
            graph[a].add(b)
    return graph


def graph_text(graph: dict[str, set[str]]) -> str:
    def short(p: str) -> str:
        return p.removeprefix("seadrone.")

    lines = []
    for p in PACKAGES:
        targets = sorted(short(t) for t in graph.get(p, ()))
        lines.append(f"{short(p):<28} -> {', '.join(targets) if targets else '(nothing)'}")
    return "\n".join(lines)


def doc_block() -> str:
    return f"{BEGIN}\n```text\n{graph_text(package_graph(imports()))}\n```\n{END}"


def main(argv: list[str]) -> int:
    block = doc_block()
    if "--check" in argv:
        text = DOC.read_text(encoding="utf-8")
        current = text[text.index(BEGIN) : text.index(END) + len(END)]
        if current != block:
            print(f"{DOC}: the import graph is not current; run scripts/import_graph.py --write")
            return 1
        return 0
    if "--write" in argv:
        text = DOC.read_text(encoding="utf-8")
        start, end = text.index(BEGIN), text.index(END) + len(END)
        DOC.write_text(text[:start] + block + text[end:], encoding="utf-8")
        return 0
    print(block)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
