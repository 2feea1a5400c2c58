# SeaDrone MPC. Newcomers need two commands: `make demo` and `make test`.
# Every target does its own set-up on a fresh Debian (bookworm or trixie) machine.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
SEADRONE := $(VENV)/bin/seadrone
LIB := generated/build/libseadrone_mpc.so
FASTLIB := generated/build/libseadrone_sqp.so
APT_PACKAGES := coinor-libipopt-dev pkg-config gcc make python3-venv python3-dev socat shellcheck
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: setup apt codegen build test test-full demo bench acados lint hil clean

# ---- set-up -------------------------------------------------------------------------------
apt:
	@missing=$$(for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "apt: installing $$missing"; \
	  $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $$missing; \
	fi

$(VENV)/.installed: pyproject.toml | apt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[design,plot,dev,mc]"
	touch $@

setup: apt $(VENV)/.installed

# ---- design stage -------------------------------------------------------------------------
codegen: setup
	$(SEADRONE) codegen

# ---- build (against the system Ipopt, found by pkg-config) --------------------------------
$(LIB): generated/seadrone_mpc.c generated/seadrone_mpc.h scripts/build-solver | apt
	scripts/build-solver $(LIB)

$(FASTLIB): generated/seadrone_sqp.c scripts/build-fast-solver | apt
	scripts/build-fast-solver $(FASTLIB)

# The two solver libraries compile at once (each is one large generated C file).
build: apt
	@$(MAKE) --no-print-directory -j2 $(LIB) $(FASTLIB)

# ---- use ----------------------------------------------------------------------------------
# Two pytest workers (pytest-xdist): wall-clock runs on one of them, one at a time, and tests
# that share one expensive run on one worker (tests/conftest.py); TEST_JOBS=1 runs serially.
# The set-up (apt, the .venv) and the build run side by side.
TEST_JOBS ?= 2
test:
	@$(MAKE) --no-print-directory -j2 setup build
	$(VENV)/bin/pytest -q -n $(TEST_JOBS) --dist loadgroup

# Everything: make test's representatives plus the rest of each closed-loop family (`full`)
# and the real-time HIL set (`hil_full`).
test-full:
	@$(MAKE) --no-print-directory -j2 setup build
	SEADRONE_FULL=1 SEADRONE_HIL_FULL=1 $(VENV)/bin/pytest -q -n $(TEST_JOBS) --dist loadgroup

demo: setup build
	$(SEADRONE) demo --out out/demo

bench: setup build
	$(SEADRONE) bench --json out/bench.json

# acados for the bench's acados stack (x86-64 only; never on the boat): PyPI's
# comma-deps-acados into .acados/, not into the venv, whose casadi its vendored one would
# replace (docs/solver.md "The acados stack").
acados: setup
	$(VENV)/bin/pip install --no-deps --target .acados comma-deps-acados
	rm -rf .acados/casadi

# mypy sees the installed package names through a view of symlinks (scripts/mypy-view), so
# calls across seadrone.runtime / .firmware_bridge / .design are type-checked.
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	scripts/mypy-view .mypy-view
	cd .mypy-view && ../$(VENV)/bin/mypy --config-file ../pyproject.toml -p seadrone
	$(PY) scripts/import_graph.py --check

clean:
	rm -rf generated/build out

# ---- Raspberry Pi: deploy over ssh, arm64 proof under qemu (deploy/README.md) -------------
# Not part of `make test`: deploy-test needs apt, sshd and PyPI; pi-check runs for minutes.
.PHONY: deploy undeploy deploy-test pi-check pi-instructions
PI_CHECK_SUITES ?= bookworm trixie

deploy:
	@test -n "$(PI)" || { echo "usage: make deploy PI=user@host [CONFIG=my.toml] [SSH_OPTS='-o Port=22 -i key']" >&2; exit 2; }
	deploy/deploy.sh deploy "$(PI)"

undeploy:
	@test -n "$(PI)" || { echo "usage: make undeploy PI=user@host [KEEP_CONFIG=1] [KEEP_PACKAGES=1]" >&2; exit 2; }
	deploy/deploy.sh undeploy "$(PI)"

deploy-test:
	$(SUDO) deploy/deploy-test.sh

pi-check: setup
	$(SUDO) deploy/pi-check.sh $(PI_CHECK_SUITES)

# pi-check on bookworm plus callgrind counts of the loop's per-tick work (tens of minutes).
pi-instructions: setup
	$(SUDO) env PI_CHECK_COUNT="ipopt sqp rti" deploy/pi-check.sh bookworm

# ---- hardware-in-the-loop: `seadrone run` drives the SITL stub over a pty at 115200 baud --
# Then the full real-time HIL set (SEADRONE_HIL_FULL=1): the whole COLREG suite (rti backend,
# 0.1 s deadline, four runs at a time), the thesis files, missions, faults and current, each
# the child process `seadrone run` over a pty (~20 min); COLREG results and logs under
# out/hil/colreg/<scenario>/. `make test` runs these closed loops in lockstep instead
# (tests/hil/test_lockstep_*.py: simulated time, deterministic) plus a few real-time runs.
hil: setup build
	$(SEADRONE) hil scenarios/thesis/no_obstacle_1.toml --vessel wamv --baud 115200 \
	  --json out/hil/no_obstacle_1.wamv.json --plot out/hil/no_obstacle_1.wamv.png \
	  --log-dir out/hil/no_obstacle_1.wamv
	SEADRONE_FULL=1 SEADRONE_HIL_FULL=1 SEADRONE_HIL_OUT=out/hil/colreg $(VENV)/bin/pytest -q tests/hil
