# throw_cell set-up, written once: every target that runs code depends on `setup`.
# Idempotent: stamps in .venv/.stamps make a second run take well under a second.

PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMPS := $(VENV)/.stamps
BUILD := build/throw_interfaces
INTERFACE_SOURCES := $(shell find throw_interfaces -type f)
KERNEL_SOURCES := $(wildcard throw_sim/kernel.py throw_planner/*/kernel.py throw_planner/model/compiled.py)
PACKAGE_SOURCES := setup.py setup.cfg package.xml resource/throw_cell $(wildcard config/*.yaml config/*.xml) \
  $(wildcard launch/*.py)
PIP := $(BIN)/python -m pip install --quiet --no-compile

.PHONY: setup dev demo test check lint bench clean

# Three jobs at once: the kernels compile while the wheels install and the interfaces build.
setup:
	@$(MAKE) --no-print-directory --jobs=3 --output-sync=target $(STAMPS)/package

# The development tools, for the tests, lint and benchmarks; the demo needs none of them.
dev: $(STAMPS)/dev

$(STAMPS)/venv:
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	mkdir -p $(STAMPS) && touch $@

# What compiling the kernels needs, first (setup.py needs setuptools); the same pins as
# requirements.txt, so that its install leaves them alone while the kernels compile.
$(STAMPS)/numba: $(STAMPS)/venv requirements.txt
	$(PIP) $$(grep -oE '^(numpy|numba|setuptools)==[^ ]+' requirements.txt)
	touch $@

$(STAMPS)/deps: $(STAMPS)/numba requirements.txt
	$(PIP) -r requirements.txt
	touch $@

$(STAMPS)/dev: $(STAMPS)/deps requirements-dev.txt
	$(PIP) -r requirements-dev.txt
	touch $@

# The numba kernels, compiled into the source tree's caches (the editable install's).
$(STAMPS)/kernels: $(STAMPS)/numba $(KERNEL_SOURCES)
	$(BIN)/python setup.py --quiet compile_kernels
	touch $@

# The interface package builds with CMake against the venv, which is its ament prefix;
# Python only: rclpy uses its C type supports (a colcon build generates every one).
$(STAMPS)/interfaces: $(STAMPS)/deps $(INTERFACE_SOURCES)
	rm -rf $(BUILD) && mkdir -p $(BUILD)
	cd $(BUILD) && PATH=$(CURDIR)/$(BIN):$$PATH \
	  AMENT_PREFIX_PATH=$(CURDIR)/$(VENV) CMAKE_PREFIX_PATH=$(CURDIR)/$(VENV) \
	  cmake $(CURDIR)/throw_interfaces -DCMAKE_INSTALL_PREFIX=$(CURDIR)/$(VENV) \
	    -DPython3_EXECUTABLE=$(CURDIR)/$(BIN)/python -DBUILD_TESTING=OFF \
	    -DTHROW_INTERFACES_PYTHON_ONLY=ON > cmake.log \
	  && $(MAKE) --no-print-directory -j2 > build.log && $(MAKE) --no-print-directory install > install.log \
	  || { tail -40 cmake.log build.log install.log 2>/dev/null; exit 1; }
	touch $@

$(STAMPS)/package: $(STAMPS)/interfaces $(STAMPS)/kernels $(PACKAGE_SOURCES)
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e . \
	  --config-settings editable_mode=compat
	$(BIN)/python tools/link_data_files.py $(VENV)
	touch $@

# The main job: the paper's experiment through the cell, into results/<time>/.
demo: setup
	$(BIN)/throw-cell demo $(DEMO_ARGS)

# The whole suite (CI's command): lint, then every test, DDS ones included.
test: setup lint
	$(BIN)/python -m pytest

# The quick tier for a change to the core: lint and the tests that need no DDS.
check: setup lint
	$(BIN)/python -m pytest -q -m "not dds and not slow"

lint: setup dev
	$(BIN)/ruff check .
	$(BIN)/lint-imports --no-cache

bench: setup dev
	$(BIN)/python bench/run.py
	@echo
	$(BIN)/python bench/ros_suite.py
	@echo
	$(BIN)/python bench/multi_host.py

clean:
	rm -rf $(VENV) build
