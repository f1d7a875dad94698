# Two commands matter: `make demo` and `make test`. Both bootstrap .venv on first use.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

# Discovery stays on this machine; every process started from here inherits it.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export PYTHONDONTWRITEBYTECODE := 1
# ROS domains (docs/ros.md): the demo flies on ROS_DOMAIN_ID (42 unless you set it) and the next
# one; the tests take a fresh domain each in 1..100 unless you set ROS_DOMAIN_ID (then all on it).

.PHONY: demo test test-fast soak bench venv clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --upgrade pip==24.3.1
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	$(BIN)/python -m hfv_control.tools.warm
	touch $(STAMP)

demo: export ROS_DOMAIN_ID ?= 42
demo: $(STAMP)
	$(BIN)/hfv-demo

# Everything (what CI runs), one test at a time: the realtime flights and the multi-process runs
# need the machine's two cores to themselves (two pytest-xdist workers made them miss their rate
# and starve each other's readers, for no shorter run). pytest's exit 5 (no test collected) is a
# failure here, not a pass.
test: $(STAMP)
	$(BIN)/python -m hfv_control.tools.warm
	$(BIN)/python -m pytest -q; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests" >&2; exit 1; fi; exit $$rc

# The pure core alone (test/unit), never importing rclpy: seconds, for a change to the maths.
test-fast: $(STAMP)
	HFV_TEST_TIER=fast $(BIN)/python -m pytest -q -p no:launch_testing -p no:launch_ros -p no:launch_pytest test/unit

soak: $(STAMP)
	$(BIN)/python -m pytest -q -s -m soak --run-soak

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

clean:
	rm -rf $(VENV) build install log *.egg-info
