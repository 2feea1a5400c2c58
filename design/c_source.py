"""Editing generated C source: fill a template's ``@NAME@`` slots, splice at an anchor that
must occur exactly once (so a CasADi upgrade that moves it fails loudly, not silently)."""

from __future__ import annotations

from typing import Any


def splice(src: str, anchor: str, replacement: str) -> str:
    count = src.count(anchor)
    if count != 1:
        raise RuntimeError(f"codegen splice point found {count} times, expected once: {anchor!r}")
    return src.replace(anchor, replacement)


def fill(template: str, **values: Any) -> str:
    for k, v in values.items():
        template = template.replace(f"@{k}@", str(v))
    return template
