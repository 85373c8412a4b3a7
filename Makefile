# Entry points for users and CI.  Every target does its own set-up, so a fresh
# Debian machine with Python 3.11 needs only `make demo` or `make test`.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
REQ_STAMP := $(VENV)/.requirements-installed
IN_ENV := tools/in_env
DEMO_ARGS ?=
PYTEST_ARGS ?=
VCAN_SET ?= full

export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.PHONY: setup build demo test test-fast test-vcan lint bench gait-map clean

setup: $(REQ_STAMP) build

$(REQ_STAMP): requirements.txt
	tools/bootstrap_venv.sh $(PYTHON) $(VENV)
	$(VENV)/bin/python -m pip install --quiet --disable-pip-version-check -r requirements.txt \
		> $(VENV)/pip-install.log 2>&1 || { grep -v 'is ignored: it is neither' $(VENV)/pip-install.log; exit 1; }
	$(VENV)/bin/python -c 'import rclpy, numpy, scipy, can, cantools, rosbags' 
	@touch $@

# --symlink-install: code edits are live without a rebuild; rebuild only when
# entry points or data files change.  colcon is cheap here (~4 s).
build: $(REQ_STAMP)
	cd ros2_ws && flock /tmp/snake-colcon-build.lock ../$(IN_ENV) colcon build --symlink-install --event-handlers console_cohesion- summary- >/dev/null
	@echo "colcon build: ros2_ws/install ready"

demo: setup
	$(IN_ENV) ros2_ws/install/snake_bringup/lib/snake_bringup/start demo $(DEMO_ARGS)

# Everything: linters, package tests, whole-stack tests, then the vcan set in a
# VM when this machine can run one (it says so clearly when it skips; under CI=true
# a vcan set that cannot run, a skipped test or pytest's exit 5, nothing collected,
# is a failure; outside CI a PYTEST_ARGS that selects nothing in one pass is not).
# The tests that keep no time with other processes run on both cores
# (pytest-xdist); the real_time ones (nodes, wall-clock rigs) and the VM's set
# then run one at a time on the otherwise idle machine.
test: setup
	@passed() { [ "$$1" -eq 0 ] || { [ "$$1" -eq 5 ] && [ "$${CI:-}" != true ]; }; }; \
	$(IN_ENV) python -m pytest -m "not real_time" -n 2 --dist worksteal $(PYTEST_ARGS); logic=$$?; \
	$(IN_ENV) python -m pytest -m real_time $(PYTEST_ARGS); real_time=$$?; \
	VCAN_OPTIONAL=$$([ "$${CI:-}" = true ] && echo 0 || echo 1) VCAN_SET=$(VCAN_SET) \
		$(IN_ENV) tests/vcan/run_vcan_tests.sh; vcan_status=$$?; \
	echo "make test: logic tests exit $$logic, real-time tests exit $$real_time, vcan set exit $$vcan_status"; \
	passed $$logic && passed $$real_time && passed $$vcan_status

test-fast: setup
	$(IN_ENV) python -m pytest -m "not slow" $(PYTEST_ARGS)

test-vcan: setup
	VCAN_OPTIONAL=$(VCAN_OPTIONAL) VCAN_SET=$(VCAN_SET) $(IN_ENV) tests/vcan/run_vcan_tests.sh

lint: setup
	$(IN_ENV) ruff check .

# Each benchmark prints ratios measured in one run (see README, Benchmarks).
bench: setup
	@for script in benchmarks/bench_*.py; do \
		echo "== $$script"; $(IN_ENV) python $$script || exit 1; done

# Regenerate snake_gait/snake_gait/config/gait_map.yaml (energy-optimal
# alpha, beta and speed per omega for each surface; ~12 min on 2 cores).
gait-map: setup
	$(IN_ENV) python -m snake_sim.study gait-map --periods 1

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log .pytest_cache
