#!/usr/bin/env bash
# make pi-check: prove the runtime on arm64 without a Raspberry Pi.
#
#   deploy/pi-check.sh [SUITE...]            (default: bookworm trixie; run as root)
#
# For each Debian suite it keeps an arm64 root made with debootstrap (--foreign, then the
# second stage under qemu-user-static through binfmt_misc), with the Pi's build and runtime
# packages from Debian (coinor-libipopt-dev gcc pkg-config python3-venv python3-numpy
# python3-cffi python3-serial python3-pytest valgrind: Debian's Python packages, so nothing is
# pip-built under emulation; pymavlink and pymap3d, which Debian lacks, from PyPI's aarch64
# wheels as on a Pi). In it, every run:
#   1. scripts/build-solver builds the solver library against that suite's own Ipopt
#      (bookworm 3.11 through the compatibility header, trixie 3.14 without), CFLAGS_OPT=-O1,
#      and scripts/build-fast-solver the self-contained SQP/RTI library;
#   2. a fresh venv (--system-site-packages, so Debian's numpy/cffi) gets this repo's wheel
#      (built on the host from the same tree `make deploy` ships) with --no-deps; casadi must
#      not be importable there;
#   3. the casadi-free runtime tests run (tests/runtime: solver binding, sd_notify, situation,
#      tracks, scenario files);
#   4. deploy/reference_solve.py solves the reference problem with each backend (ipopt, sqp,
#      rti); each solution vector must equal the x86-64 one (this host, same source, same
#      CFLAGS_OPT) to PI_CHECK_TOL (1e-6), and each backend must answer itself (no fallback).
#      The reference solves and the tests run with an ipopt.opt that lifts max_cpu_time (below);
#   5. with PI_CHECK_COUNT (e.g. "ipopt rti"; `make pi-instructions`), callgrind counts the
#      arm64 instructions of the control loop's per-tick work (deploy/tick_probe.py replaying
#      a closed loop recorded on the host) for each backend named, and the same on x86-64.
#
# Settings (environment):
#   PI_CHECK_CACHE   where the roots live between runs (default /var/cache/seadrone-pi-check)
#   PI_CHECK_OUT     where results go (default out/pi-check in the repo)
#   PI_CHECK_MIRROR  Debian mirror (default http://deb.debian.org/debian)
#   PI_CHECK_SECURITY_MIRROR  (default http://deb.debian.org/debian-security)
#   PI_CHECK_TOL     max abs difference allowed (default 1e-6)
#   PI_CHECK_TESTS   pytest paths inside tests/ to run (default: the casadi-free runtime set)
#   PI_CHECK_COUNT   backends whose per-tick instructions to count (default: none)
#   PI_CHECK_TICKS   "T1 T2": the two replay lengths whose difference is counted (default "10 30")
#   CFLAGS_OPT       compiler optimisation for both builds (default -O1)
#   PY               host Python with numpy+cffi for the x86-64 baseline (default .venv/bin/python)
# A root is rebuilt only when it is missing, half-made, or its package list changed;
# `rm -rf "$PI_CHECK_CACHE/<suite>"` forces a fresh one.
set -euo pipefail

here=$(cd "$(dirname "$0")/.." && pwd)
cache=${PI_CHECK_CACHE:-/var/cache/seadrone-pi-check}
outdir=${PI_CHECK_OUT:-$here/out/pi-check}
mirror=${PI_CHECK_MIRROR:-http://deb.debian.org/debian}
security_mirror=${PI_CHECK_SECURITY_MIRROR:-http://deb.debian.org/debian-security}
tol=${PI_CHECK_TOL:-1e-6}
opt=${CFLAGS_OPT:--O1}
py=${PY:-$here/.venv/bin/python}
tests=${PI_CHECK_TESTS:-runtime/test_solver_binding.py runtime/test_sdnotify.py runtime/test_situation.py runtime/test_tracks.py runtime/test_scenario_files.py}
count_backends=${PI_CHECK_COUNT:-}
read -r ticks_a ticks_b <<<"${PI_CHECK_TICKS:-10 30}"
# The Pi 4 estimate of a tick's arm64 count (deploy/README.md): a Cortex-A72 at 1.5 GHz, IPC
# 1.0 (0.7-1.2 as the range), the loop at 10 Hz, x 1.6 for what the replay leaves out.
pi_ghz=1.5 pi_ipc="1.0 0.7 1.2" pi_hz=10 pi_overhead=1.6
count_scenario=scenarios/colreg/head_on.toml # a tracked vessel ahead: planner, tracker, a slot
count_seconds=$(awk -v t="$ticks_b" 'BEGIN { print t / 10 + 1 }')
backends="ipopt sqp rti"
# shapely from PyPI as `make deploy` gets it (pyproject: shapely>=2.0; the boat code uses its 2.0
# vectorised API, bookworm ships 1.8); numpy, cffi and pyserial come from Debian.
pip_packages="pymavlink pymap3d shapely>=2.0"
root_packages="coinor-libipopt-dev gcc libc6-dev pkg-config python3 python3-venv python3-numpy python3-cffi python3-serial python3-pytest valgrind"
host_packages="qemu-user-static binfmt-support debootstrap valgrind"
if [ "$#" -gt 0 ]; then suites=("$@"); else suites=(bookworm trixie); fi

say() { printf 'pi-check: %s\n' "$*"; }
die() { printf 'pi-check: error: %s\n' "$*" >&2; exit 1; }
now() { date +%s.%N; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.0f", b - a }'; }

[ "$(id -u)" = 0 ] || die "needs root (debootstrap, chroot, mount); run: sudo make pi-check"
[ "$(uname -m)" = x86_64 ] || die "the x86-64 baseline must come from an x86-64 host (this is $(uname -m))"
[ -x "$py" ] || die "$py not found: run 'make setup' (or set PY to a Python with numpy and cffi)"
"$py" -c "import numpy, cffi" 2>/dev/null || die "$py lacks numpy/cffi: run 'make setup'"
for s in "${suites[@]}"; do
  case "$s" in bookworm | trixie | sid | forky) ;; *) die "unknown suite '$s' (bookworm, trixie)" ;; esac
done

# ---- mounts: everything mounted is recorded and unmounted on any exit ----------------------
mounts=()
work=""
cleanup() {
  local i
  for ((i = ${#mounts[@]} - 1; i >= 0; i--)); do
    umount "${mounts[i]}" 2>/dev/null || umount -l "${mounts[i]}" 2>/dev/null ||
      echo "pi-check: warning: could not unmount ${mounts[i]}" >&2
  done
  mounts=()
  if [ -n "$work" ]; then rm -rf "$work"; fi
}
trap cleanup EXIT
trap 'exit 130' INT TERM

mount_root() { # ROOT: /proc and /dev (and /dev/pts) inside the root
  local root=$1 m
  for m in proc dev dev/pts; do
    mkdir -p "$root/$m"
    if mountpoint -q "$root/$m"; then umount -l "$root/$m"; fi # left over from a killed run
  done
  mount -t proc proc "$root/proc" && mounts+=("$root/proc")
  mount --bind /dev "$root/dev" && mounts+=("$root/dev")
  mount --bind /dev/pts "$root/dev/pts" && mounts+=("$root/dev/pts")
}
umount_root() {
  local keep=() m
  for m in "${mounts[@]}"; do
    case "$m" in "$1"/*) ;; *) keep+=("$m") ;; esac
  done
  local i
  for ((i = ${#mounts[@]} - 1; i >= 0; i--)); do
    case "${mounts[i]}" in
      "$1"/*) umount "${mounts[i]}" 2>/dev/null || umount -l "${mounts[i]}" ;;
    esac
  done
  mounts=("${keep[@]+"${keep[@]}"}")
}
in_root() { # ROOT CMD...: run in the arm64 root with a clean environment
  local root=$1
  shift
  chroot "$root" /usr/bin/env -i PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    HOME=/root LANG=C.UTF-8 DEBIAN_FRONTEND=noninteractive "$@"
}

# ---- host set-up ----------------------------------------------------------------------------
missing=$(for p in $host_packages; do dpkg -s "$p" >/dev/null 2>&1 || echo "$p"; done)
if [ -n "$missing" ]; then
  say "installing host packages:" $missing
  apt-get update -qq
  # shellcheck disable=SC2086
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing >/dev/null
fi
if [ ! -e /proc/sys/fs/binfmt_misc/register ]; then
  mount -t binfmt_misc binfmt_misc /proc/sys/fs/binfmt_misc ||
    die "cannot mount binfmt_misc (a container without it cannot run arm64 binaries)"
fi
if [ ! -e /proc/sys/fs/binfmt_misc/qemu-aarch64 ]; then
  update-binfmts --enable qemu-aarch64 2>/dev/null || systemctl restart systemd-binfmt 2>/dev/null || true
fi
grep -q '^enabled' /proc/sys/fs/binfmt_misc/qemu-aarch64 2>/dev/null ||
  die "binfmt_misc has no enabled qemu-aarch64 entry (try: update-binfmts --enable qemu-aarch64)"
qemu=$(command -v qemu-aarch64-static) || die "qemu-aarch64-static not found"

# ---- the payload (what make deploy ships), its wheel, and the x86-64 baseline --------------
work=$(mktemp -d /tmp/seadrone-pi-check.XXXXXX)
mkdir -p "$outdir" "$work/src" "$work/wheel"
t0=$(now)
# The full payload: the tests and the instruction counts below also run the workstation's code.
payload_hash=$(PAYLOAD_SCOPE=full "$here/deploy/payload.sh" "$work/payload.tar.gz")
tar -xzf "$work/payload.tar.gz" -C "$work/src"
say "payload $payload_hash; building the wheel on the host"
"$py" -m pip wheel -q --disable-pip-version-check --no-deps -w "$work/wheel" "$work/src" >"$work/wheel.log" 2>&1 ||
  { cat "$work/wheel.log" >&2; die "building the wheel failed"; }
wheel=$(ls "$work/wheel"/seadrone_mpc-*.whl) || die "no wheel was built"
say "x86-64 baseline: build-solver $opt against the host Ipopt, reference solve"
CFLAGS_OPT=$opt "$work/src/scripts/build-solver" "$work/x86_64.so" >"$work/x86_64-build.log" 2>&1 ||
  { cat "$work/x86_64-build.log" >&2; die "x86-64 build failed"; }
# The generated solver has Ipopt's max_cpu_time 0.5 s frozen in. Under qemu-user a cold solve of
# the reference problem takes seconds (emulation is 50-100x slower than this host), so the limit,
# a property of the machine's speed and not of the answer, would stop Ipopt early. Ipopt reads
# ipopt.opt from the working directory at every solve and its values win over the programmed
# ones, so the reference solves (arm64 and the x86-64 baseline alike) and the pytest run in the
# root work in folders whose ipopt.opt lifts that one limit; every other option is the generated
# one. (Without it, trixie's first cold solve in test_solver_binding hit the limit under qemu.)
mkdir -p "$work/ref"
printf 'max_cpu_time 1e4\n' >"$work/ref/ipopt.opt"
# The baseline imports the wheel (the payload), not this checkout, which may change meanwhile.
"$py" -m pip install -q --disable-pip-version-check --no-deps --no-index --target "$work/site" "$wheel" >/dev/null ||
  die "cannot unpack the wheel for the x86-64 baseline"
CFLAGS_OPT=$opt "$work/src/scripts/build-fast-solver" "$work/x86_64-sqp.so" >>"$work/x86_64-build.log" 2>&1 ||
  { cat "$work/x86_64-build.log" >&2; die "x86-64 fast solver build failed"; }
host_env=(env PYTHONPATH="$work/site" SEADRONE_SOLVER_LIB="$work/x86_64.so" SEADRONE_FAST_SOLVER_LIB="$work/x86_64-sqp.so")
for b in $backends; do
  (cd "$work/ref" && "${host_env[@]}" "$py" "$work/src/deploy/reference_solve.py" --backend "$b") >"$outdir/x86_64-$b.json" ||
    die "x86-64 reference solve ($b) failed"
done
if [ -n "$count_backends" ]; then
  # The closed loop whose bytes the arm64 replays are fed: recorded once, here, with Ipopt.
  say "recording the closed loop for the instruction counts (tick_probe.py record)"
  (cd "$work/src" && "${host_env[@]}" "$py" deploy/tick_probe.py record "$count_scenario" \
    --vessel wamv --seconds "$count_seconds" --out "$work/ticks.json") >"$work/record.log" 2>&1 ||
    { cat "$work/record.log" >&2; die "recording the closed loop failed"; }
fi
say "host side ready in $(since "$t0") s"

# ---- one suite ------------------------------------------------------------------------------
ensure_root() { # SUITE ROOT -> prints "cached" or "new"
  local suite=$1 root=$2 stamp want
  stamp=$root/.seadrone-pi-check
  want="packages: $root_packages"
  if [ -f "$stamp/ready" ] && [ "$(cat "$stamp/ready")" = "$want" ]; then
    return 0
  fi
  if [ ! -f "$stamp/stage2" ]; then
    if [ -e "$root" ]; then
      say "$suite: removing an unfinished root"
      local m
      for m in dev/pts dev proc sys; do
        if mountpoint -q "$root/$m"; then umount -l "$root/$m"; fi
      done
      rm -rf --one-file-system "$root"
    fi
    say "$suite: debootstrap --arch=arm64 --foreign (first stage, downloads ~100 MB)"
    mkdir -p "$root"
    debootstrap --arch=arm64 --foreign --variant=minbase "$suite" "$root" "$mirror" \
      >"$root.debootstrap.log" 2>&1 || { tail -20 "$root.debootstrap.log" >&2; die "$suite: debootstrap first stage failed (log: $root.debootstrap.log)"; }
    cp "$qemu" "$root/usr/bin/"
    say "$suite: debootstrap second stage under qemu-aarch64"
    chroot "$root" /debootstrap/debootstrap --second-stage >>"$root.debootstrap.log" 2>&1 ||
      { tail -20 "$root.debootstrap.log" >&2; die "$suite: second stage failed (log: $root.debootstrap.log)"; }
    mkdir -p "$stamp"
    touch "$stamp/stage2"
  fi
  {
    echo "deb $mirror $suite main"
    echo "deb $mirror $suite-updates main"
    echo "deb $security_mirror $suite-security main"
  } >"$root/etc/apt/sources.list"
  cp -L /etc/resolv.conf "$root/etc/resolv.conf" 2>/dev/null || true
  printf '#!/bin/sh\nexit 101\n' >"$root/usr/sbin/policy-rc.d" # no services start in the root
  chmod +x "$root/usr/sbin/policy-rc.d"
  say "$suite: apt-get install $root_packages"
  mount_root "$root"
  # shellcheck disable=SC2086
  if ! { in_root "$root" apt-get update -q && in_root "$root" apt-get install -y -q --no-install-recommends $root_packages; } \
    >"$root.apt.log" 2>&1; then
    umount_root "$root"
    tail -20 "$root.apt.log" >&2
    die "$suite: installing packages in the root failed (log: $root.apt.log)"
  fi
  in_root "$root" apt-get clean
  umount_root "$root"
  echo "$want" >"$stamp/ready"
}

results=()
failed=0
check_suite() {
  local suite=$1 dir=$cache/$1 root=$cache/$1/root t_suite t rootstate build_s tests_s ipopt verdict
  t_suite=$(now)
  mkdir -p "$dir"
  exec 9>"$dir/.lock"
  flock -n 9 || die "$suite: another pi-check is using $dir"
  if [ -f "$root/.seadrone-pi-check/ready" ]; then rootstate=cached; else rootstate=new; fi
  t=$(now)
  ensure_root "$suite" "$root"
  local root_s
  root_s=$(since "$t")
  say "$suite: root $rootstate ($root_s s)"

  local c=$root/opt/pi-check
  local root_env="SEADRONE_SOLVER_LIB=/opt/pi-check/lib/libseadrone_mpc.so SEADRONE_FAST_SOLVER_LIB=/opt/pi-check/lib/libseadrone_sqp.so"
  rm -rf "$c"
  mkdir -p "$c/src" "$c/tests/runtime" "$c/lib"
  tar -xzf "$work/payload.tar.gz" -C "$c/src"
  cp "$wheel" "$c/"
  cp "$here/tests/__init__.py" "$here/tests/conftest.py" "$c/tests/"
  cp "$here/tests/runtime/"*.py "$c/tests/runtime/"
  cp -r "$here/scenarios" "$c/" # tests/runtime/test_scenario_files reads ../scenarios/thesis
  cp "$work/ref/ipopt.opt" "$c/" # pytest's working directory: the same lifted time limit (below)
  mount_root "$root"
  local log=$dir/run.log
  : >"$log"

  ipopt=$(in_root "$root" pkg-config --modversion ipopt)
  say "$suite: $(in_root "$root" uname -m), Ipopt $ipopt, gcc $(in_root "$root" gcc -dumpversion); build-solver $opt"
  t=$(now)
  if ! { in_root "$root" env CFLAGS_OPT="$opt" /opt/pi-check/src/scripts/build-solver /opt/pi-check/lib/libseadrone_mpc.so &&
    in_root "$root" env CFLAGS_OPT="$opt" /opt/pi-check/src/scripts/build-fast-solver /opt/pi-check/lib/libseadrone_sqp.so; } >>"$log" 2>&1; then
    build_s=$(since "$t")
    umount_root "$root"
    results+=("$suite $ipopt $rootstate $root_s $build_s - - FAIL(build)")
    failed=1
    say "$suite: build FAILED (log: $log)"
    return 0
  fi
  build_s=$(since "$t")
  say "$suite: built in $build_s s; venv + wheel (--no-deps)"
  local wname
  wname=$(basename "$wheel")
  in_root "$root" python3 -m venv --system-site-packages /opt/pi-check/venv >>"$log" 2>&1
  in_root "$root" /opt/pi-check/venv/bin/python -m pip install -q --no-index --no-deps --disable-pip-version-check "/opt/pi-check/$wname" >>"$log" 2>&1
  # The runtime's dependencies that Debian does not package, as `make deploy` gets them on a
  # Pi: PyPI's aarch64 wheels (downloaded here on the host, for the root's Python).
  local pyver
  pyver=$(in_root "$root" python3 -c 'import sys; print("%d.%d" % sys.version_info[:2])')
  mkdir -p "$c/wheels"
  # shellcheck disable=SC2086
  "$py" -m pip download -q --disable-pip-version-check --only-binary=:all: --implementation cp \
    --python-version "$pyver" --platform manylinux2014_aarch64 --platform manylinux_2_28_aarch64 \
    -d "$c/wheels" $pip_packages >>"$log" 2>&1 || { say "$suite: downloading $pip_packages failed (log: $log)"; return 1; }
  # shellcheck disable=SC2086
  in_root "$root" /opt/pi-check/venv/bin/python -m pip install -q --no-index --disable-pip-version-check \
    --find-links /opt/pi-check/wheels $pip_packages >>"$log" 2>&1 || { say "$suite: installing $pip_packages failed (log: $log)"; return 1; }
  local casadi_absent=yes
  if in_root "$root" /opt/pi-check/venv/bin/python -c "import casadi" >/dev/null 2>&1; then casadi_absent=NO; fi

  say "$suite: pytest ${tests}"
  t=$(now)
  local test_rc=0 test_line
  # shellcheck disable=SC2086
  in_root "$root" sh -c "cd /opt/pi-check && $root_env \
    /opt/pi-check/venv/bin/python -m pytest -q -p no:cacheprovider $(printf 'tests/%s ' $tests)" >"$dir/pytest.log" 2>&1 || test_rc=$?
  tests_s=$(since "$t")
  test_line=$(grep -E '(passed|failed|error)' "$dir/pytest.log" | tail -1 | sed 's/=//g; s/^ *//; s/ *$//')
  say "$suite: tests: ${test_line:-no result} ($tests_s s; log: $dir/pytest.log)"

  mkdir -p "$c/ref"
  cp "$work/ref/ipopt.opt" "$c/ref/"
  local b ref_failed=0 verdicts=""
  for b in $backends; do
    local ref_rc=0 cmp
    in_root "$root" sh -c "cd /opt/pi-check/ref && $root_env \
      /opt/pi-check/venv/bin/python /opt/pi-check/src/deploy/reference_solve.py --backend $b" >"$outdir/arm64-$suite-$b.json" 2>>"$log" || ref_rc=$?
    if [ "$ref_rc" = 0 ]; then
      cmp=$(compare_reference "$outdir/x86_64-$b.json" "$outdir/arm64-$suite-$b.json")
    else
      cmp="inf -/- - FAIL"
    fi
    read -r maxdiff iters answered cmpok <<<"$cmp"
    say "$suite: reference solve $b: max|w_arm64 - w_x86_64| = $maxdiff, iterations $iters, answered by $answered -> $cmpok"
    verdicts+="$b:$maxdiff:$cmpok,"
    [ "$cmpok" = ok ] || ref_failed=1
  done

  if [ -n "$count_backends" ]; then
    count_instructions "$suite" "$root" || ref_failed=1
  fi
  umount_root "$root"

  verdict=PASS
  if [ "$test_rc" != 0 ] || [ "$casadi_absent" != yes ] || [ "$ref_failed" != 0 ]; then
    verdict=FAIL
    failed=1
  fi
  say "$suite: casadi absent: $casadi_absent -> $verdict ($(since "$t_suite") s)"
  results+=("$suite $ipopt $rootstate $root_s $build_s ${tests_s}s:${test_line// /_} ${verdicts%,} $verdict")
  exec 9>&-
}

compare_reference() { # X86.json ARM.json -> "maxdiff iterations(arm/x86) backend ok|FAIL"
  "$py" - "$1" "$2" "$tol" <<'PY'
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:3])
tol = float(sys.argv[3])
d = max(abs(x - y) for x, y in zip(a["w"], b["w"])) if a["n_w"] == b["n_w"] else float("inf")
# A fast backend that fell back to Ipopt would compare Ipopt with Ipopt: not this library.
own = b["backend"] == a["backend"] and not a["fallback_to_ipopt"] and not b["fallback_to_ipopt"]
ok = d <= tol and a["ok"] and b["ok"] and own and a["iterations"] == b["iterations"]
print(f"{d:.3g} {b['iterations']}/{a['iterations']} {b['backend']} {'ok' if ok else 'FAIL'}")
PY
}

count_instructions() { # SUITE ROOT: callgrind totals of two replays per backend, arm64 and x86-64
  local suite=$1 root=$2 b n out
  cp "$work/ticks.json" "$root/opt/pi-check/ticks.json"
  # Under callgrind (and qemu) every Ipopt solve would hit the frozen max_cpu_time and stop
  # early, counting the limit instead of the work: both replays run beside the lifted ipopt.opt.
  cp "$work/ref/ipopt.opt" "$root/opt/pi-check/src/"
  cp "$work/ref/ipopt.opt" "$work/src/"
  out=$outdir/instructions-$suite.txt
  : >"$out"
  for b in $count_backends; do
    for n in "$ticks_a" "$ticks_b"; do
      say "$suite: callgrind: $b, $n ticks (arm64 under qemu: minutes)"
      in_root "$root" sh -c "cd /opt/pi-check/src && $root_env valgrind --tool=callgrind \
        --callgrind-out-file=/opt/pi-check/cg.out /opt/pi-check/venv/bin/python deploy/tick_probe.py \
        replay /opt/pi-check/ticks.json --ticks $n --backend $b" >>"$log" 2>&1 ||
        { say "$suite: callgrind ($b, $n) failed (log: $log)"; return 1; }
      echo "arm64 $b $n $(awk '/^totals:/ { print $2 }' "$root/opt/pi-check/cg.out")" >>"$out"
      (cd "$work/src" && "${host_env[@]}" valgrind --tool=callgrind --callgrind-out-file="$work/cg.out" \
        "$py" deploy/tick_probe.py replay "$work/ticks.json" --ticks "$n" --backend "$b") >>"$log" 2>&1 ||
        { say "x86-64 callgrind ($b, $n) failed (log: $log)"; return 1; }
      echo "x86_64 $b $n $(awk '/^totals:/ { print $2 }' "$work/cg.out")" >>"$out"
    done
  done
  awk -v a="$ticks_a" -v b="$ticks_b" -v ghz="$pi_ghz" -v ipc="$pi_ipc" -v hz="$pi_hz" \
    -v over="$pi_overhead" '
    { ir[$1 " " $2 " " $3] = $4; seen[$2] = 1 }
    END {
      split(ipc, c, " ")
      for (k in seen) {
        arm = (ir["arm64 " k " " b] - ir["arm64 " k " " a]) / (b - a)
        x86 = (ir["x86_64 " k " " b] - ir["x86_64 " k " " a]) / (b - a)
        share = 100 * arm * hz / (ghz * 1e9)  # percent of one core at IPC 1
        printf "per tick %s: arm64 %.3g instructions, x86-64 %.3g (ratio %.2f); Pi 4 estimate %.0f %% of one core (%.0f-%.0f), with the loop'"'"'s overhead %.0f %% (%.0f-%.0f)\n", \
          k, arm, x86, arm / x86, share / c[1], share / c[3], share / c[2], \
          over * share / c[1], over * share / c[3], over * share / c[2]
      }
    }' "$out" | tee -a "$out" | sed "s/^/pi-check: $suite: /"
}

for s in "${suites[@]}"; do check_suite "$s"; done

{
  printf '%-9s %-7s %-7s %7s %8s  %-44s %-50s %s\n' suite ipopt root root_s build_s "tests (time:result)" "reference solves (backend:max|dw|:verdict)" result
  for r in "${results[@]}"; do
    # shellcheck disable=SC2086
    printf '%-9s %-7s %-7s %7s %8s  %-44s %-50s %s\n' $r
  done
  echo "tolerance $tol, CFLAGS_OPT $opt, total $(since "$t0") s; x86-64 baseline: $(pkg-config --modversion ipopt) on the host"
} | tee "$outdir/summary.txt"
exit "$failed"
