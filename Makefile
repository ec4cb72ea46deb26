# throw_cell set-up, written once: every target that runs code depends on `setup`.
# Idempotent: stamps in .venv/.stamps make a second run take well under a second.

PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMPS := $(VENV)/.stamps
BUILD := build/throw_interfaces
INTERFACE_SOURCES := $(shell find throw_interfaces -type f)
PACKAGE_SOURCES := setup.py setup.cfg package.xml resource/throw_cell $(wildcard config/*.yaml config/*.xml) \
  $(wildcard launch/*.py) $(wildcard throw_sim/kernel.py throw_planner/*/kernel.py throw_planner/model/compiled.py)

.PHONY: setup dev demo test check lint bench clean

setup: $(STAMPS)/package

# The development tools, for the tests, lint and benchmarks; the demo needs none of them.
dev: $(STAMPS)/dev

$(STAMPS)/deps: requirements.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.txt
	mkdir -p $(STAMPS) && touch $@

$(STAMPS)/dev: $(STAMPS)/deps requirements-dev.txt
	$(BIN)/python -m pip install --quiet -r requirements-dev.txt
	touch $@

# The interface package builds with CMake against the venv, which is its ament prefix.
$(STAMPS)/interfaces: $(STAMPS)/deps $(INTERFACE_SOURCES)
	rm -rf $(BUILD) && mkdir -p $(BUILD)
	cd $(BUILD) && PATH=$(CURDIR)/$(BIN):$$PATH \
	  AMENT_PREFIX_PATH=$(CURDIR)/$(VENV) CMAKE_PREFIX_PATH=$(CURDIR)/$(VENV) \
	  cmake $(CURDIR)/throw_interfaces -DCMAKE_INSTALL_PREFIX=$(CURDIR)/$(VENV) \
	    -DPython3_EXECUTABLE=$(CURDIR)/$(BIN)/python -DBUILD_TESTING=OFF > cmake.log \
	  && $(MAKE) --no-print-directory -j2 > build.log && $(MAKE) --no-print-directory install > install.log \
	  || { tail -40 cmake.log build.log install.log 2>/dev/null; exit 1; }
	touch $@

$(STAMPS)/package: $(STAMPS)/interfaces $(PACKAGE_SOURCES)
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e . \
	  --config-settings editable_mode=compat
	$(BIN)/python tools/link_data_files.py $(VENV)
	$(BIN)/python setup.py --quiet compile_kernels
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
