# hexapod_ros: every job is one target; each runs `setup` first (idempotent, seconds when nothing changed).
VENV ?= .venv
PY := $(VENV)/bin/python
# Isolate DDS traffic of anything started from make (tests pick their own domain per session).
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export AMENT_PREFIX_PATH := $(abspath $(VENV))
export RMW_IMPLEMENTATION ?= rmw_fastrtps_cpp
export MPLBACKEND ?= Agg
# pytest on two workers (pytest-xdist, the groups and the machine lock of test/conftest.py); TEST_WORKERS=0 runs
# the suite in one process
TEST_WORKERS ?= 2
XDIST := $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadgroup --no-loadscope-reorder)

.PHONY: setup demo test test-fast lint bench clean

setup:
	@HEXAPOD_VENV=$(abspath $(VENV)) bash tools/bootstrap.sh

demo: setup
	$(VENV)/bin/hexapod demo

test: setup
	$(PY) -m ruff check hexapod_ros test benchmarks tools
	$(PY) -m mypy hexapod_ros
	$(PY) -m pytest -q --durations=25 $(XDIST) test

# the core alone (mathematics, files, bags, CLI without the cell): about a minute and a half
test-fast: setup
	$(PY) -m ruff check hexapod_ros test benchmarks tools
	$(PY) -m mypy hexapod_ros
	$(PY) -m pytest -q $(XDIST) -m "not node" test

lint: setup
	$(PY) -m ruff check hexapod_ros test benchmarks tools
	$(PY) -m mypy hexapod_ros

bench: setup
	@$(PY) benchmarks/run_all.py

clean:
	rm -rf $(VENV) build install log .pytest_cache .mypy_cache .ruff_cache
