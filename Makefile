# SeaDrone MPC. Newcomers need two commands: `make demo` and `make test`.
# Every target does its own set-up on a fresh Debian (bookworm or trixie) machine.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
SEADRONE := $(VENV)/bin/seadrone
LIB := generated/build/libseadrone_mpc.so
APT_PACKAGES := coinor-libipopt-dev pkg-config gcc make python3-venv python3-dev socat
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: setup apt codegen build test demo bench lint hil clean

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
	$(PY) -m pip install -q -e ".[design,plot,dev]"
	touch $@

setup: apt $(VENV)/.installed

# ---- design stage -------------------------------------------------------------------------
codegen: setup
	$(SEADRONE) codegen

# ---- build (against the system Ipopt, found by pkg-config) --------------------------------
$(LIB): generated/seadrone_mpc.c generated/seadrone_mpc.h scripts/build-solver | apt
	scripts/build-solver $(LIB)

build: apt $(LIB)

# ---- use ----------------------------------------------------------------------------------
test: setup build
	$(VENV)/bin/pytest -q

demo: setup build
	$(SEADRONE) demo --out out/demo

bench: setup build
	$(SEADRONE) bench --json out/bench.json

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy runtime firmware_bridge

clean:
	rm -rf generated/build out
