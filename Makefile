# The Makefile only sets up the environment and calls the package's CLI.
PYTHON ?= python3
PROFILE ?= quick
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test compare setup clean

setup: $(STAMP)

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.lock
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps -e .
	touch $@

test: $(STAMP)
	$(BIN)/dgem test

compare: $(STAMP)
	$(BIN)/dgem compare --profile $(PROFILE)

clean:
	rm -rf $(VENV) runs reports
