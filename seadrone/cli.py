"""The ``seadrone`` command. Each sub-command imports only what it needs, so the runtime
commands work on a Pi without casadi; ``codegen`` and ``bench`` need the design extra.

Exit codes: 0 done, 1 ran but a check failed (``demo``), 2 bad input (file, key, reason
printed), 3 solver library missing or mismatched, 4 a needed extra is not installed.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from seadrone.firmware_bridge.vessel.frames import GeodeticOrigin
    from seadrone.runtime.evaluation.results import ResultJson, TrafficFreeTimes
    from seadrone.runtime.evaluation.scenario import Scenario

from seadrone.exit_codes import ExitCode
from seadrone.firmware_bridge.vessel.frames import SIMULATION_ORIGIN
from seadrone.runtime.control.solver_types import BACKENDS

#: Where `doctor` looks by default: where `make deploy` installs the config.
DOCTOR_CONFIG = "/etc/seadrone/seadrone.toml"
#: What the boat's install (deploy/payload.sh) leaves out.
WORKSTATION_PACKAGES = (
    "seadrone.design",
    "seadrone.runtime.evaluation",
    "seadrone.firmware_bridge.sitl",
)
ORIGIN_TEXT = f"{SIMULATION_ORIGIN.latitude_deg},{SIMULATION_ORIGIN.longitude_deg}"
REPO = Path(__file__).resolve().parent.parent
THESIS_SCENARIOS = REPO / "scenarios" / "thesis"
#: The world beyond AIS (issue 15): charted hazards and the fence, perception.
WORLD_SCENARIOS = (REPO / "scenarios" / "world", REPO / "scenarios" / "perception")


def _load(path: str, vessel: str | None) -> Scenario:
    from seadrone.runtime.evaluation.scenario import load_scenario, with_vessel

    sc = load_scenario(path)
    return with_vessel(sc, vessel) if vessel else sc


def _summary(r: ResultJson) -> str:
    sep = "-" if r["min_separation_m"] is None else f"{r['min_separation_m']:.2f}"
    head = "-" if r["heading_error_deg"] is None else f"{r['heading_error_deg']:.2f}"
    ttg = "-" if r["time_to_goal_s"] is None else f"{r['time_to_goal_s']:.1f}"
    return (
        f"{r['scenario']:<38} {r['profile']:<7} {str(r['reached']):<7} {ttg:>7} "
        f"{r['position_error_m']:>7.3f} {head:>7} {sep:>7} {r['collisions']:>4} "
        f"{r['solve_ms']['median']:>7.2f} {r['solve_ms']['p99']:>7.2f} {r['solver_failures']:>5}"
    )


def _world_summary(r: ResultJson) -> str:
    """Hazards (contacts, fence breaches, least hull-hazard distance against the clearance)
    and perception (false alarms, confirmed tracks) of one run; '-' where it has none."""
    hz, pc = r.get("hazards"), r.get("perception")
    cols = ["-"] * 5
    if hz is not None:
        least = "-" if hz["min_distance_m"] is None else f"{hz['min_distance_m']:.2f}"
        cols = [
            str(hz["contact_steps"]),
            str(hz["fence_breach_steps"]),
            least,
            f"{hz['clearance_m']:g}",
            str(hz["clearance_kept"]),
        ]
    fa = "-" if pc is None else str(pc["false_alarms"])
    conf = "-" if pc is None else str(pc["confirmed"])
    return (
        f"{r['scenario']:<38} {cols[0]:>8} {cols[1]:>8} {cols[2]:>7} {cols[3]:>7} "
        f"{cols[4]:>5} {fa:>6} {conf:>9}"
    )


WORLD_HEADER = (
    f"{'world':<38} {'contacts':>8} {'breaches':>8} {'least_m':>7} {'clear_m':>7} "
    f"{'kept':>5} {'false':>6} {'confirmed':>9}"
)


SUMMARY_HEADER = (
    f"{'scenario':<38} {'profile':<7} {'reached':<7} {'t_goal':>7} {'pos_m':>7} "
    f"{'head°':>7} {'sep_m':>7} {'coll':>4} {'med_ms':>7} {'p99_ms':>7} {'fail':>5}"
)


def cmd_simulate(args: argparse.Namespace) -> int:
    from seadrone.firmware_bridge.vessel.settings import write_json_atomic
    from seadrone.runtime.evaluation.results import write_csv_atomic
    from seadrone.runtime.evaluation.simulate import simulate

    sc = _load(args.scenario, args.vessel)
    run = simulate(sc, backend=args.solver)
    if args.json:
        write_json_atomic(args.json, run.result)
    if args.csv:
        write_csv_atomic(args.csv, run.history)
    if args.plot:
        from seadrone.runtime.evaluation.plot import plot_run

        plot_run(sc, run.history, args.plot)
    print(SUMMARY_HEADER)
    print(_summary(run.result))
    return ExitCode.OK


def _demo_row(f: Path, vessel: str | None, out: Path, traffic_free: TrafficFreeTimes) -> ResultJson:
    """One scenario of the demo: simulated, its JSON and plot under ``out``, its table row."""
    from seadrone.firmware_bridge.vessel.settings import write_json_atomic
    from seadrone.runtime.evaluation.plot import PlotUnavailable, plot_run
    from seadrone.runtime.evaluation.simulate import simulate

    sc = _load(str(f), vessel)
    run = simulate(sc, traffic_free=traffic_free)
    r = run.result
    write_json_atomic(out / f"{f.stem}.{sc.profile.name}.json", r)
    try:
        plot_run(sc, run.history, out / f"{f.stem}.{sc.profile.name}.png")
    except PlotUnavailable as e:
        print(f"(no plots: {e})", file=sys.stderr)
    print(_summary(r), flush=True)
    return r


def cmd_demo(args: argparse.Namespace) -> int:
    from seadrone.runtime.evaluation.simulate import traffic_free_times

    out = Path(args.out)
    files = sorted(THESIS_SCENARIOS.glob("*.toml"))
    print(SUMMARY_HEADER)
    ok = True
    traffic_free = traffic_free_times()  # scenarios that share a route share its twin run
    for vessel in args.vessels:
        for f in files:
            r = _demo_row(f, vessel, out, traffic_free)
            ok &= r["reached"] and r["collisions"] == 0
    # The world rows: each on its own vessel, with what it must show beside the table's row.
    world: list[ResultJson] = []
    for f in sorted(p for d in WORLD_SCENARIOS for p in d.glob("*.toml")):
        r = _demo_row(f, None, out, traffic_free)
        world.append(r)
        hz = r.get("hazards")
        ok &= r["reached"] and r["collisions"] == 0
        ok &= hz is None or (hz["contact_steps"] == 0 and hz["clearance_kept"])
    print(WORLD_HEADER)
    for r in world:
        print(_world_summary(r))
    print(f"results and plots in {out}/")
    return ExitCode.OK if ok else ExitCode.FAILED


def cmd_run(args: argparse.Namespace) -> int:
    from seadrone.runtime.service.config import load_runtime_config
    from seadrone.runtime.service.loop import run_runtime

    config = load_runtime_config(args.config)
    return run_runtime(config, sim_arm=args.sim_arm, summary_path=args.summary)


def _origin(text: str) -> GeodeticOrigin:
    from seadrone.firmware_bridge.mavlink.telemetry import GeodeticOrigin
    from seadrone.firmware_bridge.vessel.settings import SettingsError

    try:
        lat, lon = (float(v) for v in text.split(","))
        return GeodeticOrigin(lat, lon)
    except ValueError:
        raise SettingsError("--origin", "", f"expected LAT,LON in degrees, got {text!r}") from None


def cmd_sitl(args: argparse.Namespace) -> int:
    from seadrone.firmware_bridge.mavlink.codec import SigningKeyError, load_signing_key
    from seadrone.firmware_bridge.mavlink.transport import (
        FdTransport,
        SerialTransport,
        Transport,
        UdpTransport,
    )
    from seadrone.firmware_bridge.sitl.pty import PtyPair, open_pty_pair
    from seadrone.firmware_bridge.sitl.stub import StubSettings
    from seadrone.firmware_bridge.vessel.settings import SettingsError
    from seadrone.runtime.evaluation.hil import (
        SerialLineEmulation,
        recommended_stub_settings,
        sitl_main,
    )

    sc = _load(args.scenario, args.vessel)
    origin = _origin(args.origin)
    key = None
    if args.signing_key:
        try:
            key = load_signing_key(args.signing_key)
        except SigningKeyError as e:
            raise SettingsError(args.signing_key, "", str(e)) from None
    settings = (
        StubSettings(signing_key=key)
        if args.default_params
        else recommended_stub_settings(signing_key=key)
    )
    pty: PtyPair | None = None
    transport: Transport
    if args.udp:
        host, _, port = args.udp.rpartition(":")
        if not host or not port.isdigit():
            raise SettingsError("--udp", "", f"expected HOST:PORT, got {args.udp!r}")
        transport = UdpTransport(host, int(port), listen=True)
    elif args.serial:
        transport = SerialTransport(args.serial, args.baud or 57600)
    else:
        pty = open_pty_pair(args.pty or None)
        transport = FdTransport(pty.master_fd, f"pty:{pty.path}")
        if args.baud:
            transport = SerialLineEmulation(transport, args.baud)
    try:
        transport.open()
    except OSError as e:
        print(f"seadrone sitl: cannot open {transport.description}: {e}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    where = (
        f"pty:{pty.path}"
        if pty is not None
        else f"udpin:{transport.host}:{transport.port}"
        if isinstance(transport, UdpTransport)
        else transport.description
    )
    try:
        return sitl_main(
            sc, transport, where, args.seed, not args.no_noise, origin, args.duration, settings
        )
    finally:
        if pty is not None:
            pty.close()


def cmd_hil(args: argparse.Namespace) -> int:
    from seadrone.firmware_bridge.vessel.settings import write_json_atomic
    from seadrone.runtime.evaluation.hil import HilError, HilOptions, run_hil

    sc = _load(args.scenario, args.vessel)
    options = HilOptions(
        baud=args.baud,
        position_tolerance_m=args.position_tolerance,
        heading_tolerance_deg=args.heading_tolerance,
        seed=args.seed,
        noise=not args.no_noise,
        origin=_origin(args.origin),
        vessel_spec=args.vessel,
        log_dir=args.log_dir,
        deadline_s=args.deadline,
        solver_backend=args.solver,
    )
    try:
        if args.lockstep:
            from seadrone.runtime.evaluation.lockstep import run_lockstep

            run = run_lockstep(sc, options)  # simulated time, in this process
        else:
            run = run_hil(sc, options)
    except HilError as e:
        print(f"seadrone hil: {e}", file=sys.stderr)
        return ExitCode.FAILED
    r = run.result
    if args.json:
        write_json_atomic(args.json, r)
    if args.plot:
        from seadrone.runtime.evaluation.plot import plot_run

        title = "HIL lockstep" if args.lockstep else f"HIL {args.baud} baud"
        plot_run(run.scenario, run.history, args.plot, title=title)
    print(HIL_HEADER)
    print(_hil_summary(r))
    if run.runtime_exit_code != 0:
        print("\n".join(run.runtime_log[-20:]), file=sys.stderr)
        return ExitCode.FAILED
    return ExitCode.OK if r["reached"] and r["collisions"] == 0 else ExitCode.FAILED


HIL_HEADER = (
    SUMMARY_HEADER + f" {'baud':>6} {'lat_med':>7} {'lat_p99':>7} {'lat_max':>7} {'miss':>4}"
)


def _hil_summary(r: ResultJson) -> str:
    lat = r.get("latency_ms") or {"median": math.nan, "p99": math.nan, "max": math.nan}
    misses = r.get("deadline_misses")
    return (
        _summary(r) + f" {r.get('baud', '-'):>6} {lat['median']:>7.1f} {lat['p99']:>7.1f} "
        f"{lat['max']:>7.1f} {'-' if misses is None else misses:>4}"
    )


def cmd_codegen(args: argparse.Namespace) -> int:
    from seadrone.design.codegen import main

    return main()


def cmd_bench(args: argparse.Namespace) -> int:
    from seadrone.design.bench import run_bench

    return run_bench(args)


def _positive_seconds(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text!r}")
    return value


def _add_doctor(sub: Any) -> None:
    p = sub.add_parser(
        "doctor",
        help="check the serial link, the vehicle's parameters, the solver, clock and disk",
        description=(
            "Check that `seadrone run --config CONFIG` can work here: serial device, vehicle "
            "heartbeat and type, the vehicle parameters it relies on, the solver library and "
            "its solve time, clock and disk. Exit 0 when nothing failed, 1 when a check "
            "failed, 2 on a bad config."
        ),
    )
    p.add_argument(
        "--config",
        default=DOCTOR_CONFIG,
        help=f"runtime config TOML (default {DOCTOR_CONFIG})",
    )
    p.add_argument(
        "--timeout",
        type=_positive_seconds,
        default=None,
        metavar="S",
        help="wait this long for the vehicle's heartbeat (default 5 s: five of its heartbeats)",
    )
    p.add_argument("--json", metavar="OUT", help="also write the report as JSON here")
    p.set_defaults(func=cmd_doctor)


def cmd_doctor(args: argparse.Namespace) -> int:
    """``seadrone doctor``: print the report; 0 all passed (warnings allowed), 1 a check
    failed, 2 a bad config (one line on stderr: file, key, reason)."""
    from seadrone.firmware_bridge.vessel.settings import SettingsError, write_json_atomic
    from seadrone.runtime.service.config import load_runtime_config
    from seadrone.runtime.service.doctor import DoctorOptions, run_doctor

    try:
        config = load_runtime_config(args.config)
    except SettingsError as e:
        print(f"seadrone: {e}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    options = DoctorOptions() if args.timeout is None else DoctorOptions(timeout_s=args.timeout)
    report = run_doctor(config, options)
    print(report.text(), flush=True)
    if args.json:
        write_json_atomic(args.json, report.as_json())
    return int(report.exit_code)


def _add_montecarlo(sub: Any) -> None:
    p = sub.add_parser(
        "montecarlo", help="random COLREG encounters, closed loop: separation, violations"
    )
    p.add_argument("--count", type=int, default=8, help="number of encounters (default 8)")
    p.add_argument("--seed", type=int, default=0, help="numpy default_rng seed (default 0)")
    p.add_argument("--json", metavar="OUT", help="write the summary and every encounter")
    p.add_argument(
        "--jobs",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="worker processes (default: min(2, cores))",
    )
    p.add_argument(
        "--solver",
        choices=BACKENDS,
        default="sqp",
        help="MPC backend (default sqp: deterministic and fast; falls back to ipopt)",
    )
    p.add_argument(
        "--engine",
        choices=("local", "ray"),
        default="local",
        help="local processes (default) or Ray (pip install seadrone-mpc[scale])",
    )
    p.add_argument("--address", help="Ray cluster to join (e.g. 10.0.0.5:6379; default: start one)")
    p.add_argument(
        "--space", metavar="TOML", help="scenario space (default config/montecarlo.toml)"
    )
    p.add_argument(
        "--store", metavar="DIR", help="append every finished encounter to Parquet files in DIR"
    )
    p.add_argument("--resume", action="store_true", help="continue the run in --store")
    p.add_argument(
        "--summary-only", action="store_true", help="run nothing: summarise what --store holds"
    )
    p.add_argument("--html", metavar="OUT", help="write a self-contained HTML report")
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )
    p.set_defaults(func=cmd_montecarlo)


def cmd_montecarlo(args: argparse.Namespace) -> int:
    """0: no collision; 1: a collision; 2: bad arguments, space or store; 3: solver library
    missing."""
    from seadrone.firmware_bridge.vessel.settings import SettingsError, write_json_atomic
    from seadrone.runtime.evaluation import mc_report
    from seadrone.runtime.evaluation import montecarlo as mc
    from seadrone.runtime.evaluation.mc_space import load_space

    if args.count < 1 or args.jobs < 1:
        print("montecarlo: --count and --jobs must be >= 1", file=sys.stderr)
        return ExitCode.BAD_INPUT
    if (args.resume or args.summary_only) and not args.store:
        print("montecarlo: --resume and --summary-only need --store DIR", file=sys.stderr)
        return ExitCode.BAD_INPUT
    try:
        space = load_space(args.space)
    except SettingsError as e:
        print(f"seadrone: {e}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    meta = {
        "seed": args.seed,
        "backend": args.solver,
        "space": space.as_dict(),
        "code": mc.code_fingerprint(),
    }
    progress = sys.stderr.isatty() if args.progress is None else args.progress

    def run(sink: Any, todo: list[int]) -> bool:
        """The encounters ``todo`` into ``sink`` (a store or a list); False: no engine."""
        try:
            mc.run_into(
                sink,
                args.seed,
                todo,
                args.count,
                space,
                args.solver,
                args.engine,
                args.jobs,
                args.address,
                progress,
            )
        except mc.EngineUnavailable as e:
            print(f"montecarlo: {e}", file=sys.stderr)
            return False
        return True

    if args.store:
        try:
            from seadrone.runtime.evaluation.mc_store import Store, StoreMismatch
        except ImportError:
            print(
                "montecarlo: --store needs pyarrow: pip install 'seadrone-mpc[mc]'", file=sys.stderr
            )
            return ExitCode.BAD_INPUT
        store = Store(args.store)
        if args.summary_only:
            stored = store.meta()
            if stored is None:
                print(f"montecarlo: {args.store}: no run stored there", file=sys.stderr)
                return ExitCode.BAD_INPUT
            meta = stored
        else:
            try:
                store.open(meta | {"count": args.count}, resume=args.resume)
            except StoreMismatch as e:
                print(f"montecarlo: {e}", file=sys.stderr)
                return ExitCode.BAD_INPUT
            done = store.done_indices()
            todo = [i for i in range(args.count) if i not in done]
            if done:
                print(f"montecarlo: {len(done)} stored, {len(todo)} to run", file=sys.stderr)
            try:
                if not run(store, todo):
                    return ExitCode.BAD_INPUT
            except KeyboardInterrupt:
                print(
                    f"montecarlo: interrupted; {len(store.done_indices())} of {args.count} "
                    f"encounters are in {args.store}: the same command with --resume continues",
                    file=sys.stderr,
                )
                return 130
            store.compact()
        table = store.read_table()
        keep = [c for c in table.column_names if not c.startswith("track_")]
        rows = table.to_pylist() if args.html else table.select(keep).to_pylist()
    else:
        if args.summary_only:
            print("montecarlo: --summary-only reads a run from --store DIR", file=sys.stderr)
            return ExitCode.BAD_INPUT
        rows = []
        if not run(rows, list(range(args.count))):
            return ExitCode.BAD_INPUT
        rows.sort(key=lambda r: r["index"])
    s = mc_report.summarise(rows, space)
    print(mc_report.summary_text(s))
    if args.json:
        write_json_atomic(
            args.json,
            meta
            | {
                "summary": s,
                "encounters": [
                    {k: v for k, v in r.items() if not k.startswith("track_")} for r in rows
                ],
            },
        )
    if args.html:
        from seadrone.firmware_bridge.vessel.settings import write_text_atomic

        write_text_atomic(args.html, mc_report.html_report(rows, s, meta, space))
    return ExitCode.FAILED if s["collision"]["encounters_with_collision"] else ExitCode.OK


def _add_imazu(sub: Any) -> None:
    p = sub.add_parser("imazu", help="the 22 Imazu encounters scaled to this boat, closed loop")
    p.add_argument("--cases", help="comma-separated case numbers 1-22 (default: all)")
    p.add_argument("--json", metavar="OUT", help="write the summary and every case's result")
    p.add_argument(
        "--jobs",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="worker processes (default: min(2, cores))",
    )
    p.add_argument("--solver", choices=BACKENDS, default="sqp", help="MPC backend (default sqp)")
    p.set_defaults(func=cmd_imazu)


def cmd_imazu(args: argparse.Namespace) -> int:
    """0: every case reached without collision or violation; 1: otherwise; 2: bad arguments."""
    from seadrone.firmware_bridge.vessel.settings import write_json_atomic
    from seadrone.runtime.evaluation.imazu import HEADER, IMAZU_CASES, format_row, run_imazu

    try:
        cases = [int(c) for c in args.cases.split(",")] if args.cases else None
    except ValueError:
        cases = [0]
    if (cases and any(c not in IMAZU_CASES for c in cases)) or args.jobs < 1:
        print("imazu: --cases must be numbers 1-22, --jobs >= 1", file=sys.stderr)
        return ExitCode.BAD_INPUT
    rows, s = run_imazu(cases, backend=args.solver, jobs=args.jobs)
    print(HEADER)
    for r in rows:
        print(format_row(r))
    print(
        f"reached {s['reached']}/{s['cases']}  time lost median/max {s['time_lost_s']['median']}/"
        f"{s['time_lost_s']['max']} s ({s['time_lost_pct']['median']}/{s['time_lost_pct']['max']}"
        f" % of {s['nominal_s']} s)  collisions {s['collisions']}  min separation "
        f"{s['min_separation_m']} m  violations {s['colreg_violations']} (evaluator "
        f"{s['eval_violations']}, min score {s['eval_min_score']})  max sway {s['max_sway_m_s']}"
        f" m/s  at limit {s['max_thrust_at_limit_fraction']}  reversals/manoeuvre "
        f"{s['max_yaw_rate_reversals_per_manoeuvre']}"
    )
    if args.json:
        write_json_atomic(args.json, {"solver": args.solver, "summary": s, "cases": rows})
    bad = s["collisions"] or s["reached"] < s["cases"] or s["colreg_violations"]
    return ExitCode.FAILED if bad else ExitCode.OK


MANOEUVRE_KINDS = ("speed-steps", "turning-circle", "zigzag-10", "zigzag-20", "spin", "prbs")


def _add_identification(sub: Any) -> None:
    m = sub.add_parser(
        "manoeuvre", help="an identification manoeuvre on the boat (open-loop thrust programme)"
    )
    m.add_argument("kind", choices=MANOEUVRE_KINDS)
    m.add_argument("--config", required=True, help="runtime config TOML (+ optional [manoeuvre])")
    m.add_argument(
        "--sim-arm",
        action="store_true",
        help="SIMULATION ONLY: switch the vehicle to MANUAL and arm it on every connection",
    )
    m.add_argument("--summary", help="write the manoeuvre's summary JSON here at exit")
    m.set_defaults(func=cmd_manoeuvre)

    i = sub.add_parser("identify", help="fit a vessel profile to manoeuvre logs (needs casadi)")
    i.add_argument("logs", nargs="+", metavar="LOG", help="step logs (JSON lines) or .tlog files")
    i.add_argument("--profile", default="wamv", help="base profile: name or TOML (default wamv)")
    i.add_argument("--out", required=True, help="write the fitted profile TOML here")
    i.add_argument("--name", help="the fitted profile's name (default: --out's stem)")
    i.add_argument(
        "--validate", nargs="+", default=[], metavar="LOG", help="held-out logs: NRMSE per state"
    )
    i.add_argument(
        "--fix",
        action="append",
        default=[],
        metavar="PARAM",
        help="hold a parameter at the base profile's value (e.g. a measured arm_m); repeatable",
    )
    i.add_argument(
        "--free-gain", action="store_true", help="also fit the thrust gain (needs a fixed mass)"
    )
    i.add_argument("--plot-dir", help="a prediction-vs-measured PNG per validation log")
    i.add_argument("--json", help="write the estimates, intervals and NRMSE here")
    i.set_defaults(func=cmd_identify)

    pr = sub.add_parser(
        "identify-proof",
        help="issue 16's evidence: manoeuvres in lockstep HIL on a hidden perturbed boat, fit, "
        "closed loop (needs casadi; minutes)",
    )
    pr.add_argument("--out", default="out/identify-proof", help="logs, profiles, proof.json")
    pr.add_argument("--seed", type=int, default=16, help="the hidden boat's seed (default 16)")
    pr.add_argument("--no-closed-loop", action="store_true", help="skip the lawn-mower check")
    pr.add_argument(
        "--reuse-logs", action="store_true", help="fit the logs already in --out (no flights)"
    )
    pr.set_defaults(func=cmd_identify_proof)


def cmd_manoeuvre(args: argparse.Namespace) -> int:
    """0: the programme completed; 1: aborted (envelope, link, mode, signal) or not started;
    2: bad config."""
    from seadrone.runtime.service.manoeuvre import load_manoeuvre_config, run_manoeuvre

    config, settings = load_manoeuvre_config(args.config)
    code, result = run_manoeuvre(config, args.kind, settings, args.sim_arm, args.summary)
    print(
        f"manoeuvre {args.kind}: {result.outcome} ({result.reason}); {result.duration_s:.1f} s, "
        f"max {result.max_radius_m:.1f} m from the start; log {config.log.path or '-'}, "
        f"tlog {config.link.tlog_path or '-'}"
    )
    return code


def cmd_identify(args: argparse.Namespace) -> int:
    """0: fitted and written; 2: a bad log, profile or parameter name; 4: no casadi."""
    from seadrone.design.identify import (
        PARAMETER_NAMES,
        IdentifyError,
        IdentifyOptions,
        fit_summary,
        fitted_profile,
        identify,
        report_lines,
        validate,
    )
    from seadrone.firmware_bridge.mavlink.flight_log import FlightLogError, read_flight_log
    from seadrone.firmware_bridge.vessel.profile import load_profile
    from seadrone.firmware_bridge.vessel.profile_writer import write_profile
    from seadrone.firmware_bridge.vessel.settings import write_json_atomic

    base = load_profile(args.profile)
    fix = [*args.fix] + ([] if args.free_gain else ["thrust_gain"])
    bad = [f for f in fix if f not in PARAMETER_NAMES]
    if bad:
        print(
            f"identify: unknown parameter {bad[0]!r} (have: {', '.join(PARAMETER_NAMES)})",
            file=sys.stderr,
        )
        return ExitCode.BAD_INPUT
    try:
        logs = [read_flight_log(p, base) for p in args.logs]
        held_out = [read_flight_log(p, base) for p in args.validate]
        opt = IdentifyOptions(fix=tuple(dict.fromkeys(fix)))
        fit = identify(logs, base, opt)
        validations = validate(fit, held_out, opt)
    except (FlightLogError, IdentifyError) as e:
        print(f"identify: {e}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    print("\n".join(report_lines(fit)))
    for v in validations:
        print(
            f"validation {v.name}: NRMSE "
            + " ".join(f"{k} {100 * x:.1f}%" for k, x in v.nrmse.items())
        )
    name = args.name or Path(args.out).stem
    profile = fitted_profile(base, fit, name)
    write_profile(
        args.out,
        profile,
        [
            f"Fitted by `seadrone identify` on base profile {base.name!r} from:",
            *[f"  {p}" for p in args.logs],
            "Parameters not identifiable from these logs are marked in the fit report",
            "(seadrone identify --json); thrust curve, limits, PWM map and hull are the base's.",
        ],
    )
    print(f"wrote {args.out}")
    if args.json:
        write_json_atomic(args.json, fit_summary(fit, validations))
    if args.plot_dir and validations:
        from seadrone.runtime.evaluation.identify_plot import PlotUnavailable, plot_validation

        try:
            for v in validations:
                out = Path(args.plot_dir) / f"{v.name}.png"
                plot_validation(v.name, v.t_s, v.measured, v.predicted, v.nrmse, out)
                print(f"wrote {out}")
        except PlotUnavailable as e:
            print(f"identify: {e}", file=sys.stderr)
    return ExitCode.OK


def cmd_identify_proof(args: argparse.Namespace) -> int:
    from seadrone.design.identify_proof import main as proof_main

    return proof_main(args.out, args.seed, not args.no_closed_loop, args.reuse_logs)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="seadrone", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="closed-loop simulation of a scenario file")
    s.add_argument("scenario")
    s.add_argument("--json", help="write the result JSON here")
    s.add_argument("--csv", help="write the per-step history here")
    s.add_argument("--plot", help="write a PNG figure here (needs matplotlib)")
    s.add_argument("--vessel", help="use this profile instead of the scenario's")
    s.add_argument(
        "--solver",
        choices=BACKENDS,
        default="ipopt",
        help="MPC backend (sqp and rti fall back to ipopt in the same step)",
    )
    s.set_defaults(func=cmd_simulate)

    d = sub.add_parser(
        "demo", help="run the thesis and world scenarios, print a table, write plots"
    )
    d.add_argument("--out", default="out/demo")
    d.add_argument("--vessels", nargs="+", default=["thesis", "wamv"])
    d.set_defaults(func=cmd_demo)

    c = sub.add_parser("codegen", help="generate the C solver into generated/ (needs casadi)")
    c.set_defaults(func=cmd_codegen)

    b = sub.add_parser("bench", help="per-step solve time: seed approach vs generated solver")
    b.add_argument("--json", help="write the benchmark JSON here")
    b.add_argument("--scenario", default=str(THESIS_SCENARIOS / "stationary_obstacle_180kg.toml"))
    b.add_argument("--vessel", default=None)
    b.add_argument(
        "--no-closed-loop",
        action="store_true",
        help="skip the closed-loop comparison of the backends on every scenario",
    )
    b.add_argument(
        "--no-path-following",
        action="store_true",
        help="skip the MPC vs line-of-sight comparison on the path scenarios",
    )
    b.set_defaults(func=cmd_bench)

    r = sub.add_parser("run", help="the runtime on the boat: MAVLink control loop (Pi)")
    r.add_argument("--config", required=True, help="runtime config TOML (config/example-boat.toml)")
    r.add_argument(
        "--sim-arm",
        action="store_true",
        help="SIMULATION ONLY: switch the vehicle to MANUAL and arm it on every connection",
    )
    r.add_argument("--summary", help="write the run's timing summary JSON here at exit")
    r.set_defaults(func=cmd_run)

    st = sub.add_parser("sitl", help="serve a scenario from the SITL stub (simulated control unit)")
    st.add_argument("scenario")
    where = st.add_mutually_exclusive_group(required=True)
    where.add_argument("--serial", metavar="PATH", help="a serial device (or a pty end)")
    where.add_argument("--udp", metavar="HOST:PORT", help="listen on UDP HOST:PORT")
    where.add_argument(
        "--pty", metavar="LINK", nargs="?", const="", help="create a pty pair (link name optional)"
    )
    st.add_argument("--baud", type=int, help="serial speed (57600); with --pty: pace the line")
    st.add_argument("--vessel", help="use this profile instead of the scenario's")
    st.add_argument("--seed", type=int, default=0, help="sensor noise seed")
    st.add_argument("--no-noise", action="store_true", help="perfect sensors")
    st.add_argument("--origin", default=ORIGIN_TEXT, metavar="LAT,LON")
    st.add_argument("--duration", type=float, default=0.0, help="seconds to run (0 = forever)")
    st.add_argument("--signing-key", metavar="PATH", help="raw 32-byte MAVLink 2 signing key")
    st.add_argument(
        "--default-params",
        action="store_true",
        help="ArduPilot's defaults (RC_OVERRIDE_TIME 3 s, ...) instead of the recommended ones",
    )
    st.set_defaults(func=cmd_sitl)

    h = sub.add_parser("hil", help="hardware-in-the-loop: `seadrone run` vs the stub over a pty")
    h.add_argument("scenario")
    h.add_argument("--json", help="write the result JSON here")
    h.add_argument("--plot", help="write a PNG figure here (needs matplotlib)")
    h.add_argument("--vessel", help="use this profile instead of the scenario's")
    h.add_argument("--baud", type=int, default=115200, choices=[57600, 115200])
    h.add_argument(
        "--position-tolerance",
        type=float,
        default=0.5,
        metavar="M",
        help="goal position tolerance (default 0.5 m, not the scenario's)",
    )
    h.add_argument(
        "--heading-tolerance",
        type=float,
        default=5.0,
        metavar="DEG",
        help="goal heading tolerance (default 5 deg, not the scenario's)",
    )
    h.add_argument("--seed", type=int, default=0, help="sensor noise seed")
    h.add_argument("--no-noise", action="store_true", help="perfect sensors")
    h.add_argument("--origin", default=ORIGIN_TEXT, metavar="LAT,LON")
    h.add_argument("--log-dir", help="keep the runtime's config, JSON log, .tlog, summary here")
    h.add_argument(
        "--deadline",
        type=float,
        metavar="S",
        help="the runtime's step deadline (default: its control period, 0.1 s)",
    )
    h.add_argument(
        "--solver",
        choices=BACKENDS,
        default="ipopt",
        help="the runtime's MPC backend ([solver] backend)",
    )
    h.add_argument(
        "--lockstep",
        action="store_true",
        help="the real runtime vs the stub in this process on simulated time "
        "(runtime/evaluation/lockstep.py): deterministic, faster than real time",
    )
    h.set_defaults(func=cmd_hil)
    _add_doctor(sub)
    _add_montecarlo(sub)
    _add_imazu(sub)
    _add_identification(sub)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    from seadrone.firmware_bridge.vessel.settings import SettingsError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except SettingsError as e:
        print(f"seadrone: {e}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    except ModuleNotFoundError as e:
        if (e.name or "").startswith(WORKSTATION_PACKAGES):
            print(
                f"seadrone {args.command}: a workstation command; this install has only the "
                f"boat's packages ({e.name} is not here)",
                file=sys.stderr,
            )
            return ExitCode.MISSING_EXTRA
        if e.name in ("casadi", "matplotlib"):
            extra = "design" if e.name == "casadi" else "plot"
            print(
                f"seadrone {args.command}: needs {e.name} (pip install 'seadrone-mpc[{extra}]')",
                file=sys.stderr,
            )
            return ExitCode.MISSING_EXTRA
        raise
    except Exception as e:
        from seadrone.runtime.control.solver import SolverLoadError

        if isinstance(e, SolverLoadError):
            print(f"seadrone: {e}", file=sys.stderr)
            return ExitCode.SOLVER
        raise


if __name__ == "__main__":
    raise SystemExit(main())
