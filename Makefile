# Two commands: `make demo` and `make test`. Both create .venv on first use.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TORCH_VERSION ?= 2.13.0

.PHONY: demo test test-all lint bench clean

$(STAMP): pyproject.toml constraints.txt
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# pin torch first: an open-ended requirement would pull a multi-GB CUDA build on CPU machines
	$(BIN)/pip install -q -c constraints.txt "torch==$(TORCH_VERSION)"
	# every other package at the version the checked-in results were made with (constraints.txt)
	$(BIN)/pip install -q -c constraints.txt -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/activegrasp experiment --scale small --out demo/experiment --workers 2
	$(BIN)/activegrasp plan --model demo/experiment/active_s0/final.pt --object mug --scene-seed 0 --execute \
		--render demo/pictures/planned.png
	$(BIN)/activegrasp render --object can_00 --scene-seed 0 --grasps 3 --out demo/pictures
	@echo "report: demo/experiment/report.html (and report.md); pictures: demo/pictures"

# two pytest-xdist workers on the 2 cores; the tests of the shared tiny experiment stay on one of them
test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup

test-all: $(STAMP)
	$(BIN)/python -m pytest -q -m '' -n 2 --dist loadgroup

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks

bench: $(STAMP)
	# every benchmark, then the README's table from their JSON (about 15 minutes on 2 cores)
	$(BIN)/python benchmarks/bench_sim.py --out benchmarks/results/bench_sim.json
	$(BIN)/python benchmarks/bench_train.py --out benchmarks/results/bench_train.json
	$(BIN)/python benchmarks/bench_plan.py --out benchmarks/results/bench_plan.json
	$(BIN)/python benchmarks/bench_active.py --out benchmarks/results/bench_active.json
	$(BIN)/python benchmarks/bench_backends.py --out benchmarks/results/bench_backends.json
	$(BIN)/python benchmarks/label_trust.py --out benchmarks/results/label_trust.json
	$(BIN)/python benchmarks/readme_table.py

clean:
	rm -rf $(VENV) demo .pytest_cache
