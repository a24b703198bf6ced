# Two commands: `make demo` and `make test`. Both create .venv on first use.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TORCH_VERSION ?= 2.13.0
export MUJOCO_GL ?= osmesa

.PHONY: demo test test-all lint bench clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# pin torch first: an open-ended requirement would pull a multi-GB CUDA build on CPU machines
	$(BIN)/pip install -q "torch==$(TORCH_VERSION)"
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/activegrasp collect --objects train --scenes-per-object 1 --grasps-per-scene 3 \
		--planner heuristic --out demo/geo.h5 --seed 0 --workers 2
	$(BIN)/activegrasp info demo/geo.h5
	$(BIN)/activegrasp render --object sugar_box --scene-seed 0 --grasps 2 --out demo/pictures

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-all: $(STAMP)
	$(BIN)/python -m pytest -q -m ''

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_sim.py --out benchmarks/results/bench_sim.json

clean:
	rm -rf $(VENV) demo .pytest_cache
