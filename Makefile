# The Makefile only sets up the environment and calls the package's CLI.
PYTHON ?= python3
PROFILE ?= quick
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test compare bench stress fuzz setup engines browser clean

setup: $(STAMP) engines browser

# LIGGGHTS from Debian where apt-get works (instant when already installed)
engines:
	@sh baselines/liggghts/install.sh

# Debian's chromium and its driver, for the test that opens the report in a real browser
browser:
	@sh tests/install_browser.sh

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.lock
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps -e .
	touch $@

test: setup
	$(BIN)/dgem test

compare: setup
	$(BIN)/dgem compare --profile $(PROFILE)

bench: setup
	$(BIN)/dgem bench --profile full --page docs/results.md

stress: setup
	$(BIN)/dgem stress --profile full --page docs/results.md

fuzz: setup
	$(BIN)/dgem fuzz --examples 10000 --differential 1000 --tamper 2000

clean:
	rm -rf $(VENV) runs reports
