#!/usr/bin/env python3
"""Are two Monte-Carlo stores bit-identical on the encounters both hold?

    scripts/mc_compare.py out/mc10k out/mc200-ray

Compares every result column of mc_store.SCHEMA (the measurement columns wall_s and cpu_s
excluded) on the (seed, index) keys common to both; exit 1 if any row differs."""

import sys

from seadrone.runtime.evaluation.mc_store import RESULT_COLUMNS, Store


def main(a_dir: str, b_dir: str) -> int:
    a = {r["index"]: r for r in Store(a_dir).read_table().to_pylist()}
    b = {r["index"]: r for r in Store(b_dir).read_table().to_pylist()}
    both = sorted(set(a) & set(b))
    diff = [i for i in both if any(a[i][k] != b[i][k] for k in RESULT_COLUMNS)]
    span = f"indices {both[0]}..{both[-1]}" if both else "none"
    print(f"{a_dir} vs {b_dir}: {len(both)} common encounters ({span}), {len(diff)} differ")
    if diff:
        print("first differing indices:", diff[:10])
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
