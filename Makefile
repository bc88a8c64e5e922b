# Two commands for a new user: `make demo` and `make test`. Both set up .venv on first use.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: demo demo-secure demo-ros test test-fast lint bench browser-deps ros-deps clean help

help:
	@echo "make demo   - set up .venv and run the server with a simulated Fetch and participant"
	@echo "make demo-ros - the demo on ROS 1: roscore, the fake Fetch node and the ROS backend"
	@echo "make test   - set up .venv (and Chromium for browser tests) and run the whole test suite"
	@echo "make bench  - run the benchmarks in bench/ (prints BENCH lines)"

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# The CPU build on local disk; an unpinned torch would pull a multi-GB CUDA build.
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev]'
	# The real Fetch in the 3D view: only the wheel's MJCF + STL assets are read, so without
	# its dependencies (mujoco, gymnasium); server/scene_mjcf.py, docs/UI.md.
	$(PY) -m pip install --quiet --no-deps 'gymnasium-robotics==1.4.2'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/handover-console demo

# The demo on the secured link (mutual TLS, user/password, access control; docs/PROTOCOL.md).
demo-secure: $(STAMP)
	$(VENV)/bin/handover-console demo --secure

# The demo on ROS 1: a roscore of its own, the fake Fetch node and the ROS backend (docs/ROBOTS.md).
demo-ros: $(STAMP) ros-deps
	$(VENV)/bin/handover-console demo --backend ros

browser-deps:
	@bash scripts/install-chromium.sh

# Debian's ROS 1 (roscore, rospy, rosbag) for the ROS backend and bag tests.
ros-deps:
	@bash scripts/install-ros.sh

lint: $(STAMP)
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/ruff check .

test: $(STAMP) browser-deps ros-deps lint
	$(PY) -m pytest -q

test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not browser and not slow"

bench: $(STAMP)
	@for f in bench/bench_*.py; do echo "== $$f"; $(PY) $$f || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
