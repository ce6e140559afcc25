# sb3-penguin developer targets. Every target creates or reuses .venv by itself.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# torch is pinned here, not in setup.cfg, so that `pip install -e .` keeps whatever torch a
# user already has; 2.13.0 is a CPU build on the project machines and a normal wheel elsewhere.
TORCH_SPEC ?= torch==2.13.0
# Two torch processes on two cores that each take every core slow each other ~7x.
export OMP_NUM_THREADS ?= 1

ENV ?= SpreadBias-v0
POLICY ?= penguin
# 100k agent-steps of PEnGUiN on SpreadBias-v0 take a few minutes on 2 cores.
STEPS ?= 100000
SEED ?= 0
N_ENVS ?=
RUN ?=
LOG_DIR ?= logs
THREADS ?= 2
PYTEST_ARGS ?=
# make reproduce: PRESET=quick (74 runs, ~40 min on 2 workers) or paper (10 seeds, a cluster's
# worth); each worker trains one run at a time with one torch thread.
PRESET ?= quick
WORKERS ?= 2
REPRODUCE_ARGS ?=

.PHONY: help venv test lint format train enjoy bench reproduce clean

help:
	@echo "make test | lint | format | train ENV=SpreadBias-v0 POLICY=penguin [STEPS=] [SEED=] [N_ENVS=] | enjoy | bench | reproduce PRESET=quick|paper [WORKERS=2]"

$(VENV)/.installed: setup.cfg pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q "$(TORCH_SPEC)"
	$(PY) -m pip install -q -e ".[dev,plots]"
	touch $@

venv: $(VENV)/.installed

test: venv
	$(PY) -m pytest -q $(PYTEST_ARGS)

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: venv
	$(VENV)/bin/ruff check --fix .
	$(VENV)/bin/ruff format .

train: venv
	$(PY) -m sb3_penguin.train --env $(ENV) --policy $(POLICY) --seed $(SEED) --threads $(THREADS) --log-dir $(LOG_DIR) \
		$(if $(STEPS),--steps $(STEPS)) $(if $(N_ENVS),--n-envs $(N_ENVS))

enjoy: venv
	$(PY) -m sb3_penguin.enjoy --env $(ENV) --policy $(POLICY) --log-dir $(LOG_DIR) $(if $(RUN),--run $(RUN))

bench: venv
	$(PY) -m sb3_penguin.bench --threads $(THREADS) --output bench/results.json

reproduce: venv
	REPRODUCE_COMMAND="make reproduce PRESET=$(PRESET) WORKERS=$(WORKERS) $(REPRODUCE_ARGS)" \
		$(PY) -m sb3_penguin.reproduce --preset $(PRESET) --workers $(WORKERS) --threads 1 $(REPRODUCE_ARGS)

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache *.egg-info
