# sclerp_mpc_ros — set-up, demo, tests and benchmarks in a local venv.
#
# DDS stays on this machine unless the caller says otherwise: `?=` lets a user who runs the
# nodes on several machines set ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET themselves.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export RMW_IMPLEMENTATION ?= rmw_fastrtps_cpp

SHELL := /bin/bash
.SHELLFLAGS := -eo pipefail -c
PYTHON ?= python3.11
# pip's find-links mirror warns once per package; keep the log readable.
PIP_FILTER := { grep -v 'is ignored: it is neither a file nor a directory' || true; }
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
EXES := keypoint_planner mpc kinematic_controller fake_panda sclerp-mpc

.PHONY: setup demo simulate test bench soak clean

setup: $(STAMP)

$(STAMP): requirements/requirements.txt requirements/constraints.txt setup.py setup.cfg package.xml Makefile
	test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --quiet --disable-pip-version-check -r requirements/requirements.txt -c requirements/constraints.txt 2>&1 | $(PIP_FILTER)
	$(VPY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation --use-pep517 -e . 2>&1 | $(PIP_FILTER)
	# --use-pep517: the venv's bundled pip (23.x) would otherwise fall back to `setup.py
	# develop`, which honours setup.cfg's colcon script_dir and leaves .venv/bin empty.
	for exe in $(EXES); do test -x $(VENV)/bin/$$exe || { echo "$(VENV)/bin/$$exe was not installed" >&2; exit 1; }; done
	mkdir -p $(VENV)/lib/sclerp_mpc_ros
	# An ament-like prefix in the venv: lib/<pkg>/<exe> and share/<pkg> as colcon lays them out.
	for exe in $(EXES); do ln -sf ../../bin/$$exe $(VENV)/lib/sclerp_mpc_ros/$$exe; done
	mkdir -p $(VENV)/share/sclerp_mpc_ros $(VENV)/share/ament_index/resource_index/packages
	for folder in config launch rviz; do ln -sfn $(CURDIR)/$$folder $(VENV)/share/sclerp_mpc_ros/$$folder; done
	ln -sf $(CURDIR)/package.xml $(VENV)/share/sclerp_mpc_ros/package.xml
	touch $(VENV)/share/ament_index/resource_index/packages/sclerp_mpc_ros
	touch $(STAMP)

demo: setup
	$(VENV)/bin/sclerp-mpc demo config/keypoints_default.yaml --out out/demo

simulate: setup
	$(VENV)/bin/sclerp-mpc simulate config/keypoints_default.yaml --out out/simulate

test: setup
	$(VPY) -m pytest -q test

bench: setup
	$(VPY) bench/run_benchmarks.py --out docs/benchmarks.md

# 10 minutes of requests every 2 s and bursts of 50 over DDS (a ROS_DOMAIN_ID of its own).
soak: setup
	$(VPY) bench/bench_soak.py --duration 600 --out docs/soak.md

clean:
	rm -rf $(VENV) out build *.egg-info .pytest_cache
