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

# The whole suite (what .ci/run calls), in TEST_WORKERS processes (pytest-xdist), a test file to
# a worker at a time: a file's tests share its fixtures and its DDS domains (tests/dds_domains.py),
# and tests/machine_locks.py keeps the PostgreSQL fault tests apart from the other users of the
# server. Much of the suite waits on the wall clock (real-time runs, browsers, subprocess
# servers), so two workers on two cores halve it. TEST_WORKERS=0: one process, as pytest runs.
TEST_WORKERS ?= 2
XDIST = $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadfile)
test: install
	$(BIN)/python -m pytest -q $(XDIST)

# The inner loop: no browser, no Ray, nothing paced to the wall clock, no test of several seconds
# (the markers are registered in pyproject.toml; tests/tiers.py checks that they are carried).
FAST := not browser and not ray and not realtime and not slow
test-fast: install
	$(BIN)/python -m pytest -q $(XDIST) -m "$(FAST)"

bench: install
	$(BIN)/rollrace bench all

clean:
	rm -rf $(VENV) build *.egg-info
