#!/usr/bin/env bash
# make deploy / make undeploy: put the runtime on a Raspberry Pi (or take it off) over ssh.
#
#   deploy/deploy.sh deploy   USER@HOST      (make deploy PI=USER@HOST [CONFIG=my.toml])
#   deploy/deploy.sh undeploy USER@HOST      (make undeploy PI=USER@HOST [KEEP_CONFIG=1])
#
# Only ssh is needed on the workstation (no rsync, scp, Ansible, Python). The login must be
# root or have sudo (a password prompt works when run from a terminal). One ssh connection is
# shared by all steps (ControlMaster), so a password or key is asked for once.
#
# deploy: packs the runtime tree (deploy/payload.sh: the packages, generated/, the build script,
# the unit), a config (CONFIG; without it config/example-boat.toml, or deploy/config.example.toml,
# installed only when the Pi has none: a deploy without CONFIG never overwrites the Pi's config), sends them to a temporary folder on the Pi and runs deploy/remote-install.sh there
# (see that file for what it installs and checks). Deploying the same tree and config again
# changes nothing and only restarts the service ("unchanged").
# undeploy: stops and removes the service, the seadrone user, /opt/seadrone, /var/lib/seadrone,
# /etc/seadrone (KEEP_CONFIG=1 keeps it), and the Debian packages deploy itself installed
# (KEEP_PACKAGES=1 keeps them; packages that were there before are never touched).
#
# Environment: SSH_OPTS extra ssh options (e.g. "-o Port=2222 -i ~/.ssh/pi"), CONFIG,
# KEEP_CONFIG, KEEP_PACKAGES, DEPLOY_CFLAGS_OPT (default -O2), DEPLOY_STRICT=1.
set -euo pipefail

here=$(cd "$(dirname "$0")/.." && pwd)
say() { printf 'deploy: %s\n' "$*"; }
die() { printf 'deploy: error: %s\n' "$*" >&2; exit 1; }

action=${1:-}
target=${2:-}
case "$action" in deploy | undeploy) ;; *) die "usage: deploy/deploy.sh deploy|undeploy USER@HOST" ;; esac
[ -n "$target" ] || die "no target: make $action PI=user@host (the Raspberry Pi's login)"
[[ "$target" =~ ^([A-Za-z0-9._-]+@)?[A-Za-z0-9._:-]+$ ]] ||
  die "PI='$target' is not USER@HOST (letters, digits, '.', '_', '-', ':' only)"
command -v ssh >/dev/null || die "ssh not found on this workstation (apt-get install openssh-client)"

tmp=$(mktemp -d /tmp/seadrone-deploy.XXXXXX)
control="$tmp/ssh-control"
ssh_base=(ssh -o ControlMaster=auto -o "ControlPath=$control" -o ControlPersist=120 -o ConnectTimeout=15)
# shellcheck disable=SC2206
extra=(${SSH_OPTS:-})
remote_stage=""
cleanup() {
  if [ -S "$control" ]; then
    if [ -n "$remote_stage" ]; then
      "${ssh_base[@]}" "${extra[@]+"${extra[@]}"}" "$target" "rm -rf '$remote_stage'" >/dev/null 2>&1 || true
    fi
    "${ssh_base[@]}" "${extra[@]+"${extra[@]}"}" -O exit "$target" >/dev/null 2>&1 || true
  fi
  rm -rf "$tmp"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

# rsh [SSH-OPTION...] -- REMOTE-COMMAND
rsh() {
  local opts=()
  while [ "$#" -gt 0 ] && [ "$1" != -- ]; do opts+=("$1"); shift; done
  shift
  "${ssh_base[@]}" "${extra[@]+"${extra[@]}"}" "${opts[@]+"${opts[@]}"}" "$target" "$@"
}
tty_flag=()
if [ -t 0 ] && [ -t 1 ]; then tty_flag=(-t); fi # lets sudo ask for a password

say "connecting to $target"
remote_uid=$(rsh -o BatchMode="$([ -t 0 ] && echo no || echo yes)" -- 'id -u' </dev/null) ||
  die "cannot ssh to $target (check PI, keys, SSH_OPTS)"
sudo=""
if [ "$remote_uid" != 0 ]; then
  sudo="sudo"
  rsh -- 'command -v sudo >/dev/null' </dev/null || die "$target: not root and no sudo there"
fi
remote_stage=$(rsh -- 'mktemp -d /tmp/seadrone-deploy.XXXXXX' </dev/null) || die "$target: cannot make a temporary folder"

stage=$tmp/stage
mkdir -p "$stage"
cp "$here/deploy/remote-install.sh" "$stage/"
if [ "$action" = deploy ]; then
  hash=$("$here/deploy/payload.sh" "$stage/payload.tar.gz")
  echo "$hash" >"$stage/payload.sha256"
  if [ -n "${CONFIG:-}" ]; then
    [ -f "$CONFIG" ] || die "CONFIG=$CONFIG: no such file"
    if command -v python3 >/dev/null; then
      python3 -c 'import sys, tomllib; tomllib.load(open(sys.argv[1], "rb"))' "$CONFIG" 2>"$tmp/toml.err" ||
        die "CONFIG=$CONFIG is not valid TOML: $(tail -1 "$tmp/toml.err")"
    fi
    cp "$CONFIG" "$stage/config.toml"
    echo replace >"$stage/config.mode"
  else
    # the runtime's own example when the tree has one, else the placeholder beside this script
    example=$here/config/example-boat.toml
    [ -f "$example" ] || example=$here/deploy/config.example.toml
    cp "$example" "$stage/config.toml"
    echo default >"$stage/config.mode"
  fi
  say "payload ${hash:0:12} ($(du -k "$stage/payload.tar.gz" | cut -f1) KiB), config $(cat "$stage/config.mode") -> $target:$remote_stage"
fi
tar -C "$stage" -czf - . | rsh -- "tar -xzf - -C '$remote_stage'" || die "copying to $target failed"

envs="DEPLOY_CFLAGS_OPT='${DEPLOY_CFLAGS_OPT:--O2}' DEPLOY_STRICT='${DEPLOY_STRICT:-0}'"
if [ "$action" = deploy ]; then
  cmd="$sudo env $envs bash '$remote_stage/remote-install.sh' install '$remote_stage'"
else
  flags=""
  [ "${KEEP_CONFIG:-0}" = 1 ] && flags="$flags --keep-config"
  [ "${KEEP_PACKAGES:-0}" = 1 ] && flags="$flags --keep-packages"
  cmd="$sudo bash '$remote_stage/remote-install.sh' uninstall$flags"
fi
t0=$SECONDS
rc=0
rsh "${tty_flag[@]+"${tty_flag[@]}"}" -- "$cmd" || rc=$?
[ "$rc" = 0 ] || die "$action on $target failed (exit $rc; the messages above say where)"
say "$action on $target done in $((SECONDS - t0)) s"
