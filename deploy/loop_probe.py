#!/usr/bin/env python3
"""Start the deployed control loop as systemd would, against the SITL stub, and measure it.

    loop_probe.py --user seadrone --stub "CMD ..." --run "CMD ..." [--seconds 20] [--warmup 5]

Stdlib only; run as root (it uses runuser). It binds a unix datagram socket and gives its path
to the loop as $NOTIFY_SOCKET with WATCHDOG_USEC=2000000 (the unit's WatchdogSec=2s), starts the
stub command, then the loop command, both as --user with the unit's environment, waits for
READY=1, measures the loop's resident memory (VmRSS, VmHWM) and CPU share over --seconds after
--warmup, counts WATCHDOG=1 datagrams and their largest gap, then sends SIGTERM as
`systemctl stop` would and checks for STOPPING=1 and the exit code. Prints one JSON object.
Everything it starts it stops (process groups of its own children).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shlex
import signal
import socket
import subprocess
import sys
import tempfile
import time

UNIT_ENV = {
    "PATH": "/usr/bin:/bin",
    "LANG": "C.UTF-8",
    "PYTHONUNBUFFERED": "1",
    "PYTHONDONTWRITEBYTECODE": "1",
}


def read(path: str) -> str:
    with open(path, errors="replace") as f:
        return f.read()


def children(pid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                if int(fields[1]) == pid:
                    out.append(int(d))
            except (OSError, IndexError, ValueError):
                pass
    return out


def leaf(pid: int) -> int:
    """runuser forks the command: follow single children down to the program itself."""
    for _ in range(5):
        kids = children(pid)
        if len(kids) != 1:
            break
        pid = kids[0]
    return pid


def cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def mem_kb(pid: int) -> dict[str, int]:
    out = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            k, _, v = line.partition(":")
            if k in ("VmRSS", "VmHWM"):
                out[k] = int(v.split()[0])
    return out


def spawn(user: str, cmd: str, env: dict[str, str], log: str, cwd: str) -> subprocess.Popen:
    envargs = [f"{k}={v}" for k, v in env.items()]
    argv = ["runuser", "-u", user, "--", "env", "-i", *envargs, *shlex.split(cmd)]
    return subprocess.Popen(
        argv, stdout=open(log, "wb"), stderr=subprocess.STDOUT, cwd=cwd, start_new_session=True
    )


def stop(p: subprocess.Popen, sig: int = signal.SIGTERM, wait_s: float = 10.0) -> int | None:
    if p.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, sig)
        try:
            p.wait(wait_s)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(5)
    return p.returncode


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--user", required=True)
    ap.add_argument("--stub", required=True, help="stub command line")
    ap.add_argument("--run", required=True, help="loop command line")
    ap.add_argument("--env", action="append", default=[], help="KEY=VALUE for both commands")
    ap.add_argument("--cwd", default="/")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--warmup", type=float, default=5.0)
    ap.add_argument("--ready-timeout", type=float, default=60.0)
    args = ap.parse_args()

    tmp = tempfile.mkdtemp(prefix="seadrone-probe.")
    os.chmod(tmp, 0o755)
    sock_path = os.path.join(tmp, "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(sock_path)
    os.chmod(sock_path, 0o777)
    env = dict(UNIT_ENV, **dict(e.split("=", 1) for e in args.env))
    result: dict = {"ok": False}
    stub = run = None
    msgs: list[tuple[float, str]] = []
    try:
        stub = spawn(args.user, args.stub, env, os.path.join(tmp, "stub.log"), args.cwd)
        time.sleep(1.5)
        if stub.poll() is not None:
            raise RuntimeError("stub exited: " + read(os.path.join(tmp, "stub.log"))[-500:])
        t_start = time.monotonic()
        run_env = dict(env, NOTIFY_SOCKET=sock_path, WATCHDOG_USEC="2000000")
        run = spawn(args.user, args.run, run_env, os.path.join(tmp, "run.log"), args.cwd)

        def receive(until: float) -> None:
            while time.monotonic() < until:
                sock.settimeout(max(0.01, until - time.monotonic()))
                try:
                    data = sock.recv(4096).decode(errors="replace")
                except TimeoutError:
                    return
                msgs.append((time.monotonic(), data))
                if "READY=1" in data and not any("READY=1" in m for _, m in msgs[:-1]):
                    return

        receive(t_start + args.ready_timeout)
        ready = [t for t, m in msgs if "READY=1" in m]
        if not ready:
            raise RuntimeError(f"no READY=1 within {args.ready_timeout:.0f} s")
        result["ready_after_s"] = round(ready[0] - t_start, 2)
        receive(time.monotonic() + args.warmup)
        pid = leaf(run.pid)
        result["pid_cmd"] = read(f"/proc/{pid}/cmdline").replace("\0", " ").strip()
        t0, c0 = time.monotonic(), cpu_s(pid)
        receive(t0 + args.seconds)
        t1, c1 = time.monotonic(), cpu_s(pid)
        m = mem_kb(pid)
        result.update(
            rss_mib=round(m.get("VmRSS", 0) / 1024, 1),
            peak_rss_mib=round(m.get("VmHWM", 0) / 1024, 1),
            cpu_percent_of_one_core=round(100 * (c1 - c0) / (t1 - t0), 1),
            window_s=round(t1 - t0, 1),
        )
        dogs = [t for t, msg in msgs if "WATCHDOG=1" in msg]
        result["watchdog_pings"] = len(dogs)
        result["watchdog_max_gap_s"] = round(
            max((b - a for a, b in zip(dogs, dogs[1:], strict=False)), default=float("nan")), 3
        )
        result["statuses"] = sorted(
            {line[7:] for _, msg in msgs for line in msg.splitlines() if line.startswith("STATUS=")}
        )[:5]
        # systemctl stop: SIGTERM to the main process, then wait for it
        os.kill(pid, signal.SIGTERM)
        try:
            rc = run.wait(10)
        except subprocess.TimeoutExpired:
            rc = None
        sock.settimeout(0.5)
        try:
            while True:
                msgs.append((time.monotonic(), sock.recv(4096).decode(errors="replace")))
        except TimeoutError:
            pass
        result["exit_code_after_sigterm"] = rc
        result["stopping_seen"] = any("STOPPING=1" in m for _, m in msgs)
        result["ok"] = bool(
            rc == 0 and result["watchdog_pings"] > 0 and result["watchdog_max_gap_s"] < 2.0
        )
    except Exception as e:  # noqa: BLE001 - reported, not raised
        result["error"] = str(e)
    finally:
        for p in (run, stub):
            if p is not None:
                stop(p)
        with contextlib.suppress(OSError):
            text = read(os.path.join(tmp, "run.log"))
            result["run_log_tail"] = text[-1500:]
            events: dict[str, int] = {}
            for line in text.splitlines():
                with contextlib.suppress(ValueError, AttributeError):
                    ev = json.loads(line).get("event", "?")
                    events[ev] = events.get(ev, 0) + 1
            result["log_events"] = events
        sock.close()
        subprocess.run(["rm", "-rf", tmp], check=False)
    print(json.dumps(result))
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
