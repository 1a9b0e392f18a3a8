# dwd: every target creates .venv from the committed lock when it is missing or out of date.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
LOCK := requirements.lock
UV_VERSION := 0.13.15
EXTRAS := --extra codegen --extra sim --extra dev

.PHONY: venv venv-ray generate demo test test-all test-slow test-ray test-browser test-latest lint lock \
	bench clean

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

# Ray, an optional extra for sweeps on a cluster (`dwd bench tracking --ray`), locked beside
# the main lock (the shared packages at its versions) and installed into the same .venv.
RAY_LOCK := requirements-ray.lock
RAY_STAMP := $(VENV)/.ray-installed
venv-ray: $(RAY_STAMP)

$(RAY_STAMP): $(STAMP) $(RAY_LOCK)
	$(PY) -m pip install --quiet --require-hashes --no-deps -r $(RAY_LOCK)
	$(PY) -m pip check
	@touch $(RAY_STAMP)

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

# The sweep on a local Ray against the same jobs in processes (installs the ray extra).
test-ray: $(RAY_STAMP) generate
	DWD_REQUIRE_RAY=1 $(PY) -m pytest -m ray tests/test_bench_tracking_ray.py

test-all: test test-slow test-ray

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
	.venv-lock/bin/uv pip compile pyproject.toml --extra ray -c $(LOCK) \
		--universal --python-version 3.11 --generate-hashes --quiet -o $(RAY_LOCK)

bench: $(STAMP) generate
	$(VENV)/bin/dwd bench compute
	$(VENV)/bin/dwd bench bus
	$(VENV)/bin/dwd bench sim
	$(VENV)/bin/dwd bench loop

clean:
	rm -rf generated/*/ .pytest_cache
