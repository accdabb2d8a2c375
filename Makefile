# Two commands on a fresh machine: `make sitl` and `make test`.
# Another interpreter: `make test PYTHON=python3.13` (its own venv, .venv-3.13); every supported one:
# `make test-matrix`.
PYTHON ?= python3

# pyenv's shims run python3.X only for the versions pyenv has selected: select every installed one
# (the current first, so python3 stays what it was) so that PYTHON=python3.13 finds an installed 3.13.
ifneq ($(shell command -v pyenv 2>/dev/null),)
ifeq ($(origin PYENV_VERSION),undefined)
export PYENV_VERSION := $(shell pyenv version-name 2>/dev/null):$(shell pyenv versions --bare 2>/dev/null | tr '\n' ':')
endif
endif

PYVER := $(shell $(if $(PYENV_VERSION),PYENV_VERSION='$(PYENV_VERSION)') $(PYTHON) -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null)
VENV ?= $(if $(filter python3,$(PYTHON)),.venv,.venv-$(PYVER))
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

# The versions the suite is known to pass with (requirements/lock.txt, one file for Python 3.10-3.13,
# made by `make lock` from pyproject.toml's ranges): `make test` and CI install exactly these.
# pyproject.toml keeps ranges, for installing the package into an environment of one's own.
LOCK := requirements/lock.txt
LOCK_NO_DEPS := requirements/no-deps.txt
EXTRAS := test,campaign,jsbsim,live
LOCK_PYTHON := 3.10

.PHONY: venv sitl test test-matrix check lint typecheck bench bench-plan soak chaos lock clean
SOAK_MINUTES ?= 30

$(PY):
	@test -n "$(PYVER)" || { echo "make: PYTHON=$(PYTHON) does not run (not installed?)" >&2; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip

$(STAMP): $(PY) pyproject.toml $(LOCK) $(LOCK_NO_DEPS)
	$(PY) -m pip install -q -r $(LOCK) -e '.[$(EXTRAS)]'
	$(PY) -m pip install -q --no-deps -r $(LOCK_NO_DEPS)
	@# the project's bytecode, once: where PYTHONDONTWRITEBYTECODE is set, every flight process would
	@# compile its modules again (about 0.13 CPU s of a flight's plant and companion); stale files are
	@# recompiled in memory as usual
	$(PY) -m compileall -q companion plantsim protocol tools
	touch $(STAMP)

venv: $(STAMP)

SITL_ARGS ?=
sitl: $(STAMP)
	$(PY) -m tools sitl $(SITL_ARGS)

# `make test` runs the static checks first (ruff, then mypy as configured in pyproject.toml).
# Two pytest workers: most tests wait on real processes talking over loopback, so two in parallel
# roughly halve the wall time on a 2-core machine (922 tests: 6 min against 10 serially; 1643 tests: 6.5-9 min,
# the machine's speed varying by half from hour to hour).
PYTEST_WORKERS ?= 2
test: check
	$(PY) -m pytest -q -n $(PYTEST_WORKERS) --durations=10

check: lint typecheck

lint: $(STAMP)
	$(PY) -m ruff check protocol plantsim companion tools tests

# mypy as pyproject.toml's oldest Python (3.10), against the default venv's locked stubs. The lock
# holds a different numpy for each Python (2.2 on 3.10, 2.4 on 3.11, 2.5 from 3.12), whose type stubs
# disagree about array shapes, so another interpreter's venv (`make test PYTHON=python3.X`) checks the
# source's types once, here, and runs the suite for what that Python does at run time.
typecheck: $(STAMP)
ifeq ($(VENV),.venv)
	$(PY) -m mypy
else
	@echo "typecheck: checked on the default venv (make typecheck), not against $(VENV)'s numpy stubs"
endif

bench: $(STAMP)
	$(PY) -m tools bench

# the plan controller: every leg of steps, plans, gain errors and models against its limit (minutes)
bench-plan: $(STAMP)
	$(PY) -m tools bench-plan

soak: $(STAMP)
	$(PY) -m tools soak --minutes $(SOAK_MINUTES) --rate 100

# The chaos campaign (not in `make test`): 200 short lockstep flights through random link faults,
# RC failsafes and gain errors (tools/campaign/chaos.toml), then `tools chaos` checks that every
# flight ended classified, every recording reads back indexed and no engaged tick passed the
# envelope, and writes $(CHAOS_DIR)/chaos.md and chaos.png. The campaign's own exit status is 1
# when any flight did not complete (a released flight is an outcome here, not a failure): ignored.
# It resumes an interrupted campaign. About 35 min on two cores loaded by other work, niced.
CHAOS_DIR ?= runs/chaos
chaos: $(STAMP)
	-nice $(PY) -m tools campaign tools/campaign/chaos.toml --out $(CHAOS_DIR) --resume --no-plots
	nice $(PY) -m tools chaos $(CHAOS_DIR) --overwrite

# The suite on each supported Python that is installed (3.10 up, as pyproject.toml claims), each in
# its own venv; a summary line per interpreter, and a failure if any failed or none was found.
MATRIX ?= 3.10 3.11 3.12 3.13
test-matrix:
	@bash .ci/test-matrix $(MATRIX)

# Refresh the lock from pyproject.toml's ranges (newest versions the registry has; then run the
# suite, ideally `make test-matrix`, before committing it). uv resolves for every Python from
# $(LOCK_PYTHON) up at once, with markers where they need different versions.
lock: $(PY)
	$(PY) -m pip install -q uv
	UV_PYTHON_DOWNLOADS=never $(VENV)/bin/uv pip compile -q pyproject.toml --extra $(subst $(comma), --extra ,$(EXTRAS)) \
		--universal --python-version $(LOCK_PYTHON) --custom-compile-command 'make lock' -o $(LOCK)
	UV_PYTHON_DOWNLOADS=never $(VENV)/bin/uv pip compile -q requirements/no-deps.in --no-deps \
		--universal --python-version $(LOCK_PYTHON) --custom-compile-command 'make lock' -o $(LOCK_NO_DEPS)
comma := ,

clean:
	rm -rf .venv .venv-3.* build *.egg-info
