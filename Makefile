# rollrace: `make run` and `make test` are the whole set-up (see README).
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install run test test-fast bench clean

install: $(STAMP)

# Re-installs only when the project's metadata changes; the project itself is editable.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $(STAMP)

run: install
	$(BIN)/rollrace serve

# The whole suite (what .ci/run calls). TEST_WORKERS=2 runs it in two pytest-xdist processes, a
# test file to a worker at a time (a file's tests share its fixtures and its DDS domains,
# tests/dds_domains.py; tests/machine_locks.py keeps the PostgreSQL fault tests apart from the
# server's other users and runs one real-time test at a time): 14.6 min instead of 23 idle here.
# One process is the default: on two cores the real-time on-board chain beside the other
# worker's CPU-bound tests still failed 2 runs in 3 (a rollover, plan gaps p99 150 ms).
TEST_WORKERS ?= 0
FAST_WORKERS ?= 2
xdist = $(if $(filter 0,$(1)),,-n $(1) --dist loadfile)
test: install
	$(BIN)/python -m pytest -q $(call xdist,$(TEST_WORKERS))

# The inner loop: no browser, no Ray, nothing paced to the wall clock, no test of several seconds
# (the markers are registered in pyproject.toml; tests/tiers.py checks that they are carried).
FAST := not browser and not ray and not realtime and not slow
test-fast: install
	$(BIN)/python -m pytest -q $(call xdist,$(FAST_WORKERS)) -m "$(FAST)"

bench: install
	$(BIN)/rollrace bench all

clean:
	rm -rf $(VENV) build *.egg-info
