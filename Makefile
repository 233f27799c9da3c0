# Two commands do all set-up: `make report` and `make test` (see README).
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
PRESET  ?= demo
JOBS    ?= 2
# rules call `hexpipe ...`: the venv's bin must be on PATH for snakemake and every job it starts
export PATH := $(abspath $(BIN)):$(PATH)

.PHONY: venv report test lint bench clean-venv

$(STAMP): environment.lock pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -r environment.lock
	$(BIN)/pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

venv: $(STAMP)

report: $(STAMP)
	snakemake -j$(JOBS) --rerun-incomplete --config preset=$(PRESET) -- report

test: $(STAMP)
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

lint: $(STAMP)
	$(BIN)/ruff check hexpipe tests benchmarks

bench: $(STAMP)
	$(BIN)/python benchmarks/env_speed.py
	$(BIN)/python benchmarks/train_speed.py

clean-venv:
	rm -rf $(VENV)
