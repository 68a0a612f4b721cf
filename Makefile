# evo_toolkit — make targets.  `make help` lists them.
SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
CLI := $(VENV)/bin/evo-toolkit
STAMP := $(VENV)/.installed
TORCH_VERSION ?= 2.13.0
ARGS ?=
TRAINER ?= recipes/base/trainer_gpu.yaml
RECIPE ?=
CKPT ?=
FLOW_CKPT ?=

.DEFAULT_GOAL := help
.PHONY: help install test test-all test-gpu lint format doctest bench demo clean clean-runs \
        check-recipes print-config wandb-sync

help:  ## list targets
	@grep -E '^[a-zA-Z0-9_-]+:.*?## ' $(MAKEFILE_LIST) | sed -E 's/:.*## /\t/' | expand -t 22

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	$(PIP) install --quiet torch==$(TORCH_VERSION)
	$(PIP) install --quiet -e ".[dev]"
	@touch $(STAMP)

install: $(STAMP)  ## create/reuse .venv: torch==$(TORCH_VERSION) first, then the package (editable, dev extras)

test: $(STAMP)  ## run the test suite (slow tests excluded)
	$(VENV)/bin/pytest -m "not slow and not gpu" -n 2 -q $(ARGS)

test-all: $(STAMP)  ## run every test, slow ones included
	$(VENV)/bin/pytest -n 2 -q $(ARGS)

test-gpu: $(STAMP)  ## the CUDA subset (on a machine with a GPU)
	$(VENV)/bin/pytest --device=cuda -m "not slow" -q $(ARGS)

doctest: $(STAMP)  ## run the docstring examples
	$(VENV)/bin/pytest --doctest-modules src/evo_toolkit -q

lint: $(STAMP)  ## ruff check
	$(VENV)/bin/ruff check src tests benchmarks

format: $(STAMP)  ## ruff format + autofix
	$(VENV)/bin/ruff format src tests benchmarks && $(VENV)/bin/ruff check --fix src tests benchmarks

bench: $(STAMP)  ## run the throughput benchmarks (ours vs a straightforward reference)
	$(PY) benchmarks/bench_representations.py
	$(PY) benchmarks/bench_simulation.py
	$(PY) benchmarks/bench_flow.py

demo: $(STAMP)  ## the main job on built-in synthetic data, results under outputs/demo/
	$(CLI) demo --output outputs/demo $(ARGS)

clean:  ## remove caches
	rm -rf .pytest_cache .ruff_cache .mypy_cache .hypothesis build dist src/*.egg-info

clean-runs:  ## remove runs/ and outputs/
	rm -rf runs outputs lightning_logs

wandb-sync: $(STAMP)  ## upload offline wandb runs
	$(VENV)/bin/wandb sync runs/wandb/offline-run-*
