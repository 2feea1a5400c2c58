#!/usr/bin/env python3
"""The generated Ipopt's own calls of a closed loop, recorded once and replayed into any build
of the library, so that two builds can be counted (callgrind) and timed on the same calls.

    ipopt_replay.py record SCENARIO.toml --out calls.npz [--vessel wamv]    # needs casadi
    ipopt_replay.py replay LIB.so calls.npz [--first I] [--count N] [--out answers.npz]
    ipopt_replay.py compare A.npz B.npz
    ipopt_replay.py time OLD.so NEW.so calls.npz [--first I] [--count N] [--rounds R]

``record`` runs the bench's closed loop (``design/bench.py``'s ``timed_loop``, ``ipopt``
backend) and stores every call the binding made: warm or cold, parameters, guess,
multipliers and bounds. ``replay`` makes those calls to ``LIB.so`` (straight through cffi, no
controller) and stores the answers; under ``valgrind --tool=callgrind
--toggle-collect=mpc_ipopt`` it counts the solves alone. ``compare`` prints how far two
replays' answers are apart. ``time`` alternates the two libraries call by call in one process
(thread CPU time and wall time): a loaded machine inflates both alike. The recorded arrays
are read into memory once (an ``NpzFile`` decompresses a whole array on every access: that,
not the solve, was most of a call's time before). Run it beside an
``ipopt.opt`` with ``max_cpu_time 1e4`` under callgrind (the generated 0.5 s would stop it).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import cffi
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from seadrone.runtime.control.solver_types import cdef_from_header  # noqa: E402

HEADER = REPO / "generated" / "seadrone_mpc.h"
FIELDS = ("p", "w0", "lam_w0", "lam_g0", "ubw", "lbg")


def record(scenario: str, out: str, vessel: str | None) -> None:
    from seadrone.design import bench
    from seadrone.runtime.control.solver import MpcSolver
    from seadrone.runtime.evaluation.scenario import load_scenario, with_vessel

    sc = load_scenario(Path(scenario))
    if vessel:
        sc = with_vessel(sc, vessel)
    lt = bench.timed_loop(sc, "ipopt")
    calls = [c for step in lt.ipopt_calls for c in step]
    s = MpcSolver.load(sc.profile)
    arrays = {k: np.array([getattr(c, k) for c in calls]) for k in FIELDS}
    np.savez(out, warm=np.array([c.warm for c in calls]), lbw=s._lbw, ubg=s._ubg, **arrays)
    print(f"{out}: {len(calls)} calls, {sum(c.warm for c in calls)} warm")


class Library:
    def __init__(self, path: str) -> None:
        self.ffi = cffi.FFI()
        self.ffi.cdef(cdef_from_header(HEADER.read_text()))
        self.lib = self.ffi.dlopen(str(Path(path).resolve()))
        self.n_w, self.n_g = self.lib.seadrone_mpc_n_w(), self.lib.seadrone_mpc_n_g()

    def ptr(self, a: np.ndarray) -> Any:
        return self.ffi.cast("double *", self.ffi.from_buffer(a))

    def call(self, calls: Any, i: int) -> tuple[int, int, np.ndarray]:
        w, f, g = np.zeros(self.n_w), np.zeros(1), np.zeros(self.n_g)
        lam_w, lam_g = np.zeros(self.n_w), np.zeros(self.n_g)
        a = {k: np.ascontiguousarray(calls[k][i]) for k in FIELDS}
        lbw, ubg = np.ascontiguousarray(calls["lbw"]), np.ascontiguousarray(calls["ubg"])
        rc = self.lib.seadrone_mpc_solve(
            int(calls["warm"][i]),
            *(self.ptr(a[k]) for k in ("p", "w0", "lam_w0", "lam_g0")),
            self.ptr(lbw),
            self.ptr(a["ubw"]),
            self.ptr(a["lbg"]),
            self.ptr(ubg),
            *(self.ptr(x) for x in (w, f, g, lam_w, lam_g)),
        )
        return int(rc), int(self.lib.seadrone_mpc_last_iterations()), w


def replay(lib_path: str, calls_path: str, first: int, count: int, out: str | None) -> None:
    calls, lib = dict(np.load(calls_path)), Library(lib_path)
    answers = [lib.call(calls, i) for i in range(first, first + count)]
    rcs = [a[0] for a in answers]
    its = np.array([a[1] for a in answers])
    if out:
        np.savez(out, rc=np.array(rcs), it=its, w=np.array([a[2] for a in answers]))
    print(f"{count} calls from {first}: return codes {sorted(set(rcs))}, {its.mean():.2f} it.")


def compare(a_path: str, b_path: str) -> None:
    a, b = np.load(a_path), np.load(b_path)
    d = np.abs(a["w"] - b["w"]).max(axis=1)
    same = a["it"] == b["it"]
    print(f"{len(d)} calls: same iterations {int(same.sum())}, max |dw| {d.max():.3g}")


def timing(old: str, new: str, calls_path: str, first: int, count: int, rounds: int) -> None:
    calls, libs = dict(np.load(calls_path)), {"old": Library(old), "new": Library(new)}
    cpu: dict[str, list[float]] = {"old": [], "new": []}
    wall: dict[str, list[float]] = {"old": [], "new": []}
    for _ in range(rounds):
        for i in range(first, first + count):
            for name, lib in libs.items():
                t0, c0 = time.perf_counter(), time.thread_time()
                lib.call(calls, i)
                cpu[name].append((time.thread_time() - c0) * 1e3)
                wall[name].append((time.perf_counter() - t0) * 1e3)
    for name in libs:
        c, w = np.array(cpu[name]), np.array(wall[name])
        print(
            f"{name}: thread CPU median {np.median(c):.3f} p99 {np.percentile(c, 99):.3f} ms; "
            f"wall median {np.median(w):.3f} p99 {np.percentile(w, 99):.3f} ms ({c.size} solves)"
        )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("scenario")
    r.add_argument("--out", required=True)
    r.add_argument("--vessel")
    p = sub.add_parser("replay")
    p.add_argument("lib")
    p.add_argument("calls")
    p.add_argument("--first", type=int, default=0)
    p.add_argument("--count", type=int, default=40)
    p.add_argument("--out")
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    t = sub.add_parser("time")
    t.add_argument("old")
    t.add_argument("new")
    t.add_argument("calls")
    t.add_argument("--first", type=int, default=1)
    t.add_argument("--count", type=int, default=400)
    t.add_argument("--rounds", type=int, default=2)
    a = ap.parse_args()
    if a.cmd == "record":
        record(a.scenario, a.out, a.vessel)
    elif a.cmd == "replay":
        replay(a.lib, a.calls, a.first, a.count, a.out)
    elif a.cmd == "compare":
        compare(a.a, a.b)
    else:
        timing(a.old, a.new, a.calls, a.first, a.count, a.rounds)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
