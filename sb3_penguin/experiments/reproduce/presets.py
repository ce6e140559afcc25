"""Named experiment grids (presets), the runs they expand to, and their compute budgets.

A *run* is one call of :func:`sb3_penguin.experiments.train.train`: an env configuration (the *condition*),
a model, a seed and a budget in agent-steps. A :class:`Preset` is a cross product of envs,
models and seeds plus two optional extras of the paper: the hand-designed alpha and an
asymmetry sweep. Budgets are documented on each preset and in README.md (Reproducing the paper).

Budget arithmetic
-----------------
:func:`estimate_minutes` (what ``--dry-run`` prints) divides each run's agent-steps by the
planning throughput of its model (:data:`THROUGHPUT`, agent-steps per second of one training
process with one torch thread, from the committed one-thread bench run
``bench/results-1thread.json``; highway runs also pay for their env, :data:`ENV_THROUGHPUT`),
adds :data:`RUN_OVERHEAD_S` per run and spreads the total over the workers at
:data:`PARALLEL_EFFICIENCY`.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from penguin_envs.families import HIGHWAY_IDS, MPE_IDS

#: The eight MPE conditions of the paper, in the figure's order (the registry's table), and the
#: paper's two highway-env benchmarks.
#: The four graph models of the paper.
GRAPH_MODELS: tuple[str, ...] = ("penguin", "e2gn2", "egnn", "gnn")
#: The ablations of the learned symmetry score, trained like the graph models: Blend (both branches
#: at alpha = 0.5) and RPP (the same with Residual Pathway Priors' weight decay per branch). A grid
#: that includes them lists ``(*GRAPH_MODELS, *ABLATION_MODELS)``.
ABLATION_MODELS: tuple[str, ...] = ("blend", "rpp")
#: Label of the hand-designed-alpha PEnGUiN (``symmetry_score = safety_region_score``).
HAND_ALPHA_MODEL = "penguin_hand"
HAND_ALPHA_SCORE = "penguin_envs.mpe.asymmetries.safety_region_score"

#: Planning estimates of agent-steps per second of one training process with one torch thread
#: (PPO with the paper's MPE settings), from ``python -m sb3_penguin.experiments.bench --threads 1
#: --output bench/results-1thread.json``. The MLP is assumed as fast as the GNN (it measured
#: faster), which keeps the estimate on the safe side.
THROUGHPUT: dict[str, float] = {
    "penguin": 1399.0,
    "e2gn2": 2142.0,
    "egnn": 2304.0,
    "gnn": 3267.0,
    "mlp": 3267.0,
    # Not measured: both branches and no estimator, assumed as slow as PEnGUiN (the safe side).
    "blend": 1399.0,
    "rpp": 1399.0,
}
#: Env-only agent-steps per second of the highway envs (``make_vec_env(ID, n_envs=8)``, from the
#: same bench run); a run's speed is estimated as ``1 / (1/policy + 1/env)``.
#: The MPE speeds above already include the MPE env.
ENV_THROUGHPUT: dict[str, float] = {"Racetrack-v0": 1280.0, "Roundabout-v0": 91.0}
#: Fraction of the single-process speed that each of two workers on two cores keeps.
PARALLEL_EFFICIENCY = 0.85
#: Seconds of process and env start-up per run (imports, env and model construction, saving).
RUN_OVERHEAD_S = 5.0


def _plain(value: Any) -> Any:
    """A YAML/JSON-safe copy (tuples become lists), so specs compare equal after a round trip."""
    return json.loads(json.dumps(value))


@dataclass(frozen=True)
class Run:
    """One cell of a grid: one training run.

    :param env_id: the Gymnasium ID.
    :param policy: the model's zoo YAML (``penguin``, ``e2gn2``, ``egnn``, ``gnn``, ``mlp``,
        ``blend``, ``rpp``).
    :param seed: the training seed.
    :param steps: agent-steps (PPO stops at the first whole rollout at or beyond it).
    :param n_envs: env copies (default: the YAML's ``n_envs``).
    :param condition: results label of the env configuration (default ``env_id``).
    :param model: results label of the model (default ``policy``).
    :param env_kwargs: env keyword arguments over the ID's defaults.
    :param policy_kwargs: policy keyword arguments over the YAML's; a ``symmetry_score`` that is
        a dotted path (``"pkg.module.fn"``) is imported in the worker, so specs stay plain data.
    """

    env_id: str
    policy: str
    seed: int
    steps: int
    n_envs: int | None = None
    condition: str = ""
    model: str = ""
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    policy_kwargs: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.condition:
            object.__setattr__(self, "condition", self.env_id)
        if not self.model:
            object.__setattr__(self, "model", self.policy)

    def directory(self, out: Path) -> Path:
        """Where the finished run lives: ``<out>/runs/<condition>/<model>/<seed>``."""
        return Path(out) / "runs" / self.condition / self.model / str(self.seed)

    def spec(self) -> dict[str, Any]:
        """The run as plain data (written to ``cell.yml`` in the run folder)."""
        return _plain(
            {
                "condition": self.condition,
                "model": self.model,
                "env_id": self.env_id,
                "policy": self.policy,
                "seed": self.seed,
                "steps": self.steps,
                "n_envs": self.n_envs,
                "env_kwargs": dict(self.env_kwargs),
                "policy_kwargs": dict(self.policy_kwargs),
            }
        )

    def estimated_seconds(self, efficiency: float = 1.0) -> float:
        """Training time from :data:`THROUGHPUT` and :data:`ENV_THROUGHPUT` at ``efficiency``."""
        rate = THROUGHPUT.get(self.policy, min(THROUGHPUT.values()))
        if self.env_id in ENV_THROUGHPUT:
            rate = 1.0 / (1.0 / rate + 1.0 / ENV_THROUGHPUT[self.env_id])
        return self.steps / (rate * efficiency) + RUN_OVERHEAD_S


@dataclass(frozen=True)
class Sweep:
    """An asymmetry sweep: one env under several observation biases ``obs_bias = (value, 0)``.

    :param env_id: the swept env.
    :param models: the models trained at every value.
    :param values: the bias magnitudes in x.
    """

    env_id: str
    models: tuple[str, ...]
    values: tuple[float, ...]


@dataclass(frozen=True)
class Preset:
    """A named grid: ``envs x models x seeds``, plus the hand-designed alpha and a sweep.

    :param name: the preset's name (also the default results folder ``results/<name>``).
    :param description: one paragraph on what it is for and what it costs.
    :param envs: env IDs of the main grid.
    :param models: models of the main grid.
    :param seeds: training seeds.
    :param steps: agent-steps per run: one number, one per env ID, or None for each zoo YAML's
        ``n_timesteps`` (the single place that holds the default budgets).
    :param n_envs: env copies per run (default: the YAML's).
    :param hand_alpha_envs: envs on which a PEnGUiN with the hand-designed alpha is trained.
    :param sweep: the asymmetry sweep, if any.
    :param edge_mlps: further ``edge_mlp`` forms (``"affine"``) of the main grid's graph models,
        each as the model ``<model>_<form>``; the main grid uses the default (``"reference"``).
    """

    name: str
    description: str
    envs: tuple[str, ...]
    models: tuple[str, ...]
    seeds: tuple[int, ...]
    steps: int | Mapping[str, int] | None
    n_envs: int | None = None
    hand_alpha_envs: tuple[str, ...] = ()
    sweep: Sweep | None = None
    edge_mlps: tuple[str, ...] = ()

    def steps_for(self, env_id: str, policy: str = "penguin") -> int:
        """The budget of a run on ``env_id`` (0 if it comes from a YAML entry that does not exist;
        :func:`~sb3_penguin.experiments.reproduce.runner.check_plan` then refuses the plan, naming the entry)."""
        if isinstance(self.steps, Mapping):
            return int(self.steps[env_id])
        if self.steps is None:
            return _yaml_steps(policy, env_id)
        return int(self.steps)

    def runs(self) -> list[Run]:
        """Every run of the preset, ordered seed by seed (so that an early stop leaves whole seeds)."""
        runs: list[Run] = []
        for seed in self.seeds:
            for env_id in self.envs:
                for model in self.models:
                    runs.append(Run(env_id, model, seed, self.steps_for(env_id, model), self.n_envs))
                for edge_mlp in self.edge_mlps:
                    for model in (m for m in self.models if m != "mlp"):
                        runs.append(
                            Run(
                                env_id,
                                model,
                                seed,
                                self.steps_for(env_id, model),
                                self.n_envs,
                                model=f"{model}_{edge_mlp}",
                                policy_kwargs={"edge_mlp": edge_mlp},
                            )
                        )
            for env_id in self.hand_alpha_envs:
                runs.append(
                    Run(
                        env_id,
                        "penguin",
                        seed,
                        self.steps_for(env_id),
                        self.n_envs,
                        model=HAND_ALPHA_MODEL,
                        policy_kwargs={"symmetry_score": HAND_ALPHA_SCORE},
                    )
                )
            if self.sweep is not None:
                for value in self.sweep.values:
                    for model in self.sweep.models:
                        runs.append(
                            Run(
                                self.sweep.env_id,
                                model,
                                seed,
                                self.steps_for(self.sweep.env_id, model),
                                self.n_envs,
                                condition=f"{self.sweep.env_id}_bias{value:g}",
                                env_kwargs={"obs_bias": (float(value), 0.0)},
                            )
                        )
        return deduplicate(runs)


@functools.cache
def _yaml_steps(policy: str, env_id: str) -> int:
    from sb3_penguin.experiments.train import load_hyperparams

    try:
        return int(load_hyperparams(policy, env_id)["n_timesteps"])
    except (ValueError, KeyError, OSError):
        return 0


def resolved_env(env_id: str, env_kwargs: Mapping[str, Any]) -> tuple[str, str] | None:
    """``(base scenario, full env config as JSON)`` of an MPE env, or None for other envs.

    Two runs with the same key train on the same environment, whatever their IDs say.
    """
    try:
        from penguin_envs.mpe.config import get_variant, make_config

        base = get_variant(env_id).base
        config = make_config(env_id, **dict(env_kwargs))
    except (ImportError, ValueError):
        return None
    return base, json.dumps(_plain(config), sort_keys=True)


def deduplicate(runs: Iterable[Run]) -> list[Run]:
    """Drop runs that would train exactly what an earlier run trains.

    Sweep points that coincide with a main-grid env (``SpreadBias-v0`` with ``obs_bias=(0, 0)``
    is ``Spread-v0``) reuse that run instead of training it twice.
    """
    kept: list[Run] = []
    seen: set[str] = set()
    for run in runs:
        env_key = resolved_env(run.env_id, run.env_kwargs) or (
            run.env_id,
            json.dumps(run.spec()["env_kwargs"]),
        )
        spec = run.spec()
        key = json.dumps(
            [env_key, spec["policy"], spec["policy_kwargs"], spec["seed"], spec["steps"], spec["n_envs"]],
            sort_keys=True,
        )
        if key not in seen:
            seen.add(key)
            kept.append(run)
    return kept


def estimate_minutes(runs: Iterable[Run], workers: int) -> float:
    """Wall-clock estimate of a grid on ``workers`` workers (from :data:`THROUGHPUT`)."""
    runs = list(runs)
    if not runs:
        return 0.0
    efficiency = 1.0 if workers <= 1 else PARALLEL_EFFICIENCY
    total = sum(run.estimated_seconds(efficiency) for run in runs)
    return total / max(1, min(workers, len(runs))) / 60.0


# Quick preset: 2 seeds x 99,600 agent-steps (50 PPO updates of 24 slots x 83 steps).
QUICK_STEPS = 99_600
# Paper preset: each zoo YAML's n_timesteps, i.e. 2M agent-steps per MPE run (~1,004 updates),
# 1M on Racetrack-v0 (~42 updates of 24,000) and 200k on Roundabout-v0 (~1,136 updates of 176).
# The paper states no budget; these are ours.

PRESETS: dict[str, Preset] = {
    "quick": Preset(
        name="quick",
        description=(
            "Every MPE condition x {PEnGUiN, E2GN2, EGNN, GNN}, 2 seeds x 99,600 agent-steps (50 PPO "
            "updates), plus the hand-designed alpha on TagSafety-v0 and the SpreadBias-v0 sweep "
            "(bias 0, 0.1, 0.3, 0.6; PEnGUiN and E2GN2): 74 runs. "
            "Two seeds give a standard error with one degree of freedom and 5% of the paper "
            "preset's budget: a smoke test of the claims, not a replication."
        ),
        envs=MPE_IDS,
        models=GRAPH_MODELS,
        seeds=(0, 1),
        steps=QUICK_STEPS,
        hand_alpha_envs=("TagSafety-v0",),
        sweep=Sweep("SpreadBias-v0", ("penguin", "e2gn2"), (0.0, 0.1, 0.3, 0.6)),
    ),
    "paper": Preset(
        name="paper",
        description=(
            "The paper's grid: 8 MPE + 2 highway conditions x {PEnGUiN, E2GN2, EGNN, GNN, MLP} and "
            "the ablations {Blend, RPP} x 10 seeds at each zoo YAML's n_timesteps (MPE 2M, "
            "Racetrack-v0 1M, Roundabout-v0 200k agent-steps), plus the hand-designed alpha and the "
            "SpreadBias-v0 sweep: 750 runs, meant for a Ray cluster (--backend ray; --dry-run "
            "prints the estimated time)."
        ),
        envs=MPE_IDS + HIGHWAY_IDS,
        models=(*GRAPH_MODELS, "mlp", *ABLATION_MODELS),
        seeds=tuple(range(10)),
        steps=None,
        hand_alpha_envs=("TagSafety-v0",),
        sweep=Sweep("SpreadBias-v0", ("penguin", "e2gn2"), (0.0, 0.1, 0.3, 0.6)),
    ),
    # The layout of results/learning-check/ (one seed, a fixed budget per run).
    "edge-mlp-check": Preset(
        name="edge-mlp-check",
        description=(
            "The reference edge MLP (EGNN's, the default) against the affine one: Spread-v0, "
            "SpreadBias-v0 and TagSafety-v0 x {PEnGUiN, E2GN2, EGNN, GNN} x both forms, 1 seed x "
            "150k agent-steps (the learning check's budget): 24 runs."
        ),
        envs=("Spread-v0", "SpreadBias-v0", "TagSafety-v0"),
        models=GRAPH_MODELS,
        seeds=(0,),
        steps=150_000,
        edge_mlps=("affine",),
    ),
    "learning-check": Preset(
        name="learning-check",
        description="Spread-v0 and SpreadBias-v0 x {PEnGUiN, E2GN2, GNN, MLP}, 1 seed x 150k agent-steps.",
        envs=("Spread-v0", "SpreadBias-v0"),
        models=("penguin", "e2gn2", "gnn", "mlp"),
        seeds=(0,),
        steps=150_000,
    ),
    "smoke": Preset(
        name="smoke",
        description="Two 200-step runs on Spread-v0 (GNN, MLP): checks that the runner works.",
        envs=("Spread-v0",),
        models=("gnn", "mlp"),
        seeds=(0,),
        steps=200,
        n_envs=1,
    ),
}


def filtered(
    preset: Preset,
    envs: Iterable[str] | None = None,
    models: Iterable[str] | None = None,
    seeds: Iterable[int] | None = None,
    steps: int | None = None,
) -> Preset:
    """A copy of ``preset`` restricted to some envs, models or seeds, or with another budget.

    Restricting envs or models also restricts the hand-designed alpha and the sweep.
    """
    changes: dict[str, Any] = {}
    if envs is not None:
        envs = tuple(envs)
        changes["envs"] = tuple(e for e in preset.envs if e in envs) + tuple(
            e for e in envs if e not in preset.envs
        )
        changes["hand_alpha_envs"] = tuple(e for e in preset.hand_alpha_envs if e in envs)
        if preset.sweep is not None and preset.sweep.env_id not in envs:
            changes["sweep"] = None
    if models is not None:
        models = tuple(models)
        changes["models"] = models
        if "penguin" not in models:
            changes["hand_alpha_envs"] = ()
        sweep = changes.get("sweep", preset.sweep)
        if sweep is not None:
            kept = tuple(m for m in sweep.models if m in models)
            changes["sweep"] = replace(sweep, models=kept) if kept else None
    if seeds is not None:
        changes["seeds"] = tuple(seeds)
    if steps is not None:
        changes["steps"] = int(steps)
    return replace(preset, **changes)
