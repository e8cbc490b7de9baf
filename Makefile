# Quick start: `make demo` (odometry on the bundled KITTI clip) and `make test` (the suite).
# Both create .venv and install everything on first use; later runs skip what is done.
# Afterwards `source .venv/bin/activate` puts gpinet-register, gpinet-eval, gpinet-train and
# gpinet-make-data on PATH (an editable install of this checkout into .venv).
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
STAMP_DEPS := $(VENV)/.deps-installed
STAMP_EDITABLE := $(VENV)/.editable-installed
STAMP_BUILD := install/.colcon-built
SOURCES := $(shell find gpinet_ros config launch weights -type f 2>/dev/null) setup.py setup.cfg package.xml
# Each run gets its own DDS domain and never leaves the machine.
ROS_ENV := export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; \
	export ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-$$(( $$$$ % 200 + 10 ))}; \
	source $(VENV)/bin/activate; export AMENT_PREFIX_PATH=$$VIRTUAL_ENV; \
	source install/setup.bash; export PATH=$$PWD/install/gpinet_ros/lib/gpinet_ros:$$PATH
PYTEST_ARGS ?=

.PHONY: demo test build deps bench eval clean

demo: $(STAMP_BUILD)
	@$(ROS_ENV); gpinet-demo

test: $(STAMP_BUILD)
	@$(ROS_ENV); python -m pytest -q $(PYTEST_ARGS)

bench: $(STAMP_BUILD)
	@$(ROS_ENV); python -m benchmarks.bench_pipeline && python -m benchmarks.bench_model \
		&& python -m benchmarks.bench_odometry

eval: $(STAMP_BUILD)
	@$(ROS_ENV); gpinet-eval --pairs data/pairs.json --num-correspondences 250,500,1000,2500,5000 \
		--json results/eval.json --plot results/rr_vs_correspondences.png

build: $(STAMP_BUILD)
deps: $(STAMP_EDITABLE)

$(STAMP_DEPS): requirements.txt requirements-dev.txt requirements-build.txt
	@dpkg -s libusb-1.0-0 >/dev/null 2>&1 || apt-get install -y libusb-1.0-0 \
		|| (apt-get update && apt-get install -y libusb-1.0-0)
	@test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip wheel
	$(VENV)/bin/pip install -q -r requirements.txt -r requirements-dev.txt
	# colcon needs setuptools<80, which torch's install has just bumped: pin it after.
	$(VENV)/bin/pip install -q -r requirements-build.txt
	@touch $@

# The commands in .venv/bin, importing this checkout (dependencies are pinned above, hence
# --no-deps). Tests and the node still run the colcon install/, which comes first on the path.
$(STAMP_EDITABLE): $(STAMP_DEPS) setup.py
	$(VENV)/bin/pip install -q --no-deps --no-build-isolation -e . 2>&1 \
		| grep -v 'BuildBackendWarning\|^ *[!*]\|^ *$$\|Please be careful\|name as your\|with strategy' || true
	@test -x $(VENV)/bin/gpinet-register
	@touch $@

$(STAMP_BUILD): $(STAMP_EDITABLE) $(SOURCES)
	@source $(VENV)/bin/activate && export AMENT_PREFIX_PATH=$$VIRTUAL_ENV && \
		colcon build --packages-select gpinet_ros > log-colcon.txt 2>&1 \
		|| (echo 'colcon build failed; rerun: colcon build --packages-select gpinet_ros' && exit 1)
	@touch $@

clean:
	rm -rf build install log
