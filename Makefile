# manilong-ms: `make demo` runs the main job offline on embedded defaults, `make test` the test suite.
# Both run `setup` first: system packages (as root, Debian 12), then a .venv with everything pinned.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PYTHON ?= python3
export WANDB_MODE ?= offline

.PHONY: setup system demo test test-fast lint bench clean

setup: system $(STAMP)

system:
	@bash scripts/setup_system.sh

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[dev]"
	touch $(STAMP)

demo: setup
	$(VENV)/bin/manilong demo --out demo_out

# a line per test file as it finishes, and the 15 slowest tests at the end (the suite's budget: 15 min on 2 cores)
test: setup
	$(PY) -m pytest -n 2 --dist loadgroup -q --durations=15 tests

test-fast: setup
	$(PY) -m pytest -n 2 --dist loadgroup -q --durations=15 -m "not slow" tests

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

bench: setup
	$(VENV)/bin/manilong bench sim --json

clean:
	rm -rf demo_out .pytest_cache
