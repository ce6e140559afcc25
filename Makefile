# sb3-penguin developer targets. Every target creates or reuses .venv by itself.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
LOCK := requirements/lock.txt
# uv reads no pip config: hand it the local wheel folders pip uses (torch's CPU build lives there).
FIND_LINKS ?= $(shell $(PYTHON) -m pip config get global.find-links 2>/dev/null)
UV_COMPILE = $(VENV)/bin/uv pip compile setup.cfg --extra dev --extra plots --extra docs --extra zoo --python-version 3.11 \
	--constraint requirements/constraints.txt $(foreach dir,$(FIND_LINKS),--find-links $(dir)) --quiet --upgrade
# Two torch processes on two cores that each take every core slow each other ~7x.
export OMP_NUM_THREADS ?= 1

ENV ?= SpreadBias-v0
# POLICY: penguin, e2gn2, egnn, gnn, mlp, or the ablations blend and rpp (zoo_configs/<POLICY>.yml).
POLICY ?= penguin
# 100k agent-steps of PEnGUiN on SpreadBias-v0 take a few minutes on 2 cores.
STEPS ?= 100000
SEED ?= 0
# ALGO: ppo (SB3's PPO) or rllib_ppo (RLlib's PPO loss, the paper's: sb3_penguin.ppo.RLlibPPO).
ALGO ?= ppo
# HYPERPARAMS: rl-zoo's --hyperparams, entries that replace the YAML's, e.g.
# HYPERPARAMS='policy_kwargs:"dict(action_bound=3.0, value_position_bound=3.0)"'
HYPERPARAMS ?=
N_ENVS ?=
RUN ?=
LOG_DIR ?= logs
THREADS ?= 2
PYTEST_ARGS ?=
# make reproduce: PRESET=quick (74 runs, ~40 min on 2 workers), medium (289 runs, ~10 h on 2
# workers), large (the stable 500k grid, sized to 20 h on 2 workers by `make planning`) or paper
# (10 seeds, a cluster's worth); each worker trains one run at a time with one
# torch thread. Each call trains into a new $(REPRODUCE_ROOT)/<preset>-<YYYYmmdd-HHMMSS> (default
# logs/reproduce/); RESUME=DIR resumes one, OUT=DIR names the folder, DRY_RUN=1 only prints the
# plan, EXECUTOR=ray runs each run as a Ray task (RAY_ADDRESS=auto or ray://head:10001 joins a
# cluster, else a one-node Ray here), REPRODUCE_ARGS takes any other flag. BACKEND= is a deprecated
# spelling of EXECUTOR=, kept for the command lines and scripts that use it.
PRESET ?= quick
WORKERS ?= 2
DRY_RUN ?=
RESUME ?=
OUT ?=
BACKEND ?=
EXECUTOR ?= $(or $(BACKEND),local)
ifneq ($(BACKEND),)
$(warning BACKEND is deprecated; use EXECUTOR)
endif
RAY_ADDRESS ?=
REPRODUCE_ROOT ?=
REPRODUCE_ARGS ?=
REPRODUCE_OPTIONS = $(if $(filter-out 0,$(DRY_RUN)),--dry-run) $(if $(RESUME),--resume $(RESUME)) \
	$(if $(OUT),--out $(OUT)) $(if $(REPRODUCE_ROOT),--root $(REPRODUCE_ROOT)) --executor $(EXECUTOR) \
	$(if $(RAY_ADDRESS),--ray-address $(RAY_ADDRESS))
REPRODUCE_MAKE_VARS = $(if $(DRY_RUN),DRY_RUN=$(DRY_RUN)) $(if $(RESUME),RESUME=$(RESUME)) $(if $(OUT),OUT=$(OUT)) \
	$(if $(filter-out local,$(EXECUTOR)),EXECUTOR=$(EXECUTOR)) $(if $(RAY_ADDRESS),RAY_ADDRESS=$(RAY_ADDRESS)) \
	$(if $(REPRODUCE_ROOT),REPRODUCE_ROOT=$(REPRODUCE_ROOT)) $(if $(REPRODUCE_ARGS),REPRODUCE_ARGS='$(REPRODUCE_ARGS)')

.PHONY: help venv lock test test-fast test-oldest test-latest lint format zoo-configs train enjoy bench reproduce planning docs clean

help:
	@echo "make test | test-fast | test-oldest | test-latest | lock | lint | format | zoo-configs | docs"
	@echo "make train ENV=SpreadBias-v0 POLICY=penguin [ALGO=ppo] [STEPS=] [SEED=] [N_ENVS=] | enjoy | bench | reproduce PRESET=quick|medium|large|paper [WORKERS=2] [EXECUTOR=local|ray] | planning PRESET=large"
	@echo "Variables:"
	@echo "  ENV=SpreadBias-v0      Gymnasium ID to train/enjoy (penguin_envs.ENV_IDS)"
	@echo "  POLICY=penguin         penguin|e2gn2|egnn|gnn|mlp|blend|rpp (blend, rpp: the ablations)"
	@echo "  ALGO=ppo               train: ppo (SB3's PPO) or rllib_ppo (RLlib's PPO loss, the paper's)"
	@echo "  HYPERPARAMS=           train: KEY:VALUE entries over the YAML, as rl-zoo's --hyperparams"
	@echo "  STEPS=100000           agent-steps budget, rounded up to whole PPO rollouts"
	@echo "  SEED=0                 seed of the run"
	@echo "  N_ENVS=                env copies (default: the YAML's n_envs)"
	@echo "  THREADS=2              torch threads of train (bench runs at 1 and at 2)"
	@echo "  LOG_DIR=logs           where train writes runs and enjoy finds them"
	@echo "  RUN=                   run folder for enjoy (default: the latest run)"
	@echo "  PRESET=quick           reproduce grid: quick, medium, large or paper"
	@echo "  WORKERS=2              reproduce: runs trained at once"
	@echo "  EXECUTOR=local         reproduce: local (process pool) or ray (RAY_ADDRESS= joins a cluster)"
	@echo "  BACKEND=               deprecated; use EXECUTOR"
	@echo "  REPRODUCE_ARGS=        extra arguments of sb3_penguin.experiments.reproduce"

# The exact versions the tests pass with: a fresh clone installs the lock, then the project itself.
$(VENV)/.installed: $(LOCK)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -r $(LOCK)
	$(PY) -m pip install -q --no-deps -e .
	touch $@

venv: $(VENV)/.installed

# Re-resolve the lock from setup.cfg's ranges (newest versions that resolve), for Linux x86_64,
# Python 3.11, torch as in requirements/constraints.txt. `+cpu` is dropped from torch's version
# so that `torch==X` picks the CPU build where one is offered and the standard wheel elsewhere.
lock: venv
	$(UV_COMPILE) --custom-compile-command "make lock" -o $(LOCK)
	sed -i 's/^torch==\(.*\)+cpu$$/torch==\1/' $(LOCK)

test: venv
	$(PY) -m pytest -q $(PYTEST_ARGS)

# Everything but the tests marked `expensive` (rl-zoo, Ray, grids, subprocesses), on two workers.
test-fast: venv
	$(PY) -m pytest -q -m "not expensive" -n 2 $(PYTEST_ARGS)

# The whole suite in a separate virtualenv at one end of setup.cfg's ranges: test-oldest installs
# the lowest version of every direct dependency, test-latest the newest. The versions used are
# kept in requirements/<end>.txt (README: "Installs and supported versions").
test-oldest: RESOLUTION = lowest-direct
test-latest: RESOLUTION = highest
test-oldest test-latest: venv
	rm -rf .venv-$(@:test-%=%)
	$(PYTHON) -m venv .venv-$(@:test-%=%)
	$(UV_COMPILE) --resolution $(RESOLUTION) --custom-compile-command "make $@" -o requirements/$(@:test-%=%).txt
	.venv-$(@:test-%=%)/bin/pip install -q -r requirements/$(@:test-%=%).txt
	.venv-$(@:test-%=%)/bin/pip install -q --no-deps -e .
	.venv-$(@:test-%=%)/bin/python -m pytest -q -p no:cacheprovider $(PYTEST_ARGS)

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

format: venv
	$(VENV)/bin/ruff check --fix .
	$(VENV)/bin/ruff format .

# Write zoo_configs/*.yml from their one source, sb3_penguin/experiments/zoo_yaml.py.
zoo-configs: venv
	$(PY) -m sb3_penguin.experiments.zoo_yaml

train: venv
	$(PY) -m sb3_penguin.experiments.train --env $(ENV) --policy $(POLICY) --algo $(ALGO) --seed $(SEED) --threads $(THREADS) --log-dir $(LOG_DIR) \
		$(if $(STEPS),--steps $(STEPS)) $(if $(N_ENVS),--n-envs $(N_ENVS)) $(if $(HYPERPARAMS),--hyperparams $(HYPERPARAMS))

enjoy: venv
	$(PY) -m sb3_penguin.experiments.enjoy --env $(ENV) --policy $(POLICY) --log-dir $(LOG_DIR) $(if $(RUN),--run $(RUN))

# Both thread counts in one run: the grid trains at 1 thread per worker, a single run at 2.
bench: venv
	$(PY) -m sb3_penguin.experiments.bench --threads 1 --output bench/results-1thread.json
	$(PY) -m sb3_penguin.experiments.bench --threads 2 --output bench/results.json

reproduce: venv
	REPRODUCE_COMMAND="$(strip make reproduce PRESET=$(PRESET) WORKERS=$(WORKERS) $(REPRODUCE_MAKE_VARS))" \
		$(PY) -m sb3_penguin.experiments.reproduce --preset $(PRESET) --workers $(WORKERS) --threads 1 \
		$(strip $(REPRODUCE_OPTIONS) $(REPRODUCE_ARGS))

# The planning speeds of a preset that is sized by them (large), measured here through the grid
# runner with WORKERS runs at a time; run it with nothing else on the machine, then commit the file.
planning: venv
	$(PY) -m sb3_penguin.experiments.reproduce.planning --preset $(PRESET) --workers $(WORKERS)

# The Sphinx site (docs/), warnings as errors; open docs/_build/html/index.html.
docs: venv
	$(VENV)/bin/sphinx-build -W --keep-going -b html docs docs/_build/html

clean:
	rm -rf $(VENV) .venv-oldest .venv-latest .pytest_cache .ruff_cache .mypy_cache *.egg-info
