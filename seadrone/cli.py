"""The ``seadrone`` command. Each sub-command imports only what it needs, so the runtime
commands work on a Pi without casadi; ``codegen`` and ``bench`` need the design extra.

Exit codes: 0 done, 1 ran but a check failed (``demo``), 2 bad input (file, key, reason
printed), 3 solver library missing or mismatched, 4 a needed extra is not installed.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_SOLVER, EXIT_MISSING_EXTRA = 0, 1, 2, 3, 4
REPO = Path(__file__).resolve().parent.parent
THESIS_SCENARIOS = REPO / "scenarios" / "thesis"


def _load(path: str, vessel: str | None):  # type: ignore[no-untyped-def]
    from seadrone.runtime.scenario import load_scenario, with_vessel

    sc = load_scenario(path)
    return with_vessel(sc, vessel) if vessel else sc


def _summary(r: dict) -> str:  # type: ignore[type-arg]
    sep = "-" if r["min_separation_m"] is None else f"{r['min_separation_m']:.2f}"
    head = "-" if r["heading_error_deg"] is None else f"{r['heading_error_deg']:.2f}"
    ttg = "-" if r["time_to_goal_s"] is None else f"{r['time_to_goal_s']:.1f}"
    return (
        f"{r['scenario']:<38} {r['profile']:<7} {str(r['reached']):<7} {ttg:>7} "
        f"{r['position_error_m']:>7.3f} {head:>7} {sep:>7} {r['collisions']:>4} "
        f"{r['solve_ms']['median']:>7.2f} {r['solve_ms']['p99']:>7.2f} {r['solver_failures']:>5}"
    )


SUMMARY_HEADER = (
    f"{'scenario':<38} {'profile':<7} {'reached':<7} {'t_goal':>7} {'pos_m':>7} "
    f"{'head°':>7} {'sep_m':>7} {'coll':>4} {'med_ms':>7} {'p99_ms':>7} {'fail':>5}"
)


def cmd_simulate(args: argparse.Namespace) -> int:
    from seadrone.runtime.metrics import write_csv_atomic, write_json_atomic
    from seadrone.runtime.simulate import simulate

    sc = _load(args.scenario, args.vessel)
    run = simulate(sc)
    if args.json:
        write_json_atomic(args.json, run.result)
    if args.csv:
        write_csv_atomic(args.csv, run.history)
    if args.plot:
        from seadrone.runtime.plot import plot_run

        plot_run(sc, run.history, args.plot)
    print(SUMMARY_HEADER)
    print(_summary(run.result))
    return EXIT_OK


def cmd_demo(args: argparse.Namespace) -> int:
    from seadrone.runtime.metrics import write_json_atomic
    from seadrone.runtime.plot import PlotUnavailable, plot_run
    from seadrone.runtime.simulate import simulate

    out = Path(args.out)
    files = sorted(THESIS_SCENARIOS.glob("*.toml"))
    print(SUMMARY_HEADER)
    ok = True
    for vessel in args.vessels:
        for f in files:
            sc = _load(str(f), vessel)
            run = simulate(sc)
            r = run.result
            write_json_atomic(out / f"{f.stem}.{sc.profile.name}.json", r)
            try:
                plot_run(sc, run.history, out / f"{f.stem}.{sc.profile.name}.png")
            except PlotUnavailable as e:
                print(f"(no plots: {e})", file=sys.stderr)
            print(_summary(r), flush=True)
            ok &= r["reached"] and r["collisions"] == 0
    print(f"results and plots in {out}/")
    return EXIT_OK if ok else EXIT_FAILED


def cmd_codegen(args: argparse.Namespace) -> int:
    from seadrone.design.codegen import main

    return main()


def cmd_bench(args: argparse.Namespace) -> int:
    from seadrone.design.bench import run_bench

    return run_bench(args)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="seadrone", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="closed-loop simulation of a scenario file")
    s.add_argument("scenario")
    s.add_argument("--json", help="write the result JSON here")
    s.add_argument("--csv", help="write the per-step history here")
    s.add_argument("--plot", help="write a PNG figure here (needs matplotlib)")
    s.add_argument("--vessel", help="use this profile instead of the scenario's")
    s.set_defaults(func=cmd_simulate)

    d = sub.add_parser("demo", help="run the thesis scenarios, print a table, write plots")
    d.add_argument("--out", default="out/demo")
    d.add_argument("--vessels", nargs="+", default=["thesis", "wamv"])
    d.set_defaults(func=cmd_demo)

    c = sub.add_parser("codegen", help="generate the C solver into generated/ (needs casadi)")
    c.set_defaults(func=cmd_codegen)

    b = sub.add_parser("bench", help="per-step solve time: seed approach vs generated solver")
    b.add_argument("--json", help="write the benchmark JSON here")
    b.add_argument("--scenario", default=str(THESIS_SCENARIOS / "stationary_obstacle_180kg.toml"))
    b.add_argument("--vessel", default=None)
    b.set_defaults(func=cmd_bench)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    from seadrone.firmware_bridge.settings import SettingsError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except SettingsError as e:
        print(f"seadrone: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ModuleNotFoundError as e:
        if e.name in ("casadi", "matplotlib"):
            extra = "design" if e.name == "casadi" else "plot"
            print(
                f"seadrone {args.command}: needs {e.name} (pip install 'seadrone-mpc[{extra}]')",
                file=sys.stderr,
            )
            return EXIT_MISSING_EXTRA
        raise
    except Exception as e:
        from seadrone.runtime.solver import SolverLoadError

        if isinstance(e, SolverLoadError):
            print(f"seadrone: {e}", file=sys.stderr)
            return EXIT_SOLVER
        raise


if __name__ == "__main__":
    raise SystemExit(main())
