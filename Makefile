# dwd: every target creates .venv from the committed lock when it is missing or out of date.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
LOCK := requirements.lock
UV_VERSION := 0.13.15
EXTRAS := --extra codegen --extra sim --extra dev

.PHONY: venv generate demo test test-all test-slow test-browser test-latest lint lock bench clean

venv: $(STAMP)

# The lock is what was tested: exact versions with hashes, installed without resolving anything.
# A changed lock or pyproject rebuilds the venv from scratch, so nothing stale stays behind.
$(STAMP): pyproject.toml $(LOCK)
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --require-hashes --no-deps -r $(LOCK)
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	$(PY) -m pip check
	@touch $(STAMP)

generate: $(STAMP)
	$(PY) -m dwd_codegen generate

demo: $(STAMP) generate
	$(VENV)/bin/dwd demo

# The fast suite (the default) on every core (pytest-xdist; JOBS=0 runs it in one process);
# test-all adds the slow tests, one at a time (what CI runs).
JOBS ?= auto
test: $(STAMP) generate
	$(PY) -m ruff check .
	$(PY) -m pytest -n $(JOBS) --dist worksteal

test-slow: $(STAMP) generate
	$(PY) -m pytest -m slow

test-all: test test-slow

# The web viewer in headless Chromium (Debian's package, installed when missing); not in `test`.
test-browser: $(STAMP) generate
	@command -v chromium >/dev/null || { apt-get update && apt-get install -y chromium; }
	$(PY) -m pytest -m browser -s tests/test_viewer_browser.py

# Before moving the lock: the newest release of every dependency (within pyproject's ranges)
# in a throw-away copy and venv, the fast suite and the demo; a failure names what differs.
test-latest:
	$(PYTHON) tools/test_latest.py --lock $(LOCK)

lint: $(STAMP)
	$(PY) -m ruff check .

# Refresh the lock to today's newest releases (then run `make test-latest`, review the diff).
lock:
	@test -x .venv-lock/bin/uv || { $(PYTHON) -m venv .venv-lock && .venv-lock/bin/pip install --quiet uv==$(UV_VERSION); }
	.venv-lock/bin/uv pip compile pyproject.toml requirements-tools.in $(EXTRAS) \
		--universal --python-version 3.11 --generate-hashes --upgrade --quiet -o $(LOCK)

bench: $(STAMP) generate
	$(VENV)/bin/dwd bench compute
	$(VENV)/bin/dwd bench bus
	$(VENV)/bin/dwd bench sim
	$(VENV)/bin/dwd bench loop

clean:
	rm -rf generated/*/ .pytest_cache
