# Two entry points for a fresh machine: `make demo` and `make test`. Both build everything they
# need themselves: the virtual environment, the Python packages (ranges in pyproject.toml, the
# exact versions in constraints.txt) and the Rust extension (release build, installed in place
# by maturin).
SHELL := /bin/bash
.DEFAULT_GOAL := help

VENV    ?= .venv
PY      := $(VENV)/bin/python
EXTRAS  ?= train,dev,baselines,ray
# Every pip call (also the one maturin makes) installs the versions of the lock.
CONSTRAINTS := $(CURDIR)/constraints.txt
export PIP_CONSTRAINT := $(CONSTRAINTS)
# Headless MuJoCo rendering (software OpenGL); callers may override with egl.
export MUJOCO_GL ?= osmesa
export PYOPENGL_PLATFORM ?= $(MUJOCO_GL)

RUST_SRC := Cargo.toml $(shell find rust -name '*.rs' -o -name 'Cargo.toml')
# maturin's range lives in pyproject.toml (the dev extra), its version in constraints.txt.
MATURIN_REQ = $(shell $(PY) -c "import tomllib; d = tomllib.load(open('pyproject.toml', 'rb')); print(next(r for r in d['project']['optional-dependencies']['dev'] if r.startswith('maturin')))")

.PHONY: help setup demo test test-rust test-python lint fmt bench paper gl constraints clean

help:
	@echo "make demo   - set up everything, then run the main job"
	@echo "make test   - set up everything, then run every test (cargo + pytest)"
	@echo "make lint   - cargo fmt --check, clippy, ruff"
	@echo "make bench  - criterion benchmarks of the Rust core"
	@echo "make paper  - rebuild the paper's Tables I and II (reports/paper/, about 20 min on 2 cores)"

$(PY):
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip

# Python dependencies (and a first build of the extension) whenever pyproject.toml or the lock
# changes.
$(VENV)/.deps: pyproject.toml constraints.txt | $(PY)
	$(PY) -m pip install -q -c $(CONSTRAINTS) "$(MATURIN_REQ)"
	$(VENV)/bin/maturin develop --release --extras $(EXTRAS)
	touch $@

# Rebuild the extension in place whenever the Rust sources change.
$(VENV)/.ext: $(RUST_SRC) $(VENV)/.deps
	$(VENV)/bin/maturin develop --release --skip-install
	touch $@

setup: $(VENV)/.ext

# Software OpenGL for headless rendering tests (Debian's libosmesa6), installed when missing.
gl:
	@if [ "$(MUJOCO_GL)" = osmesa ] && ! ldconfig -p | grep -q libOSMesa; then \
	  echo "installing libosmesa6 for headless rendering"; \
	  (apt-get install -y -q libosmesa6 >/dev/null 2>&1 || \
	   (apt-get update -q >/dev/null && apt-get install -y -q libosmesa6 >/dev/null)) || \
	  echo "warning: could not install libosmesa6; rendering tests will fail"; \
	fi

demo: setup gl
	$(PY) -m training.demo

test: setup gl test-rust test-python

test-rust:
	cargo test --workspace --release

test-python: setup
	$(PY) -m pytest -q

lint: setup
	cargo fmt --all --check
	cargo clippy --workspace --all-targets --release -- -D warnings
	$(VENV)/bin/ruff check safe_env training tests
	$(VENV)/bin/ruff format --check safe_env training tests

fmt: setup
	cargo fmt --all
	$(VENV)/bin/ruff format safe_env training tests
	$(VENV)/bin/ruff check --fix safe_env training tests

bench:
	cargo bench -p rdcbf

# The README's reproduced tables; PAPER_ARGS adds or overrides options.
PAPER_ARGS ?=
paper: setup
	$(PY) -m training.reproduce_paper --table both --latency both --seeds 0 1 2 3 4 --runs 50 \
	  --mpc-runs 10 --out reports/paper $(PAPER_ARGS)

# Rewrite the lock from the current environment (after changing a range in pyproject.toml).
constraints: setup
	{ sed -n '1,3p' constraints.txt; PIP_CONSTRAINT= $(PY) -m pip freeze --exclude-editable | \
	  grep -iv '^safe.env'; } > constraints.txt.new && mv constraints.txt.new constraints.txt

clean:
	rm -rf $(VENV) target
