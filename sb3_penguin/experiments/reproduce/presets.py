"""Named experiment grids (presets), the runs they expand to, and their compute budgets.

A *run* is one training run (:meth:`Run.run_config`, trained by
:func:`sb3_penguin.experiments.train.train`): an env configuration (the *condition*), a model, a
seed and a budget in agent-steps. A :class:`Preset` is a cross product of envs,
models and seeds plus two optional extras of the paper: the hand-designed alpha and an
asymmetry sweep. Budgets are documented on each preset and in README.md (Reproducing the paper).

Budget arithmetic
-----------------
:func:`estimate_minutes` (what ``--dry-run`` prints) divides each run's agent-steps by the
planning throughput of its model (:data:`THROUGHPUT`, agent-steps per second of one training
process with one torch thread, from the committed one-thread bench run
``bench/planning-1thread.json``; highway runs use :data:`HIGHWAY_THROUGHPUT`, measured end to end
with each way of stepping the env copies), adds :data:`RUN_OVERHEAD_S` per run, and spreads the
total over the workers: a one-CPU run at :data:`PARALLEL_EFFICIENCY`, a run with subprocess envs
(:attr:`Run.cpus` = :data:`SUBPROC_CPUS`) occupies that many workers at its measured speed.
:func:`cpu_hours` is the same sum at single-process speed, in CPU-hours (what a cluster pays).
"""

from __future__ import annotations

import functools
import json
import warnings
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from penguin_envs.families import HIGHWAY_IDS, MPE_IDS
from sb3_penguin import registry

if TYPE_CHECKING:
    from sb3_penguin.experiments.run_config import RunConfig

#: The four graph models of the paper.
GRAPH_MODELS: tuple[str, ...] = registry.GRAPH_MODELS
#: The ablations of the learned symmetry score, trained like the graph models: Blend (both branches
#: at alpha = 0.5) and RPP (the same with Residual Pathway Priors' weight decay per branch). A grid
#: that includes them lists ``(*GRAPH_MODELS, *ABLATION_MODELS)``.
ABLATION_MODELS: tuple[str, ...] = registry.ABLATION_MODELS
#: Label of the hand-designed-alpha PEnGUiN (``symmetry_score = safety_region_score``), a variant
#: row of the registry: its row holds the YAML it trains with and the score's dotted path.
HAND_ALPHA_MODEL = registry.HAND_ALPHA_MODEL

#: Planning estimates of agent-steps per second of one training process with one torch thread, by
#: model (:attr:`sb3_penguin.registry.Model.throughput`, from the committed one-thread bench run).
THROUGHPUT: dict[str, float] = {
    row.name: row.throughput for row in registry.ROWS if row.throughput is not None
}
#: End-to-end PPO agent-steps per second of PEnGUiN on the highway envs (the zoo YAML: 8 copies x 2
#: controlled vehicles, one torch thread), per way of stepping the copies (``Run.vec_env``), on an
#: otherwise idle 2-core machine, from ``python -m sb3_penguin.experiments.bench_highway --output
#: bench/highway.json`` (SB3's ``time/fps`` after 2 Racetrack-v0 and 10 Roundabout-v0 updates; a
#: test checks these against that file). Every highway model is planned at PEnGUiN's speed (the
#: other models are faster: the safe side). With ``"subproc"`` a run has both cores to itself
#: (:data:`SUBPROC_CPUS`). Racetrack-v0's env is fast and its PPO update dominates: subprocess envs
#: gain it 12% on two cores, less than a second run in parallel does, so it runs in one process.
HIGHWAY_THROUGHPUT: dict[str, dict[str, float]] = {
    "Racetrack-v0": {"dummy": 826.0, "subproc": 929.0},
    "Roundabout-v0": {"dummy": 74.0, "subproc": 115.0},
}
#: Workers (CPUs) that a run with subprocess envs occupies: its env processes use both cores.
SUBPROC_CPUS = 2
#: Fraction of the single-process speed that each of two workers on two cores keeps.
PARALLEL_EFFICIENCY = 0.85
#: Seconds of process and env start-up per run (imports, env and model construction, saving).
RUN_OVERHEAD_S = 5.0
#: Start-up of a run with subprocess envs (each of its 8 env processes imports the simulator).
SUBPROC_OVERHEAD_S = 15.0
#: Agent-steps of one PPO rollout with each zoo YAML (``copies x agents x n_steps``, its ``n_envs``
#: the copies); budgets of whole rollouts train exactly what they say
#: (:func:`~sb3_penguin.experiments.run_config.plan_budget`).
ROLLOUT_AGENT_STEPS: dict[str, int] = {
    **dict.fromkeys(MPE_IDS, 8 * 3 * 83),  # 1,992
    "Racetrack-v0": 8 * 2 * 1500,  # 24,000
    "Roundabout-v0": 8 * 2 * 11,  # 176
}


#: Keys of stored specs (``plan.yml``, ``cell.yml``, records) that name a :class:`Run` field
#: otherwise: older grids wrote the env copies under the zoo YAML's key.
SPEC_ALIASES: dict[str, str] = {"n_envs": "copies"}

_Class = TypeVar("_Class", bound="type[Any]")


def _plain(value: Any) -> Any:
    """A YAML/JSON-safe copy (tuples become lists), so specs compare equal after a round trip."""
    return json.loads(json.dumps(value))


def _deprecated_alias(alias: str, name: str) -> Callable[[_Class], _Class]:
    """A dataclass decorator: ``alias`` is a deprecated spelling of the field ``name``, as a keyword of
    the constructor and as an attribute; each use warns, naming ``name``."""

    def decorate(cls: _Class) -> _Class:
        init = vars(cls)["__init__"]  # the dataclass's own

        @functools.wraps(init)
        def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
            if alias in kwargs:
                if name in kwargs:
                    raise TypeError(f"got {name} and {alias}; {alias} is deprecated, pass {name} only")
                # presets written in Python with the keyword keep working
                warnings.warn(
                    f"the keyword {alias} is deprecated; use {name}", DeprecationWarning, stacklevel=2
                )
                kwargs[name] = kwargs.pop(alias)
            init(self, *args, **kwargs)

        def read(self: Any) -> Any:
            warnings.warn(
                f"{cls.__name__}.{alias} is deprecated; use {name}", DeprecationWarning, stacklevel=2
            )
            return getattr(self, name)

        cls.__init__ = __init__
        setattr(cls, alias, property(read, doc=f"Deprecated; use :attr:`{name}`."))
        return cls

    return decorate


@_deprecated_alias("n_envs", "copies")
@dataclass(frozen=True)
class Run:
    """One cell of a grid: one training run.

    :param env_id: the Gymnasium ID.
    :param policy: the model's zoo YAML (:data:`~sb3_penguin.registry.ZOO_MODELS`).
    :param seed: the training seed.
    :param steps: agent-steps (PPO stops at the first whole rollout at or beyond it).
    :param copies: env copies (default: the YAML's ``n_envs``); ``n_envs`` is its deprecated spelling.
    :param condition: results label of the env configuration (default ``env_id``).
    :param model: results label of the model (default ``policy``).
    :param env_kwargs: env keyword arguments over the ID's defaults.
    :param policy_kwargs: policy keyword arguments over the YAML's; a ``symmetry_score`` that is
        a dotted path (``"pkg.module.fn"``) is imported when the model is built, so specs stay plain data.
        A graph model's always name ``bounded`` (True where not given), so that its ``cell.yml``
        says which networks it trained; a ``cell.yml`` of a graph model without it trained the
        paper's networks.
    :param vec_env: how the env copies are stepped: ``""`` in the training process (the default),
        ``"subproc"`` one process per copy (:attr:`cpus` workers; see
        :data:`~sb3_penguin.experiments.run_config.VEC_ENV_CHOICES`).
    :param algo: the algorithm (:data:`~sb3_penguin.experiments.run_config.ALGORITHMS`): ``""`` for SB3's
        PPO (the default), ``"rllib_ppo"`` for RLlib's PPO loss.
    """

    env_id: str
    policy: str
    seed: int
    steps: int
    copies: int | None = None
    condition: str = ""
    model: str = ""
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    policy_kwargs: Mapping[str, Any] = field(default_factory=dict)
    vec_env: str = ""
    algo: str = ""

    def __post_init__(self) -> None:
        if not self.condition:
            object.__setattr__(self, "condition", self.env_id)
        if not self.model:
            object.__setattr__(self, "model", self.policy)
        if self.policy in registry.NETWORK_MODELS and "bounded" not in self.policy_kwargs:
            object.__setattr__(self, "policy_kwargs", {"bounded": True, **self.policy_kwargs})

    @classmethod
    def from_spec(cls, spec: Mapping[str, Any]) -> Run:
        """The run that :meth:`spec` (a ``plan.yml`` entry, or the cell part of ``cell.yml``) describes;
        keys that are not fields of a run (``cell.yml``'s ``host``, ``cpus``, ...) are ignored, and
        those of :data:`SPEC_ALIASES` read as their field."""
        names = {f.name for f in fields(cls)}
        return cls(**{key: value for key, value in _field_keys(spec).items() if key in names})

    def directory(self, out: Path) -> Path:
        """Where the finished run lives: ``<out>/runs/<condition>/<model>/<seed>``."""
        return Path(out) / "runs" / self.condition / self.model / str(self.seed)

    def spec(self) -> dict[str, Any]:
        """The run as plain data (written to ``cell.yml`` in the run folder).

        ``vec_env`` and ``algo`` appear only when set, so that a run with the default ones
        compares equal to a ``cell.yml`` that does not name them.
        """
        spec = {
            "condition": self.condition,
            "model": self.model,
            "env_id": self.env_id,
            "policy": self.policy,
            "seed": self.seed,
            "steps": self.steps,
            "copies": self.copies,
            "env_kwargs": dict(self.env_kwargs),
            "policy_kwargs": dict(self.policy_kwargs),
        }
        if self.vec_env:
            spec["vec_env"] = self.vec_env
        if self.algo:
            spec["algo"] = self.algo
        return _plain(spec)

    def run_config(self, *, threads: int = 1, config_dir: Path | None = None) -> RunConfig:
        """The configuration this run trains: its model's zoo YAML entry with the run's budget, env
        copies, env and policy keywords over it (:meth:`~sb3_penguin.experiments.run_config.RunConfig.resolve`).

        :param threads: torch threads of the run.
        :param config_dir: the zoo YAML folder (default ``zoo_configs/``).
        """
        from sb3_penguin.experiments.run_config import CONFIG_DIR, RunConfig

        return RunConfig.resolve(
            env_id=self.env_id,
            policy=self.policy,
            steps=self.steps,
            seed=self.seed,
            copies=self.copies,
            vec_env=self.vec_env or "dummy",
            algo=self.algo or "ppo",
            env_kwargs=dict(self.env_kwargs),
            policy_kwargs=dict(self.policy_kwargs),
            threads=threads,
            config_dir=config_dir or CONFIG_DIR,
        )

    @property
    def cpus(self) -> int:
        """Workers this run occupies: :data:`SUBPROC_CPUS` with subprocess envs, else 1."""
        return SUBPROC_CPUS if self.vec_env == "subproc" else 1

    def throughput(self) -> float:
        """Planned agent-steps per second of this run on its own (:data:`THROUGHPUT`, :data:`HIGHWAY_THROUGHPUT`)."""
        if self.env_id in HIGHWAY_THROUGHPUT:
            table = HIGHWAY_THROUGHPUT[self.env_id]
            return table.get(self.vec_env or "dummy", min(table.values()))
        return THROUGHPUT.get(self.policy, min(THROUGHPUT.values()))

    def estimated_seconds(self, efficiency: float = 1.0) -> float:
        """Training time at :meth:`throughput` times ``efficiency`` (1 for a run with subprocess envs,
        whose speed was measured with both cores), plus the start-up."""
        if self.cpus > 1:
            return self.steps / self.throughput() + SUBPROC_OVERHEAD_S
        return self.steps / (self.throughput() * efficiency) + RUN_OVERHEAD_S


#: Where the bench's planning speeds come from: the committed bench runs, not the machine that plans.
ESTIMATE_NOTE = (
    "at the planning speeds of presets.THROUGHPUT and presets.HIGHWAY_THROUGHPUT, measured on the "
    "AVX-512 machine of bench/planning-1thread.json and bench/highway.json, not on this one"
)
#: Where the measured planning speeds of presets live (shipped with the package; one file per preset).
SPEEDS_DIR = Path(__file__).resolve().parent / "speeds"


def _shown(path: Path) -> str:
    """``path`` relative to the folder that holds the package (a checkout, or site-packages)."""
    resolved = Path(path).resolve()
    try:
        return str(resolved.relative_to(SPEEDS_DIR.parents[3]))
    except ValueError:
        return str(path)


@dataclass(frozen=True)
class PlanningSpeeds:
    """Agent-steps per second of a preset's runs, measured on the machine that trains it, with
    ``workers`` runs at a time (``python -m sb3_penguin.experiments.reproduce.planning`` measures
    them, through the grid runner itself, and writes this file).

    A run's planned time is its agent-steps at the speed of its model on the measured condition
    that stands for its own (one per scenario and graph size: the condition's speed depends on
    its node count), plus the measured start-up. The speeds already hold the slowdown of
    ``workers`` runs sharing the machine, so :func:`estimate_minutes` applies no
    :data:`PARALLEL_EFFICIENCY` to them. Runs with subprocess envs (the highway block) keep
    :data:`HIGHWAY_THROUGHPUT`, which was measured with the machine to themselves, as they train.

    :param speeds: ``{model: {measured condition: agent-steps per second}}``.
    :param planned_as: ``{condition: the measured condition it is planned at}``.
    :param workers: runs at a time during the measurement.
    :param overhead_s: median start-up of a run (its wall time minus SB3's ``time/time_elapsed``).
    :param cpu: the measuring machine's CPU (``/proc/cpuinfo``'s model name and vector ISA).
    :param command: the command that measured them.
    :param source: the file they were read from.
    """

    speeds: Mapping[str, Mapping[str, float]]
    planned_as: Mapping[str, str]
    workers: int
    overhead_s: float
    cpu: str = ""
    command: str = ""
    source: str = ""

    @classmethod
    def load(cls, path: Path) -> PlanningSpeeds:
        """Read a file written by the planning measurement.

        :raises FileNotFoundError: naming the command that writes it.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(
                f"{path}: no measured planning speeds; measure them on the machine that trains the grid with "
                f"python -m sb3_penguin.experiments.reproduce.planning --preset {path.stem}"
            )
        data = json.loads(path.read_text())
        return cls(
            speeds=data["speeds"],
            planned_as=data["planned_as"],
            workers=int(data["workers"]),
            overhead_s=float(data["overhead_s"]),
            cpu=data.get("cpu", ""),
            command=data.get("command", ""),
            source=_shown(path),
        )

    def speed(self, run: Run) -> float:
        """The planned agent-steps per second of ``run`` (one of ``workers`` at a time).

        :raises KeyError: naming the model or condition that was not measured.
        """
        condition = self.planned_as.get(run.condition) or self.planned_as.get(run.env_id)
        if condition is None:
            raise KeyError(
                f"{self.source}: no measured condition stands for {run.condition}; measure it again"
            )
        by_condition = self.speeds.get(run.model)
        if by_condition is None or condition not in by_condition:
            raise KeyError(f"{self.source}: {run.model} was not measured on {condition}; measure it again")
        return float(by_condition[condition])

    def seconds(self, run: Run) -> float:
        """The planned wall time of ``run`` while ``workers`` runs share the machine."""
        if run.cpus > 1:
            return run.estimated_seconds(1.0)
        return run.steps / self.speed(run) + self.overhead_s

    def note(self) -> str:
        """Where these speeds come from, in one clause."""
        return f"at the planning speeds measured with {self.workers} runs at a time on {self.cpu} ({self.source})"


def _field_keys(spec: Mapping[str, Any]) -> dict[str, Any]:
    """``spec`` with the keys of :data:`SPEC_ALIASES` as their field's."""
    return {SPEC_ALIASES.get(key, key): value for key, value in spec.items()}


def stored_spec(spec: Mapping[str, Any]) -> dict[str, Any]:
    """A run's spec as read from a ``plan.yml`` or ``cell.yml``, comparable with :meth:`Run.spec`:
    the keys of :data:`SPEC_ALIASES` read as their field's, and a graph model's ``policy_kwargs``
    that name no ``bounded`` trained the paper's networks, so they read as ``bounded=False``."""
    spec = _field_keys(spec)
    kwargs = spec.get("policy_kwargs")
    if spec.get("policy") in registry.NETWORK_MODELS and isinstance(kwargs, dict) and "bounded" not in kwargs:
        spec["policy_kwargs"] = {"bounded": False, **kwargs}
    return spec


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
class Grid:
    """A further ``envs x models x seeds`` block of a preset, with its own budget.

    :param envs: env IDs.
    :param models: models.
    :param seeds: training seeds (a subset of the preset's, or others).
    :param steps: agent-steps per run: one number, one per env ID, or None for each zoo YAML's.
    """

    envs: tuple[str, ...]
    models: tuple[str, ...]
    seeds: tuple[int, ...]
    steps: int | Mapping[str, int] | None


def _steps(steps: int | Mapping[str, int] | None, env_id: str, policy: str) -> int:
    if isinstance(steps, Mapping):
        return int(steps[env_id])
    if steps is None:
        return _yaml_steps(policy, env_id)
    return int(steps)


@_deprecated_alias("n_envs", "copies")
@dataclass(frozen=True)
class Preset:
    """A named grid: ``envs x models x seeds``, plus the hand-designed alpha, a sweep and further grids.

    :param name: the preset's name (also the default results folder ``results/<name>``).
    :param description: one paragraph on what it is for and what it costs.
    :param envs: env IDs of the main grid.
    :param models: models of the main grid.
    :param seeds: training seeds.
    :param steps: agent-steps per run: one number, one per env ID, or None for each zoo YAML's
        ``n_timesteps`` (the single place that holds the default budgets).
    :param copies: env copies per run (default: the YAML's ``n_envs``); ``n_envs`` is its
        deprecated spelling.
    :param hand_alpha_envs: envs on which a PEnGUiN with the hand-designed alpha is trained.
    :param sweep: the asymmetry sweep, if any.
    :param edge_mlps: further ``edge_mlp`` forms (``"affine"``) of the main grid's graph models,
        each as the model ``<model>_<form>``; the main grid uses the default (``"reference"``).
    :param extra: further grids with their own models, seeds and budgets (the medium preset's
        highway block); their runs of a seed follow that seed's main-grid runs.
    :param vec_envs: ``{env ID: Run.vec_env}`` for every run of the preset on that env (``"subproc"``:
        subprocess envs, for an env whose simulator is the bottleneck).
    :param cap_hours: the wall-clock the preset is meant to fit on ``cap_workers`` workers (by
        :func:`estimate_minutes`), printed by ``--dry-run``; None for no cap.
    :param cap_workers: the workers of that cap.
    :param keep_models: which finished runs keep ``model.zip`` unless ``--keep-models`` says
        otherwise (:data:`~sb3_penguin.experiments.reproduce.runner.KEEP_MODELS`).
    :param algo: the algorithm of every run (:attr:`Run.algo`; ``""``: SB3's PPO).
    :param bounded: the ``bounded`` policy keyword of every graph-model run (False: the paper's
        networks; see :class:`~sb3_penguin.policies.GraphActorCriticPolicy`). It is named in each
        such run's ``policy_kwargs``, so that a cell records which networks it trained.
    :param speeds_file: the file of :data:`SPEEDS_DIR` with this preset's measured planning speeds
        (:class:`PlanningSpeeds`); ``""``: plan with the bench's :data:`THROUGHPUT`.
    :param left_out: ``{condition: why}`` of each paper condition the preset does not train, which
        its report states.
    :param compare_with: a committed results folder (relative to the repository) that the report
        sets against this one, cell by cell and claim by claim; ``""`` for none.
    """

    name: str
    description: str
    envs: tuple[str, ...]
    models: tuple[str, ...]
    seeds: tuple[int, ...]
    steps: int | Mapping[str, int] | None
    copies: int | None = None
    hand_alpha_envs: tuple[str, ...] = ()
    sweep: Sweep | None = None
    edge_mlps: tuple[str, ...] = ()
    extra: tuple[Grid, ...] = ()
    vec_envs: Mapping[str, str] = field(default_factory=dict)
    cap_hours: float | None = None
    cap_workers: int = 2
    keep_models: str = "all"
    algo: str = ""
    bounded: bool = True
    speeds_file: str = ""
    left_out: Mapping[str, str] = field(default_factory=dict)
    compare_with: str = ""

    def planning_speeds(self) -> PlanningSpeeds | None:
        """The measured planning speeds of :attr:`speeds_file`, or None without one.

        :raises FileNotFoundError: when the file is named but missing (naming the command that writes it).
        """
        return PlanningSpeeds.load(SPEEDS_DIR / self.speeds_file) if self.speeds_file else None

    def planning(self) -> tuple[PlanningSpeeds | None, str]:
        """The speeds that plan this preset and where they come from: its measured planning speeds
        where it has them, else (also when their file is missing, which the note then says) the bench's."""
        try:
            speeds = self.planning_speeds()
        except FileNotFoundError as error:
            return None, f"{ESTIMATE_NOTE} ({error})"
        return speeds, speeds.note() if speeds is not None else ESTIMATE_NOTE

    def steps_for(self, env_id: str, policy: str = "penguin") -> int:
        """The budget of a main-grid run on ``env_id`` (0 if it comes from a YAML entry that does not
        exist; :func:`~sb3_penguin.experiments.reproduce.runner.check_plan` then refuses the plan, naming the entry)."""
        return _steps(self.steps, env_id, policy)

    def _run(self, env_id: str, policy: str, seed: int, steps: int, **kwargs: Any) -> Run:
        if policy in registry.NETWORK_MODELS:
            kwargs["policy_kwargs"] = {"bounded": self.bounded, **kwargs.get("policy_kwargs", {})}
        return Run(
            env_id,
            policy,
            seed,
            steps,
            self.copies,
            vec_env=self.vec_envs.get(env_id, ""),
            algo=self.algo,
            **kwargs,
        )

    def runs(self) -> list[Run]:
        """Every run of the preset, ordered seed by seed.

        Within a seed: the main grid (condition by condition, every model of a condition in turn,
        ablations included), the hand-designed alpha, the sweep, then the further grids (the
        highway block). An early stop so leaves whole seeds of everything trained so far, and a
        grid that stops after its first seed already holds every kind of run.
        """
        runs: list[Run] = []
        seeds = list(dict.fromkeys([*self.seeds, *(seed for grid in self.extra for seed in grid.seeds)]))
        for seed in seeds:
            if seed in self.seeds:
                runs += self._seed_of_main_grid(seed)
            for grid in self.extra:
                if seed in grid.seeds:
                    runs += [
                        self._run(env_id, model, seed, _steps(grid.steps, env_id, model))
                        for env_id in grid.envs
                        for model in grid.models
                    ]
        return deduplicate(runs)

    def _seed_of_main_grid(self, seed: int) -> list[Run]:
        runs: list[Run] = []
        for env_id in self.envs:
            for model in self.models:
                runs.append(self._run(env_id, model, seed, self.steps_for(env_id, model)))
            for edge_mlp in self.edge_mlps:
                for model in (m for m in self.models if m in registry.NETWORK_MODELS):
                    runs.append(
                        self._run(
                            env_id,
                            model,
                            seed,
                            self.steps_for(env_id, model),
                            model=f"{model}_{edge_mlp}",
                            policy_kwargs={"edge_mlp": edge_mlp},
                        )
                    )
        hand_alpha = registry.MODELS[HAND_ALPHA_MODEL]
        for env_id in self.hand_alpha_envs:
            runs.append(
                self._run(
                    env_id,
                    hand_alpha.zoo,
                    seed,
                    self.steps_for(env_id),
                    model=hand_alpha.name,
                    policy_kwargs=dict(hand_alpha.policy_kwargs),
                )
            )
        if self.sweep is not None:
            for value in self.sweep.values:
                for model in self.sweep.models:
                    runs.append(
                        self._run(
                            self.sweep.env_id,
                            model,
                            seed,
                            self.steps_for(self.sweep.env_id, model),
                            condition=f"{self.sweep.env_id}_bias{value:g}",
                            env_kwargs={"obs_bias": (float(value), 0.0)},
                        )
                    )
        return runs


@functools.cache
def _yaml_steps(policy: str, env_id: str) -> int:
    from sb3_penguin.experiments.run_config import load_hyperparams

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
            [
                env_key,
                spec["policy"],
                spec["policy_kwargs"],
                spec["seed"],
                spec["steps"],
                spec["copies"],
                spec.get("algo", ""),
            ],
            sort_keys=True,
        )
        if key not in seen:
            seen.add(key)
            kept.append(run)
    return kept


def estimate_minutes(runs: Iterable[Run], workers: int, speeds: PlanningSpeeds | None = None) -> float:
    """Wall-clock estimate of a grid on ``workers`` workers.

    A run occupies ``min(run.cpus, workers)`` workers for its estimated time; the total of those
    worker-seconds is spread over the workers. The idle worker while a two-CPU run waits for
    the run before it to end is not counted (at most one run's time per block of highway runs).

    :param speeds: measured planning speeds (:class:`PlanningSpeeds`); without them, the bench's
        :data:`THROUGHPUT` at :data:`PARALLEL_EFFICIENCY`.
    """
    runs = list(runs)
    if not runs:
        return 0.0
    workers = max(1, workers)
    efficiency = 1.0 if workers <= 1 else PARALLEL_EFFICIENCY
    occupied = [min(run.cpus, workers) for run in runs]
    seconds = speeds.seconds if speeds is not None else lambda run: run.estimated_seconds(efficiency)
    total = sum(seconds(run) * held for run, held in zip(runs, occupied))
    return total / min(workers, sum(occupied)) / 60.0


def cpu_hours(runs: Iterable[Run], speeds: PlanningSpeeds | None = None) -> float:
    """CPU-hours of a grid (each run's time times its CPUs): what a cluster pays. Without ``speeds``,
    at single-process speed; with them, at the measured speeds."""
    seconds = speeds.seconds if speeds is not None else lambda run: run.estimated_seconds(1.0)
    return sum(seconds(run) * run.cpus for run in runs) / 3600.0


def largest_budget(
    preset: Preset, env_ids: Iterable[str], hours: float, workers: int, speeds: PlanningSpeeds | None = None
) -> int:
    """The largest budget of whole PPO rollouts for the runs on ``env_ids`` that keeps ``preset``
    within ``hours`` on ``workers`` workers by :func:`estimate_minutes` (the other runs as they are).

    :return: agent-steps (a multiple of the env's :data:`ROLLOUT_AGENT_STEPS`), 0 if none fits.
    """
    env_ids = tuple(env_ids)
    rollouts = {ROLLOUT_AGENT_STEPS[env_id] for env_id in env_ids}
    if len(rollouts) != 1:
        raise ValueError(f"{env_ids} do not share one rollout size: {sorted(rollouts)}")
    rollout = rollouts.pop()
    runs = preset.runs()

    def minutes(updates: int) -> float:
        return estimate_minutes(
            [replace(run, steps=updates * rollout) if run.env_id in env_ids else run for run in runs],
            workers,
            speeds,
        )

    base, slope = minutes(0), minutes(1) - minutes(0)
    if slope <= 0 or base > hours * 60:
        return 0
    updates = int((hours * 60 - base) / slope)
    while updates > 0 and minutes(updates) > hours * 60:
        updates -= 1
    return updates * rollout


# Quick preset: 2 seeds x 99,600 agent-steps (50 PPO updates of 24 slots x 83 steps).
QUICK_STEPS = 99_600
#: Medium preset: the wall-clock it must fit on :data:`MEDIUM_WORKERS` workers (by
#: :func:`estimate_minutes`; a test checks the committed budgets against it).
MEDIUM_CAP_HOURS = 10.0
MEDIUM_WORKERS = 2
#: Medium preset: agent-steps of every MPE run, whole PPO rollouts of 1,992. 500k (251 updates)
#: or more is the aim; the largest budget that fits :data:`MEDIUM_CAP_HOURS` at the committed
#: :data:`THROUGHPUT` is what ``--dry-run`` prints as "largest MPE budget that fits"; raise this to
#: it when the figures improve (into a new results folder: finished runs of another budget are
#: never overwritten).
MEDIUM_MPE_STEPS = 170 * ROLLOUT_AGENT_STEPS["Spread-v0"]  # 338,640
#: Medium preset: agent-steps of the highway runs, whole rollouts (Racetrack-v0: 8 updates of
#: 24,000; Roundabout-v0: 200 updates of 176), about 1.5 h of the cap.
MEDIUM_HIGHWAY_STEPS: dict[str, int] = {
    "Racetrack-v0": 8 * ROLLOUT_AGENT_STEPS["Racetrack-v0"],
    "Roundabout-v0": 200 * ROLLOUT_AGENT_STEPS["Roundabout-v0"],
}
#: The highway envs step their copies in subprocesses where that is faster (see :data:`HIGHWAY_THROUGHPUT`).
HIGHWAY_VEC_ENVS: dict[str, str] = {"Roundabout-v0": "subproc"}
#: Large preset: the wall-clock it must fit on :data:`LARGE_WORKERS` workers, at the planning speeds
#: measured on the machine that trains it (``speeds/large.json``; a test checks the plan against it).
LARGE_CAP_HOURS = 20.0
LARGE_WORKERS = 2
#: Large preset: agent-steps of every MPE run, the first whole rollout of 1,992 at or above 500k.
LARGE_MPE_STEPS = 252 * ROLLOUT_AGENT_STEPS["Spread-v0"]  # 501,984
#: Large preset: seeds of every MPE cell. 8 is the aim; with fewer, the cap did not hold 8 at
#: :data:`LARGE_MPE_STEPS` (seeds go down to 6 before the budget goes below 500k).
LARGE_SEEDS = 8
#: Large preset: PPO updates and seeds of every highway run (Roundabout-v0: 200 updates of 176
#: agent-steps).
LARGE_HIGHWAY_UPDATES = 200
LARGE_HIGHWAY_SEEDS = 5
LARGE_ROUNDABOUT_STEPS = LARGE_HIGHWAY_UPDATES * ROLLOUT_AGENT_STEPS["Roundabout-v0"]  # 35,200
#: The models compared in every condition of the large preset: the paper's graph models but EGNN
#: (which E2GN2, alpha = 1, stands for there), and the Blend ablation, the control of the learned score.
LARGE_MODELS: tuple[str, ...] = (*(m for m in GRAPH_MODELS if m != "egnn"), "blend")
# Paper preset: each zoo YAML's n_timesteps, i.e. 2M agent-steps per MPE run (~1,004 updates),
# 1M on Racetrack-v0 (~42 updates of 24,000) and 200k on Roundabout-v0 (~1,136 updates of 176).
# The paper states no budget; these are ours.


def large_preset(seeds: int = LARGE_SEEDS) -> Preset:
    """The large preset with ``seeds`` seeds per MPE cell (:data:`LARGE_SEEDS` in :data:`PRESETS`)."""
    racetrack_runs = len(GRAPH_MODELS) * LARGE_HIGHWAY_SEEDS
    racetrack_steps = LARGE_HIGHWAY_UPDATES * ROLLOUT_AGENT_STEPS["Racetrack-v0"]
    racetrack_hours = (
        racetrack_runs * racetrack_steps / HIGHWAY_THROUGHPUT["Racetrack-v0"]["dummy"] / LARGE_WORKERS / 3600
    )
    return Preset(
        name="large",
        description=(
            f"Every MPE condition x {{PEnGUiN, Blend, E2GN2, GNN}}, {seeds} seeds x {LARGE_MPE_STEPS:,} "
            f"agent-steps; EGNN on Spread-v0 and Tag-v0 and the hand-designed alpha on TagSafety-v0, "
            f"{seeds} seeds each; Roundabout-v0 x {{PEnGUiN, E2GN2, EGNN, GNN}} (the models of the highway "
            f"claim), {LARGE_HIGHWAY_SEEDS} seeds x {LARGE_ROUNDABOUT_STEPS:,} agent-steps ({LARGE_HIGHWAY_UPDATES} updates) with subprocess envs. Trained "
            f"with the default bounded networks and SB3's PPO; meant to fit {LARGE_CAP_HOURS:g} h on "
            f"{LARGE_WORKERS} workers at the planning speeds measured for it; only seed 0's model file of each "
            "cell is kept."
        ),
        envs=MPE_IDS,
        models=LARGE_MODELS,
        seeds=tuple(range(seeds)),
        steps=LARGE_MPE_STEPS,
        hand_alpha_envs=("TagSafety-v0",),
        extra=(
            Grid(("Spread-v0", "Tag-v0"), ("egnn",), tuple(range(seeds)), LARGE_MPE_STEPS),
            Grid(("Roundabout-v0",), GRAPH_MODELS, tuple(range(LARGE_HIGHWAY_SEEDS)), LARGE_ROUNDABOUT_STEPS),
        ),
        vec_envs=HIGHWAY_VEC_ENVS,
        cap_hours=LARGE_CAP_HOURS,
        cap_workers=LARGE_WORKERS,
        keep_models="seed0",
        speeds_file="large.json",
        compare_with="results/medium",
        left_out={
            "Racetrack-v0": (
                f"a PPO update on Racetrack-v0 takes {ROLLOUT_AGENT_STEPS['Racetrack-v0']:,} agent-steps (8 copies x 2 "
                f"vehicles x 1,500 steps), so {LARGE_HIGHWAY_UPDATES} updates, as Roundabout-v0 gets here, are "
                f"{racetrack_steps / 1e6:.1f}M agent-steps per run: {racetrack_hours:.0f} h on {LARGE_WORKERS} "
                f"workers for the {len(GRAPH_MODELS)} models x {LARGE_HIGHWAY_SEEDS} seeds of the highway claim at "
                f"{HIGHWAY_THROUGHPUT['Racetrack-v0']['dummy']:g} agent-steps/s (a run with the machine to itself), "
                f"of a {LARGE_CAP_HOURS:g} h cap. The paper preset trains it."
            )
        },
    )


#: The presets. Those of the committed results folders, and the paper's, train the graph models as
#: the paper's networks (``bounded=False``).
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
        bounded=False,
    ),
    "medium": Preset(
        name="medium",
        description=(
            "Every MPE condition x {PEnGUiN, E2GN2, EGNN, GNN} and the ablations {Blend, RPP}, 5 seeds x "
            f"{MEDIUM_MPE_STEPS:,} agent-steps; the hand-designed alpha on TagSafety-v0 and the SpreadBias-v0 "
            "sweep (bias 0.1, 0.6 for PEnGUiN and E2GN2), 5 seeds each; Racetrack-v0 and Roundabout-v0 x "
            f"{{PEnGUiN, E2GN2, EGNN, GNN}}, 3 seeds x {MEDIUM_HIGHWAY_STEPS['Racetrack-v0']:,} and "
            f"{MEDIUM_HIGHWAY_STEPS['Roundabout-v0']:,} agent-steps (Roundabout-v0 with subprocess envs): "
            f"289 runs, meant to fit {MEDIUM_CAP_HOURS:g} h on {MEDIUM_WORKERS} workers; only seed 0's model "
            "file of each cell is kept."
        ),
        envs=MPE_IDS,
        models=(*GRAPH_MODELS, *ABLATION_MODELS),
        seeds=tuple(range(5)),
        steps=MEDIUM_MPE_STEPS,
        hand_alpha_envs=("TagSafety-v0",),
        sweep=Sweep("SpreadBias-v0", ("penguin", "e2gn2"), (0.0, 0.1, 0.3, 0.6)),
        extra=(Grid(HIGHWAY_IDS, GRAPH_MODELS, (0, 1, 2), MEDIUM_HIGHWAY_STEPS),),
        vec_envs=HIGHWAY_VEC_ENVS,
        cap_hours=MEDIUM_CAP_HOURS,
        cap_workers=MEDIUM_WORKERS,
        keep_models="seed0",
        bounded=False,
    ),
    "large": large_preset(),
    "paper": Preset(
        name="paper",
        description=(
            "The paper's grid: 8 MPE + 2 highway conditions x {PEnGUiN, E2GN2, EGNN, GNN, MLP} and "
            "the ablations {Blend, RPP} x 10 seeds at each zoo YAML's n_timesteps (MPE 2M, "
            "Racetrack-v0 1M, Roundabout-v0 200k agent-steps), plus the hand-designed alpha and the "
            "SpreadBias-v0 sweep: 750 runs, meant for a Ray cluster (--executor ray; --dry-run "
            "prints the estimated time)."
        ),
        envs=MPE_IDS + HIGHWAY_IDS,
        models=(*GRAPH_MODELS, "mlp", *ABLATION_MODELS),
        seeds=tuple(range(10)),
        steps=None,
        hand_alpha_envs=("TagSafety-v0",),
        sweep=Sweep("SpreadBias-v0", ("penguin", "e2gn2"), (0.0, 0.1, 0.3, 0.6)),
        vec_envs=HIGHWAY_VEC_ENVS,
        bounded=False,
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
        bounded=False,
    ),
    "learning-check": Preset(
        name="learning-check",
        description="Spread-v0 and SpreadBias-v0 x {PEnGUiN, E2GN2, GNN, MLP}, 1 seed x 150k agent-steps.",
        envs=("Spread-v0", "SpreadBias-v0"),
        # The paper's models but EGNN, whose alpha = 1 E2GN2 already stands for.
        models=tuple(m for m in (*GRAPH_MODELS, "mlp") if m != "egnn"),
        seeds=(0,),
        steps=150_000,
        bounded=False,
    ),
    "smoke": Preset(
        name="smoke",
        description="Two 200-step runs on Spread-v0 (GNN, MLP): checks that the runner works.",
        envs=("Spread-v0",),
        models=("gnn", "mlp"),
        seeds=(0,),
        steps=200,
        copies=1,
    ),
}


def filtered(
    preset: Preset,
    envs: Iterable[str] | None = None,
    models: Iterable[str] | None = None,
    seeds: Iterable[int] | None = None,
    steps: int | None = None,
    algo: str | None = None,
) -> Preset:
    """A copy of ``preset`` restricted to some envs, models or seeds, or with another budget or algorithm.

    Restricting envs or models also restricts the hand-designed alpha, the sweep and the further
    grids. ``envs`` and ``models`` that the preset lacks are added to its main grid; ``seeds``
    replace the main grid's seeds, and a further grid keeps those of its own seeds among them.
    ``steps`` is the budget of every run; ``algo`` its algorithm (``"ppo"``, SB3's, is the default
    ``""`` of :attr:`Run.algo`).
    """
    changes: dict[str, Any] = {}
    if algo is not None:
        changes["algo"] = "" if algo == "ppo" else algo
    extra = list(preset.extra)
    if envs is not None:
        envs = tuple(envs)
        elsewhere = {e for grid in preset.extra for e in grid.envs}
        changes["envs"] = tuple(e for e in preset.envs if e in envs) + tuple(
            e for e in envs if e not in preset.envs and e not in elsewhere
        )
        changes["hand_alpha_envs"] = tuple(e for e in preset.hand_alpha_envs if e in envs)
        if preset.sweep is not None and preset.sweep.env_id not in envs:
            changes["sweep"] = None
        extra = [replace(grid, envs=tuple(e for e in grid.envs if e in envs)) for grid in extra]
    if models is not None:
        models = tuple(models)
        changes["models"] = models
        if "penguin" not in models:
            changes["hand_alpha_envs"] = ()
        sweep = changes.get("sweep", preset.sweep)
        if sweep is not None:
            kept = tuple(m for m in sweep.models if m in models)
            changes["sweep"] = replace(sweep, models=kept) if kept else None
        extra = [replace(grid, models=tuple(m for m in grid.models if m in models)) for grid in extra]
    if seeds is not None:
        changes["seeds"] = tuple(seeds)
        extra = [replace(grid, seeds=tuple(s for s in grid.seeds if s in changes["seeds"])) for grid in extra]
    if steps is not None:
        changes["steps"] = int(steps)
        extra = [replace(grid, steps=int(steps)) for grid in extra]
    changes["extra"] = tuple(grid for grid in extra if grid.envs and grid.models and grid.seeds)
    return replace(preset, **changes)
