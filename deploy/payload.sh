#!/usr/bin/env bash
# Pack what the Raspberry Pi needs into one deterministic tarball and print its sha256.
#
#   deploy/payload.sh OUT.tar.gz
#
# Contents (paths relative to the repository root): pyproject.toml, README.md, the packages
# seadrone/ runtime/ firmware_bridge/ design/ generated/ (C source, header, manifest, compat
# header; never generated/build/), scripts/, scenarios/ and config/ (examples), and the deploy/
# files the Pi runs. design/ is carried only because the wheel lists it; nothing on the Pi imports it.
# The same tree gives the same bytes (sorted names, fixed mtime/owner/mode, gzip -n), so the
# hash says whether anything changed since the last deploy.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
out=${1:?usage: deploy/payload.sh OUT.tar.gz}

cd "$here"
for p in pyproject.toml README.md seadrone runtime firmware_bridge design generated scripts/build-solver; do
  [ -e "$p" ] || { echo "payload: $here/$p is missing" >&2; exit 1; }
done
[ -f generated/seadrone_mpc.c ] || { echo "payload: generated/seadrone_mpc.c is missing (run make codegen)" >&2; exit 1; }

extra_dirs=()
for d in scenarios config; do [ -d "$d" ] && extra_dirs+=("$d"); done
list=$(mktemp)
trap 'rm -f "$list"' EXIT
{
  printf '%s\n' pyproject.toml README.md \
    deploy/remote-install.sh deploy/seadrone.service deploy/reference_solve.py deploy/loop_probe.py \
    deploy/tick_probe.py
  find seadrone runtime firmware_bridge design generated scripts "${extra_dirs[@]}" \
    \( -name __pycache__ -o -path generated/build -o -name '*.egg-info' \) -prune -o \
    -type f ! -name '*.pyc' ! -name '*.so' ! -name '*.o' ! -name '*.tmp.*' -print
} | LC_ALL=C sort -u >"$list"

mkdir -p "$(dirname "$out")"
LC_ALL=C tar --create --no-recursion --files-from="$list" \
  --sort=name --mtime='@0' --owner=0 --group=0 --numeric-owner \
  --mode='u+rwX,go+rX,go-w' --format=gnu |
  gzip -n -6 >"$out.tmp.$$"
mv -f "$out.tmp.$$" "$out"
sha256sum "$out" | cut -d' ' -f1
