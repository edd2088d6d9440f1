# `make demo` and `make test` work on a fresh machine: they create .venv when it is missing.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export AMENT_PREFIX_PATH ?= $(abspath $(VENV))
export PYTHONDONTWRITEBYTECODE :=

.PHONY: demo test test-hosts bench venv clean browser

venv: $(STAMP)

$(STAMP): requirements.txt setup.py package.xml biped_sim/ros/_relay.c
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/biped-walk theory
	@echo
	$(VENV)/bin/biped-walk run --params-file msg_configs/paper_period1.yaml --bag bags/demo_period1.mcap --overwrite
	@echo
	$(VENV)/bin/biped-walk info bags/demo_period1.mcap
	@echo
	$(VENV)/bin/biped-walk analyze bags/demo_period1.mcap

test: $(STAMP) browser
	$(PY) -m pytest -q tests

# the report's browser tests (tests/e2e/test_report.py) need Debian's chromium: installed here
# with apt when it is missing (root, as on CI); the tests fail, never skip, without it
browser:
	@command -v chromium >/dev/null 2>&1 || (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null)

# three hosts in network namespaces (needs root and iproute2; fails, never skips, without them)
test-hosts: $(STAMP)
	$(PY) -m pytest -q tests/hosts

bench: $(STAMP)
	$(PY) scripts/bench_core.py
	$(PY) scripts/bench_ros.py
	$(PY) scripts/bench_analysis.py
	$(PY) scripts/bench_bag.py
	$(PY) scripts/bench_mfpt.py

clean:
	rm -rf $(VENV) build *.egg-info
