#!/usr/bin/env bash
# Pack what the Raspberry Pi needs into one deterministic tarball and print its sha256.
#
#   deploy/payload.sh OUT.tar.gz                      what `make deploy` ships: the boat's code
#   PAYLOAD_SCOPE=full deploy/payload.sh OUT.tar.gz   also the workstation's (for pi-check)
#
# Contents (paths relative to the repository root): pyproject.toml, setup.py, README.md, the
# packages seadrone/ runtime/ firmware_bridge/ generated/ (C source, header, manifest, compat
# header; never generated/build/), scripts/, scenarios/ and config/ (examples), and the deploy/
# files the Pi runs. The boat's payload leaves out what only a workstation runs: design/,
# runtime/evaluation/, firmware_bridge/sitl/ and deploy/tick_probe.py (setup.py lists only the
# packages that are there, so the wheel built on the Pi has none of them).
# The same tree gives the same bytes (sorted names, fixed mtime/owner/mode, gzip -n), so the
# hash says whether anything changed since the last deploy.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
out=${1:?usage: deploy/payload.sh OUT.tar.gz}

cd "$here"
scope=${PAYLOAD_SCOPE:-boat}
case $scope in
  boat) workstation_only=(-path design -o -path runtime/evaluation -o -path firmware_bridge/sitl -o -path deploy/tick_probe.py) ;;
  full) workstation_only=(-false) ;;
  *) echo "payload: PAYLOAD_SCOPE must be boat or full, not $scope" >&2; exit 2 ;;
esac
for p in pyproject.toml setup.py README.md seadrone runtime firmware_bridge design generated scripts/build-solver; do
  [ -e "$p" ] || { echo "payload: $here/$p is missing" >&2; exit 1; }
done
[ -f generated/seadrone_mpc.c ] || { echo "payload: generated/seadrone_mpc.c is missing (run make codegen)" >&2; exit 1; }

extra_dirs=()
for d in scenarios config; do [ -d "$d" ] && extra_dirs+=("$d"); done
list=$(mktemp)
trap 'rm -f "$list"' EXIT
{
  printf '%s\n' pyproject.toml setup.py README.md \
    deploy/remote-install.sh deploy/seadrone.service deploy/reference_solve.py deploy/loop_probe.py
  [ "$scope" = full ] && printf '%s\n' deploy/tick_probe.py
  find seadrone runtime firmware_bridge design generated scripts "${extra_dirs[@]}" \
    \( -name __pycache__ -o -path generated/build -o -name '*.egg-info' -o "${workstation_only[@]}" \) -prune -o \
    -type f ! -name '*.pyc' ! -name '*.so' ! -name '*.o' ! -name '*.tmp.*' -print
} | LC_ALL=C sort -u >"$list"

mkdir -p "$(dirname "$out")"
LC_ALL=C tar --create --no-recursion --files-from="$list" \
  --sort=name --mtime='@0' --owner=0 --group=0 --numeric-owner \
  --mode='u+rwX,go+rX,go-w' --format=gnu |
  gzip -n -6 >"$out.tmp.$$"
mv -f "$out.tmp.$$" "$out"
sha256sum "$out" | cut -d' ' -f1
