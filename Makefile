# Two commands on a fresh machine: `make sitl` and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv sitl test check lint typecheck bench bench-plan soak clean
SOAK_MINUTES ?= 30

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip

$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install -q -e '.[test,campaign,jsbsim,live]'
	$(PY) -m pip install -q --no-deps mavproxy pyserial
	touch $(STAMP)

venv: $(STAMP)

SITL_ARGS ?=
sitl: $(STAMP)
	$(PY) -m tools sitl $(SITL_ARGS)

# `make test` runs the static checks first (ruff, then mypy as configured in pyproject.toml).
# Two pytest workers: most tests wait on real processes talking over loopback, so two in parallel
# roughly halve the wall time on a 2-core machine (922 tests: 6 min against 10 serially).
PYTEST_WORKERS ?= 2
test: check
	$(PY) -m pytest -q -n $(PYTEST_WORKERS) --durations=10

check: lint typecheck

lint: $(STAMP)
	$(PY) -m ruff check protocol plantsim companion tools tests

typecheck: $(STAMP)
	$(PY) -m mypy

bench: $(STAMP)
	$(PY) -m tools bench

# the plan controller: every leg of steps, plans, gain errors and models against its limit (minutes)
bench-plan: $(STAMP)
	$(PY) -m tools bench-plan

soak: $(STAMP)
	$(PY) -m tools soak --minutes $(SOAK_MINUTES) --rate 100

clean:
	rm -rf $(VENV) build *.egg-info
