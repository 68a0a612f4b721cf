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
RECIPE ?=
CKPT ?=
FLOW_CKPT ?=
POSE_CKPT ?=
DATA_ROOT ?= data/tartanair_v2_event
SIM_ROOT ?= outputs/data/sim
RESUME := $(if $(CKPT),--ckpt_path $(CKPT),)

.DEFAULT_GOAL := help
.PHONY: help install test test-all test-gpu lint format doctest bench demo clean clean-runs \
        check-recipes print-config wandb-sync simulate stats pretrain-eraft-small pretrain-eraft \
        pretrain-evflownet finetune-stage1 finetune-stage2 train-demo-checkpoint _demo-flow _demo-stage1 evaluate eval-flow-dsec eval-flow-mvsec \
        eval-vo-tartanair eval-vo-mvsec eval-vo-vector

help:  ## list targets
	@grep -E '^[a-zA-Z0-9_ -]+:.*?## ' $(MAKEFILE_LIST) | sed -E 's/:.*## /\t/' | expand -t 22

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	$(PIP) install --quiet torch==$(TORCH_VERSION)
	$(PIP) install --quiet -e ".[dev]"
	@touch $(STAMP)

install: $(STAMP)  ## create/reuse .venv: torch==$(TORCH_VERSION) first, then the package (editable, dev extras)

test: $(STAMP)  ## run the test suite (slow tests excluded)
	OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 $(VENV)/bin/pytest -m "not slow and not gpu" -n 2 -q $(ARGS)

test-all: $(STAMP)  ## run every test, slow ones included
	OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 $(VENV)/bin/pytest -n 2 -q $(ARGS)

test-gpu: $(STAMP)  ## the CUDA subset (on a machine with a GPU)
	$(VENV)/bin/pytest --device=cuda -m "not slow" -q $(ARGS)

doctest: $(STAMP)  ## run the docstring examples
	$(VENV)/bin/pytest --doctest-modules src/evo_toolkit -q

lint: $(STAMP)  ## ruff check
	$(VENV)/bin/ruff check src tests benchmarks

format: $(STAMP)  ## ruff format + autofix
	$(VENV)/bin/ruff format src tests benchmarks && $(VENV)/bin/ruff check --fix src tests benchmarks

bench: $(STAMP)  ## every benchmark (ours vs its reference, interleaved): one table in outputs/bench/bench.{md,json}; DEVICE=cuda for the GPU
	$(PY) benchmarks/run_all.py --device $(or $(DEVICE),cpu) --out outputs/bench $(ARGS)

demo: $(STAMP)  ## the main job on built-in synthetic data, results under outputs/demo/
	$(CLI) demo --output outputs/demo $(ARGS)

# ---------------------------------------------------------------- dataset engine
simulate: $(STAMP)  ## write a simulated event dataset: SIM_ROOT=..., ARGS="--num-sequences 8 --height 480 --width 640"
	$(CLI) simulate --output $(SIM_ROOT) $(ARGS)

stats: $(STAMP)  ## statistics + plots of a dataset: SIM_ROOT=...
	$(CLI) stats $(SIM_ROOT) $(ARGS)

# ---------------------------------------------------------------- training (CKPT=... resumes)
pretrain-eraft-small: $(STAMP)  ## pretrain eraft-small on built-in simulated data (CPU)
	$(CLI) fit --config recipes/flow/pretrain_eraft_small.yaml $(RESUME) $(ARGS)

pretrain-eraft: $(STAMP)  ## pretrain full E-RAFT on TartanAir-v2-style event data (GPU): DATA_ROOT=...
	$(CLI) fit --config recipes/flow/pretrain_eraft.yaml --data.init_args.train_root $(DATA_ROOT)/train \
	  --data.init_args.val_root $(DATA_ROOT)/val $(RESUME) $(ARGS)

pretrain-evflownet: $(STAMP)  ## pretrain EV-FlowNet on built-in simulated data
	$(CLI) fit --config recipes/flow/pretrain_evflownet.yaml $(RESUME) $(ARGS)

finetune-stage1: $(STAMP)  ## stage 1: pose head on ground-truth flow
	$(CLI) fit --config recipes/pose/stage1_gt_flow.yaml $(RESUME) $(ARGS)

finetune-stage2: $(STAMP)  ## stage 2: pose head on frozen flow network: FLOW_CKPT=... [POSE_CKPT=...]
	@test -n "$(FLOW_CKPT)" || { echo "set FLOW_CKPT=path/to/flow.ckpt (make pretrain-eraft-small writes one)"; exit 2; }
	$(CLI) fit --config recipes/pose/stage2_frozen_flow.yaml --model.init_args.flow_checkpoint $(FLOW_CKPT) \
	  $(if $(POSE_CKPT),--model.init_args.pose_checkpoint $(POSE_CKPT),) $(RESUME) $(ARGS)

DEMO_CKPT := src/evo_toolkit/assets/tartanevo_small.pt
train-demo-checkpoint: $(STAMP)  ## retrain the shipped checkpoint: (eraft-small | stage 1) -> stage 2 -> export (2-core CPU: ~1.7 h incl. data)
	@# flow pretraining and stage 1 are independent: one thread each, side by side
	$(MAKE) -j2 _demo-flow _demo-stage1
	$(CLI) fit --config recipes/pose/stage2_frozen_flow.yaml \
	  --model.init_args.flow_checkpoint runs/pretrain_eraft_small/checkpoints/best.ckpt \
	  --model.init_args.pose_checkpoint runs/stage1_gt_flow/checkpoints/best.ckpt $(ARGS)
	$(CLI) export runs/stage2_frozen_flow/checkpoints/best.ckpt --output $(DEMO_CKPT) --half \
	  --stage1 runs/stage1_gt_flow/checkpoints/best.ckpt

_demo-flow _demo-stage1: export OMP_NUM_THREADS = 1
_demo-flow: $(STAMP)
	$(CLI) fit --config recipes/flow/pretrain_eraft_small.yaml $(ARGS)
_demo-stage1: $(STAMP)
	$(CLI) fit --config recipes/pose/stage1_gt_flow.yaml $(ARGS)

# ---------------------------------------------------------------- evaluation
evaluate: $(STAMP)  ## run an evaluation recipe: RECIPE=recipes/eval/....yaml
	@test -n "$(RECIPE)" || { echo "set RECIPE=recipes/eval/<name>.yaml"; exit 2; }
	$(CLI) evaluate $(RECIPE) $(ARGS)

eval-flow-dsec: RECIPE=recipes/eval/flow_dsec.yaml
eval-flow-mvsec: RECIPE=recipes/eval/flow_mvsec.yaml
eval-vo-tartanair: RECIPE=recipes/eval/vo_tartanair.yaml
eval-vo-mvsec: RECIPE=recipes/eval/vo_mvsec.yaml
eval-vo-vector: RECIPE=recipes/eval/vo_vector.yaml
eval-flow-dsec eval-flow-mvsec eval-vo-tartanair eval-vo-mvsec eval-vo-vector: $(STAMP)  ## evaluation recipes (DATA_ROOT...)
	$(CLI) evaluate $(RECIPE) $(ARGS)

check-recipes: $(STAMP)  ## every recipe parses (LightningCLI --print_config)
	$(VENV)/bin/pytest tests/test_recipes.py -q

print-config: $(STAMP)  ## resolved config of a recipe: RECIPE=...
	$(CLI) fit --config $(RECIPE) --print_config

clean:  ## remove caches
	rm -rf .pytest_cache .ruff_cache .mypy_cache .hypothesis build dist src/*.egg-info

clean-runs:  ## remove runs/ and outputs/
	rm -rf runs outputs lightning_logs

wandb-sync: $(STAMP)  ## upload offline wandb runs
	$(VENV)/bin/wandb sync runs/*/wandb/offline-run-*
