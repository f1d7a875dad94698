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

# Everything (what CI runs), in two parts. First every test but the realtime flights, on JOBS
# pytest-xdist workers (3 unless you set it; 2 cores here): much of a ROS test's time is spent
# waiting (node processes starting and discovering each other, timeouts), which another worker's
# test fills; tests that share a module's flight stay on one worker (xdist_group). Then the
# realtime flights, one at a time with the machine to themselves: a busy neighbour makes them miss
# their rate. `make test JOBS=0` runs the first part in pytest's own process. Interrupted (Ctrl-C:
# pytest's exit 2), the first part ends make test.
JOBS ?= 3
# `pytest ARGS`, shown as it runs; pytest's exit 5 (no test collected) becomes 1. Leaves rc.
PYTEST = echo '$(BIN)/python -m pytest $(1)'; $(BIN)/python -m pytest $(1); rc=$$?; \
	if [ $$rc -eq 5 ]; then echo 'make test: pytest $(1): no test collected' >&2; rc=1; fi
test: $(STAMP)
	$(BIN)/python -m hfv_control.tools.warm
	@echo "make test, part 1 of 2: every test but the realtime flights, on $(JOBS) pytest-xdist workers"; \
	$(call PYTEST,-q -n $(JOBS) --dist loadgroup -m "not realtime"); status=$$rc; \
	if [ $$rc -eq 2 ]; then exit 2; fi; \
	echo "make test, part 2 of 2: the realtime flights, one at a time"; \
	$(call PYTEST,-q -m realtime); [ $$rc -eq 0 ] || status=$$rc; \
	exit $$status

# The pure core alone (test/unit), never importing rclpy: for a change to the maths. FAST_JOBS
# workers, one a core: these tests are work, not waiting (61 s on two, 65 s on three, 103 s in one
# here). test_pacing's ticks on the wall clock run beside the others here: its checks are of order,
# of overruns counted and of no burst after one, not of latency.
FAST_JOBS ?= 2
test-fast: $(STAMP)
	HFV_TEST_TIER=fast $(BIN)/python -m pytest -q -n $(FAST_JOBS) --dist loadgroup -p no:launch_testing -p no:launch_ros -p no:launch_pytest test/unit

soak: $(STAMP)
	$(BIN)/python -m pytest -q -s -m soak --run-soak

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

clean:
	rm -rf $(VENV) build install log *.egg-info
