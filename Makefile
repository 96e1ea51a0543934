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

# The whole suite (what .ci/run calls).
test: install
	$(BIN)/python -m pytest -q

# The inner loop: no browser, no Ray, nothing paced to the wall clock, no test of several seconds
# (the markers are registered in pyproject.toml; tests/tiers.py checks that they are carried).
FAST := not browser and not ray and not realtime and not slow
test-fast: install
	$(BIN)/python -m pytest -q -m "$(FAST)"

bench: install
	$(BIN)/rollrace bench all

clean:
	rm -rf $(VENV) build *.egg-info
