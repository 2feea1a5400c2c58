#!/usr/bin/env python3
"""Where a tick's instructions go: callgrind's self cost summed per ELF object (library).

    callgrind_by_object.py SHORT.out LONG.out TICKS [--functions N]

SHORT.out and LONG.out are callgrind files of two ``tick_probe.py replay`` runs whose lengths
differ by TICKS (``make pi-instructions`` uses 10 and 30: TICKS = 20). The per-tick figure
is their difference over TICKS, so start-up (imports, library load, the cold first solve)
drops out, as in ``deploy/pi-check.sh``. Prints the total, then each object's share (MUMPS,
BLAS, libgfortran, Ipopt, CPython, numpy, the generated solver ...), then the top functions.
Stdlib only, so it runs where valgrind runs (the arm64 root too).
"""

from __future__ import annotations

import argparse
import re
import sys
from collections import Counter
from pathlib import Path

_NAMED = re.compile(r"\((\d+)\)(?: (.*))?")


def self_costs(path: Path) -> tuple[int, Counter[str], Counter[tuple[str, str]]]:
    """(totals, self Ir per object, self Ir per (object, function)) of one callgrind file."""
    names: dict[str, dict[str, str]] = {"ob": {}, "fn": {}}

    def name(kind: str, text: str) -> str:
        m = _NAMED.match(text)
        if not m:
            return text
        key, full = m.groups()
        if full is not None:
            names[kind][key] = full
        return names[kind].get(key, key)

    by_ob: Counter[str] = Counter()
    by_fn: Counter[tuple[str, str]] = Counter()
    ob = fn = "?"
    total = 0
    after_calls = False
    with path.open() as f:
        for line in f:
            head = line[:4]
            if line.startswith("ob="):
                ob = name("ob", line[3:].strip())
            elif line.startswith("fn="):
                fn = name("fn", line[3:].strip())
            elif head == "cob=":
                name("ob", line[4:].strip())
            elif head == "cfn=":
                name("fn", line[4:].strip())
            elif line.startswith("calls="):
                after_calls = True  # the next cost line is the call's inclusive cost
            elif line.startswith("totals:"):
                total = int(line.split()[1])
            elif line[:1].isdigit() or line[:1] in "+-*":
                parts = line.split()
                if len(parts) < 2:
                    continue
                if after_calls:
                    after_calls = False
                    continue
                cost = int(parts[1])
                by_ob[ob] += cost
                by_fn[ob, fn] += cost
    return total, by_ob, by_fn


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("short", type=Path)
    ap.add_argument("long", type=Path)
    ap.add_argument("ticks", type=int, help="how many more ticks LONG replayed than SHORT")
    ap.add_argument("--functions", type=int, default=15, help="top functions to list")
    args = ap.parse_args(argv)
    t0, ob0, fn0 = self_costs(args.short)
    t1, ob1, fn1 = self_costs(args.long)
    n = args.ticks
    per_tick = (t1 - t0) / n
    print(f"per tick: {per_tick / 1e6:.2f} M instructions")
    objects = Counter({k: (v - ob0.get(k, 0)) / n for k, v in ob1.items()})
    for k, v in objects.most_common(12):
        print(f"  {v / 1e6:8.2f} M {100 * v / per_tick:5.1f} %  {k.rsplit('/', 1)[-1]}")
    if args.functions:
        print("top functions (self):")
        funcs = Counter({k: (v - fn0.get(k, 0)) / n for k, v in fn1.items()})
        for (o, f), v in funcs.most_common(args.functions):
            lib = o.rsplit("/", 1)[-1]
            print(f"  {v / 1e6:8.2f} M {100 * v / per_tick:5.1f} %  {lib}: {f[:80]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
