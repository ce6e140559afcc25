"""One run's configuration, resolved once from the command line, the zoo YAML entry and the defaults.

:class:`RunConfig` is what ``make train`` (:mod:`sb3_penguin.experiments.train`) and the
reproduction runner (:mod:`sb3_penguin.experiments.reproduce.runner`) train, and what a run
folder's ``config.yml`` records (:meth:`RunConfig.to_dict`, read back by :meth:`RunConfig.read`).
It resolves in one place the simulator, the env copies, the agents of each copy and the VecEnv
slots (``slots = copies x agents``), and the budget in whole PPO rollouts (:func:`plan_budget`).

Every key of a zoo YAML entry means in ``make train`` what it means in rl-zoo
(``rl_zoo3/exp_manager.py``), or is refused with a message that names it:

- the constructor arguments of the ``--algo`` class go to the constructor, ``policy_kwargs``
  evaluated as rl-zoo does (:func:`parse_policy_kwargs`), and ``policy`` is imported when dotted;
- ``n_timesteps`` is the budget in agent-steps, ``n_envs`` the env copies (rl-zoo's ``gym.make``
  team envs) and ``env_kwargs`` the env keyword arguments;
- ``vec_env_wrapper`` is the list of VecEnv wrappers applied to the copies, in rl-zoo's forms (a
  dotted class, ``{class: kwargs}``, or a list of them). It must begin with
  :class:`~penguin_envs.vec_env.AgentSlotsVecEnv` (its ``flatten`` keyword included): that
  wrapper's one slot per agent is the layout :func:`penguin_envs.make_vec_env` builds, over the
  team envs or with the batched MPE simulator. The wrappers after it are applied in order, above
  the per-agent episode monitor, as rl-zoo applies them above its Monitor;
- ``callback`` lists callbacks in the same forms, each built with its keyword arguments and passed
  to ``learn`` (:class:`penguin_envs.zoo.TeamEvaluation` does nothing without rl-zoo's evaluation,
  in rl-zoo too);
- :data:`UNSUPPORTED_ZOO_KEYS` (``env_wrapper``, ``normalize``, ``frame_stack``,
  ``monitor_kwargs``) are refused unless empty, :data:`COMMAND_LINE_KEYS` (``seed``, ...) always
  (rl-zoo passes them itself), and rl-zoo's schedule strings (``learning_rate: lin_3e-4``) too.
"""

from __future__ import annotations

import argparse
import ast
import difflib
import importlib
import inspect
import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch as th
import yaml
from torch import nn

from sb3_penguin.experiments.provenance import PACKAGED_CONFIGS, REPOSITORY
from sb3_penguin.registry import ZOO_MODELS

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

#: The rl-zoo YAML files: shipped inside the package by a wheel, else a checkout's ``zoo_configs/``.
CONFIG_DIR = PACKAGED_CONFIGS if PACKAGED_CONFIGS.is_dir() else REPOSITORY / "zoo_configs"
#: The zoo YAML files: the paper's models, the MLP and the ablations (:mod:`sb3_penguin.registry`).
POLICY_CHOICES = ZOO_MODELS
#: How the env copies of a run are stepped: ``"dummy"`` in the training process (SB3's
#: ``DummyVecEnv``, or the batched MPE simulator's own VecEnv), ``"subproc"`` one process per copy
#: (SB3's ``SubprocVecEnv``; for envs whose simulator, not the policy, is the bottleneck: highway).
VEC_ENV_CHOICES = ("dummy", "subproc")
#: The algorithms ``--algo`` picks, by name: SB3's PPO, or RLlib's PPO loss (the paper's PPO,
#: :class:`sb3_penguin.ppo.RLlibPPO`). The YAML files hold the hyperparameters of either.
ALGORITHMS: dict[str, str] = {"ppo": "stable_baselines3.PPO", "rllib_ppo": "sb3_penguin.ppo.RLlibPPO"}
#: rl-zoo keys that configure the env or the run rather than the algorithm.
NON_ALGO_KEYS = (
    "n_timesteps",
    "n_envs",
    "policy",
    "vec_env_wrapper",
    "env_wrapper",
    "normalize",
    "env_kwargs",
    "callback",
    "frame_stack",
    "monitor_kwargs",
)
#: rl-zoo keys that ``make train`` refuses unless empty (absent, null, false or ``{}``), with what to do.
UNSUPPORTED_ZOO_KEYS: dict[str, str] = {
    "env_wrapper": "make train does not wrap each team env (the batched MPE simulator has none); "
    "wrap the VecEnv instead (vec_env_wrapper, after penguin_envs.vec_env.AgentSlotsVecEnv) or train "
    "this entry with rl_zoo3.train",
    "normalize": "make train does not apply rl-zoo's VecNormalize nor save its statistics; remove the key "
    "or set it to false, or train this entry with rl_zoo3.train",
    "frame_stack": "make train does not stack frames (rl-zoo's VecFrameStack); remove the key",
    "monitor_kwargs": "make train records each agent's episodes with a VecMonitor, not rl-zoo's Monitor "
    "of each team env; remove the key",
}
#: Constructor arguments that the command line sets: rl-zoo passes them itself, so that the YAML
#: cannot hold them there either (the constructor would get them twice).
COMMAND_LINE_KEYS: dict[str, str] = {
    "seed": "--seed sets it",
    "verbose": "make train sets it (rl-zoo: --verbose)",
    "tensorboard_log": "make train writes tensorboard logs to the run folder (rl-zoo: --tensorboard-log)",
    "device": "rl-zoo sets it from --device",
}
#: Keys whose string values rl-zoo reads as schedules (``lin_3e-4``); ``make train`` takes numbers.
SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf")
#: The VecEnv wrapper that every entry's ``vec_env_wrapper`` begins with: one slot per agent.
AGENT_SLOTS = "penguin_envs.vec_env.AgentSlotsVecEnv"
#: ``config.yml`` keys that record the run rather than its configuration (:meth:`RunConfig.read` skips them).
RECORD_KEYS = (
    "slots",
    "bounds",
    "native_kernel",
    "compute_path",
    "cpu",
    "versions",
    "started",
    "finished",
    "num_timesteps",
    "interrupted",
)
#: A class named in the YAML and its keyword arguments (rl-zoo's ``{class: kwargs}``).
ClassSpec = tuple[str, dict[str, Any]]


def read_yaml(path: Path) -> Any:
    """The parsed YAML file ``path``.

    :raises ValueError: for malformed YAML, naming the file and the line.
    """
    try:
        return yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(error, "problem", None) or str(error)
        context, context_mark = getattr(error, "context", None), getattr(error, "context_mark", None)
        if context and context_mark is not None:
            problem += f" ({context} from line {context_mark.line + 1})"
        raise ValueError(f"{path} is not valid YAML{where}: {problem}") from error


def hyperparams_path(policy: str, config_dir: Path = CONFIG_DIR) -> Path:
    """``<config_dir>/<policy>.yml``.

    :raises ValueError: for a policy not in :data:`POLICY_CHOICES`.
    """
    if policy not in POLICY_CHOICES:
        raise ValueError(f"unknown policy {policy!r}; valid policies are {list(POLICY_CHOICES)}")
    return config_dir / f"{policy}.yml"


def load_hyperparams(policy: str, env_id: str, config_dir: Path = CONFIG_DIR) -> dict[str, Any]:
    """The rl-zoo YAML entry for ``env_id`` in ``<config_dir>/<policy>.yml``.

    :raises ValueError: for an unknown policy, malformed YAML or a file without ``env_id``.
    :raises FileNotFoundError: for a missing file.
    """
    path = hyperparams_path(policy, config_dir)
    if not path.is_file():
        raise FileNotFoundError(
            f"no hyperparameter file {path}; the zoo YAML files ship with the package (default "
            f"{CONFIG_DIR}) and live in a clone's zoo_configs/; pass --conf-dir to a folder with {path.name}"
        )
    table = read_yaml(path)
    if not isinstance(table, dict) or env_id not in table:
        valid = (
            sorted(str(key) for key in table if not str(key).startswith("."))
            if isinstance(table, dict)
            else []
        )
        raise ValueError(f"{path} has no entry for {env_id!r}; it has {valid}")
    return dict(table[env_id])


def unknown_key_error(what: str, key: str, valid: list[str], source: str) -> ValueError:
    """The error for an unknown key: where it is, the closest valid key and all of them."""
    close = difflib.get_close_matches(key, valid, n=1, cutoff=0.0)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return ValueError(f"{source}: unknown {what} {key!r}{hint} Valid keys: {', '.join(sorted(valid))}")


def resolve_class(path: str) -> Any:
    """Import ``package.module.Name``."""
    module, _, name = path.rpartition(".")
    return getattr(importlib.import_module(module), name)


def algorithm_class(algo: str) -> type[BaseAlgorithm]:
    """The algorithm class named ``algo`` in :data:`ALGORITHMS`.

    :raises ValueError: for a name not in :data:`ALGORITHMS`, listing the valid ones.
    """
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algo {algo!r}; valid algos are {list(ALGORITHMS)}")
    return resolve_class(ALGORITHMS[algo])


def algo_keys(algo: str = "ppo") -> list[str]:
    """Every key a zoo YAML entry may hold: the constructor arguments of ``algo``'s class and
    :data:`NON_ALGO_KEYS`."""
    parameters = inspect.signature(algorithm_class(algo).__init__).parameters
    return [name for name in parameters if name not in ("self", "policy", "env")] + list(NON_ALGO_KEYS)


def check_algo_keys(hyperparams: Mapping[str, Any], source: str, algo: str = "ppo") -> None:
    """Check a YAML entry's keys against the constructor of ``algo``'s class (and the rl-zoo keys).

    :param source: where the entry comes from, for the message (file and env ID).
    :raises ValueError: for an unknown key, naming the closest valid one and listing them all.
    """
    valid = algo_keys(algo)
    for key in hyperparams:
        if key not in valid:
            raise unknown_key_error("hyperparameter", str(key), valid, source)


def check_zoo_keys(entry: Mapping[str, Any], source: str) -> None:
    """Refuse the keys of a YAML entry that ``make train`` would not read as rl-zoo does.

    :raises ValueError: for a non-empty key of :data:`UNSUPPORTED_ZOO_KEYS`, a key of
        :data:`COMMAND_LINE_KEYS`, a schedule string, or a ``vec_env_wrapper`` that does not begin
        with :data:`AGENT_SLOTS`; each message names the key and what to write instead.
    """
    for key, remedy in UNSUPPORTED_ZOO_KEYS.items():
        if entry.get(key) not in (None, False, {}):
            raise ValueError(f"{source}: {key}={entry[key]!r} is not supported: {remedy}")
    for key, remedy in COMMAND_LINE_KEYS.items():
        if key in entry:
            raise ValueError(f"{source}: {key} does not belong in the YAML entry: {remedy}; remove the key")
    for key in SCHEDULE_KEYS:
        if isinstance(entry.get(key), str):
            raise ValueError(
                f"{source}: {key}={entry[key]!r} is one of rl-zoo's schedule strings, which make train does "
                f"not read; give {key} as a number"
            )
    from penguin_envs.vec_env import AgentSlotsVecEnv

    wrappers = class_specs(entry.get("vec_env_wrapper"), "vec_env_wrapper", source)
    if not wrappers or import_class(wrappers[0][0], "vec_env_wrapper", source) is not AgentSlotsVecEnv:
        raise ValueError(
            f"{source}: vec_env_wrapper must begin with {AGENT_SLOTS} (got {entry.get('vec_env_wrapper')!r}): "
            "make train steps one VecEnv slot per agent, the layout that wrapper gives the team envs in rl-zoo; "
            f"write vec_env_wrapper: {AGENT_SLOTS}, or a list that begins with it"
        )
    unknown = set(wrappers[0][1]) - {"flatten"}
    if unknown:
        raise ValueError(f"{source}: vec_env_wrapper {AGENT_SLOTS} takes only flatten, got {sorted(unknown)}")


def class_specs(value: Any, key: str, source: str) -> tuple[ClassSpec, ...]:
    """rl-zoo's forms of ``vec_env_wrapper`` and ``callback`` (``rl_zoo3.utils.get_wrapper_class``
    and ``get_callback_list``): a dotted class, ``{class: kwargs}``, or a list of them; null for none.

    :return: ``(dotted class, keyword arguments)`` per entry, in order.
    :raises ValueError: for any other form, naming ``key`` and ``source``.
    """
    if value is None:
        return ()
    specs: list[ClassSpec] = []
    for item in value if isinstance(value, list) else [value]:
        path, kwargs = next(iter(item.items())) if isinstance(item, dict) and len(item) == 1 else (item, {})
        if not isinstance(path, str) or "." not in path or not isinstance(kwargs or {}, dict):
            raise ValueError(
                f"{source}: {key} entries are 'package.module.Class' or {{'package.module.Class': "
                f"{{keyword: value}}}}, or a list of them; got {item!r}"
            )
        specs.append((path, dict(kwargs or {})))
    return tuple(specs)


def zoo_form(specs: tuple[ClassSpec, ...]) -> list[Any]:
    """``specs`` written as rl-zoo's YAML list: a dotted class, or ``{class: kwargs}`` with keywords."""
    return [path if not kwargs else {path: kwargs} for path, kwargs in specs]


def import_class(path: str, key: str, source: str) -> Any:
    """The class ``path`` named by the YAML's ``key``.

    :raises ValueError: if it does not import, naming ``key`` and ``source``.
    """
    try:
        return resolve_class(path)
    except (ImportError, AttributeError, ValueError) as error:
        raise ValueError(f"{source}: {key} {path!r} does not import ({error})") from error


def check_class_specs(specs: tuple[ClassSpec, ...], key: str, source: str, first: int = 0) -> None:
    """Check that each class of ``specs`` (from index ``first``) imports and takes its keyword
    arguments (after the VecEnv that a wrapper wraps, for ``vec_env_wrapper``).

    :raises ValueError: naming the class, ``key`` and ``source``.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    for path, kwargs in specs[first:]:
        cls = import_class(path, key, source)
        if key == "callback" and not (isinstance(cls, type) and issubclass(cls, BaseCallback)):
            raise ValueError(f"{source}: callback {path!r} is not an SB3 BaseCallback")
        try:
            inspect.signature(cls).bind(*([None] if key == "vec_env_wrapper" else []), **kwargs)
        except TypeError as error:
            raise ValueError(f"{source}: {key} {path!r} does not take {kwargs!r} ({error})") from error


def policy_parameters(policy_class: type) -> list[str]:
    """The keyword arguments ``policy_class`` takes: its ``__init__``'s and its bases' up to
    SB3's ``ActorCriticPolicy`` (not the spaces and learning-rate schedule PPO passes itself)."""
    from stable_baselines3.common.policies import ActorCriticPolicy

    # type[Any], not type: the checker reads cls.__init__ on a bare type as an instance's
    classes: list[type[Any]] = [cls for cls in policy_class.__mro__ if "__init__" in vars(cls)]
    if issubclass(policy_class, ActorCriticPolicy):
        classes = [cls for cls in classes if issubclass(cls, ActorCriticPolicy)]
    classes.append(ActorCriticPolicy)
    names: list[str] = []
    for cls in classes:
        for name, parameter in inspect.signature(cls.__init__).parameters.items():
            skip = name in ("self", "observation_space", "action_space", "lr_schedule")
            variadic = parameter.kind in (parameter.VAR_POSITIONAL, parameter.VAR_KEYWORD)
            if not (skip or variadic or name in names):
                names.append(name)
    return names


def check_policy_kwargs(policy_class: type, policy_kwargs: Mapping[str, Any], source: str) -> None:
    """Check ``policy_kwargs`` against the parameters of ``policy_class``.

    :raises ValueError: for an unknown keyword, naming the closest valid one and listing them all.
    """
    valid = policy_parameters(policy_class)
    for key in policy_kwargs:
        if key not in valid:
            raise unknown_key_error(f"policy_kwargs key of {policy_class.__name__}", str(key), valid, source)


def plan_budget(
    *, steps: int, n_steps: int, copies: int, agents: int, fixed_n_steps: bool
) -> tuple[int, int, str]:
    """Round an agent-step budget to whole rollouts, as PPO does.

    PPO stops at the first whole rollout (``n_steps x copies x agents`` agent-steps) at or beyond
    the budget. A budget smaller than one rollout trains one rollout of a smaller ``n_steps``
    (``ceil(steps / (copies x agents))``), unless ``n_steps`` was given explicitly.

    :param fixed_n_steps: ``n_steps`` was asked for explicitly (``--n-steps``): never change it.
    :return: ``(n_steps, total agent-steps, message)``.
    :raises ValueError: for a budget below one rollout of an explicit ``n_steps``, or ``steps < 1``.
    """
    if steps < 1:
        raise ValueError(f"--steps must be a positive number of agent-steps, got {steps}")
    slots = copies * agents
    rollout = n_steps * slots
    layout = f"n_steps {n_steps:,} x {copies:,} {'copy' if copies == 1 else 'copies'} x {agents} agents"
    if steps < rollout:
        if fixed_n_steps:
            raise ValueError(
                f"--steps {steps:,} is smaller than one rollout of {rollout:,} agent-steps ({layout}); "
                f"pass --steps {rollout} or more, or a smaller --n-steps or --n-envs"
            )
        small = math.ceil(steps / slots)
        total = small * slots
        message = (
            f"{steps:,} agent-steps requested < one rollout of {rollout:,} ({layout}); "
            f"training one rollout of n_steps={small:,} = {total:,} agent-steps (--n-steps sets n_steps)"
        )
        return small, total, message
    rollouts = math.ceil(steps / rollout)
    total = rollouts * rollout
    plural = "s" if rollouts > 1 else ""
    message = (
        f"{steps:,} agent-steps requested = {steps / rollout:.2f} rollouts of {rollout:,}; "
        f"training {rollouts} rollout{plural} = {total:,} agent-steps"
    )
    return n_steps, total, message


def parse_policy_kwargs(value: str | Mapping[str, Any] | None) -> dict[str, Any]:
    """rl-zoo's convention: ``policy_kwargs`` may be a string evaluated with ``nn`` and ``th``."""
    if value is None:
        return {}
    if isinstance(value, str):
        return eval(value, {"nn": nn, "th": th, "dict": dict})  # noqa: S307 - rl-zoo's own convention
    return dict(value)


def parse_hyperparams(items: list[str]) -> dict[str, Any]:
    """rl-zoo's ``--hyperparams KEY:VALUE ...``: each value evaluated as Python (``policy_kwargs``
    stays the string that :func:`parse_policy_kwargs` evaluates).

    :raises ValueError: for an item without ``:`` or a value that does not evaluate.
    """
    parsed: dict[str, Any] = {}
    for item in items:
        key, colon, text = item.partition(":")
        if not colon or not key:
            raise ValueError(f"--hyperparams takes KEY:VALUE items, got {item!r}")
        if key == "policy_kwargs":
            parsed[key] = text
            continue
        try:
            parsed[key] = eval(text, {"nn": nn, "th": th, "dict": dict})  # noqa: S307 - rl-zoo's own convention
        except Exception as error:
            raise ValueError(f"--hyperparams {key}: {text!r} is not a Python value ({error})") from error
    return parsed


class DeprecatedOption(argparse.Action):
    """A deprecated spelling of a command-line option, left out of ``--help``: it warns, naming the
    option to use, and stores its value where that option does (``dest``).

    :param replacement: the option to use instead (``"--simulator"``).
    """

    def __init__(self, option_strings: Sequence[str], dest: str, *, replacement: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, default=argparse.SUPPRESS, help=argparse.SUPPRESS, **kwargs)
        self.replacement = replacement

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        # Python's default filters hide a DeprecationWarning raised inside argparse; a command
        # line's user is who must see it
        with warnings.catch_warnings():
            warnings.simplefilter("default", DeprecationWarning)
            warnings.warn(
                f"{option_string} is deprecated; use {self.replacement}", DeprecationWarning, stacklevel=2
            )
        setattr(namespace, self.dest, values)


def yaml_data(value: Any, what: str, source: str) -> Any:
    """``value`` as ``config.yml`` reads it back (tuples become lists), so that a configuration
    equals its own record.

    :raises ValueError: for a value that YAML cannot record, naming ``what`` and ``source``.
    """
    try:
        return yaml.safe_load(yaml.safe_dump(value))
    except yaml.YAMLError as error:
        raise ValueError(
            f"{source}: {what} must be plain data that config.yml can record ({error})"
        ) from error


def import_symmetry_score(policy_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """``policy_kwargs`` with a ``symmetry_score`` given as a dotted path
    (``"penguin_envs.mpe.asymmetries.safety_region_score"``) imported."""
    resolved = dict(policy_kwargs)
    score = resolved.get("symmetry_score")
    if isinstance(score, str) and "." in score:
        resolved["symmetry_score"] = resolve_class(score)
    return resolved


def zoo_entry(
    *, policy: str, env_id: str, algo: str, overrides: Mapping[str, Any], config_dir: Path
) -> tuple[dict[str, Any], str]:
    """The YAML entry of ``env_id`` in ``<config_dir>/<policy>.yml`` with ``overrides`` over it (as
    rl-zoo's ``--hyperparams`` replaces entries), every key checked.

    :return: the entry and where it comes from (file and env ID), for messages.
    :raises ValueError: as :func:`check_algo_keys`, :func:`check_zoo_keys` and
        :func:`check_class_specs` do.
    """
    check_algo_keys(overrides, "the hyperparams argument (--hyperparams)", algo)
    entry = {**load_hyperparams(policy, env_id, config_dir), **overrides}
    source = f"{hyperparams_path(policy, config_dir)} ({env_id})"
    check_algo_keys(entry, source, algo)
    check_zoo_keys(entry, source)
    check_class_specs(
        class_specs(entry.get("vec_env_wrapper"), "vec_env_wrapper", source), "vec_env_wrapper", source, 1
    )
    check_class_specs(class_specs(entry.get("callback"), "callback", source), "callback", source)
    return entry, source


def resolve_policy(
    entry: Mapping[str, Any], policy_kwargs: Mapping[str, Any], algo: str, source: str
) -> tuple[str, dict[str, Any]]:
    """The entry's ``policy`` and its ``policy_kwargs`` with ``policy_kwargs`` over them, checked
    against the policy class (a dotted ``symmetry_score`` must import).

    :raises ValueError: for an unknown policy keyword, naming where it comes from.
    """
    yaml_policy_kwargs = parse_policy_kwargs(entry.get("policy_kwargs"))
    merged = {**yaml_policy_kwargs, **policy_kwargs}
    policy_name = str(entry["policy"])
    policy_class = resolve_class(policy_name) if "." in policy_name else policy_name
    policy_type = (
        policy_class
        if isinstance(policy_class, type)
        else algorithm_class(algo).policy_aliases.get(policy_class)
    )
    if policy_type is not None:
        for key in merged:
            where = source if key in yaml_policy_kwargs else "the policy_kwargs argument"
            check_policy_kwargs(policy_type, {key: None}, where)
    try:
        import_symmetry_score(merged)
    except (ImportError, AttributeError) as error:
        raise ValueError(
            f"{source}: symmetry_score {merged['symmetry_score']!r} does not import ({error})"
        ) from error
    return policy_name, merged


def resolve_layout(
    env_id: str,
    entry: Mapping[str, Any],
    *,
    simulator: str | None,
    vec_env: str,
    copies: int | None,
    env_kwargs: Mapping[str, Any],
    source: str,
) -> tuple[str, int, int, dict[str, Any]]:
    """The simulator, the env copies, the agents of each copy and the env keyword arguments (the
    entry's with ``env_kwargs`` over them) of a run of ``env_id`` with the YAML entry ``entry``.

    :raises ValueError: for an unknown simulator, ``vec_env="subproc"`` with a simulator that steps
        every copy in one process, or fewer than one copy.
    :raises TypeError: for an unknown env keyword argument.
    """
    from penguin_envs import family_of

    family = family_of(env_id)
    simulator = family.train_simulator if simulator is None else simulator
    family.simulator_vec_env(env_id, simulator, vec_env_cls=vec_env == "subproc")
    merged = yaml_data({**entry.get("env_kwargs", {}), **env_kwargs}, "env_kwargs", source)
    copies = int(copies if copies is not None else entry.get("n_envs", 1))
    if copies < 1:
        raise ValueError(f"env copies (--n-envs) must be a positive integer, got {copies}")
    return simulator, copies, family.n_agents(env_id, **merged), merged


def resolve_budget(
    entry: Mapping[str, Any], algo: str, *, steps: int, n_steps: int | None, copies: int, agents: int
) -> tuple[dict[str, Any], int, str]:
    """The algorithm's keyword arguments of a YAML entry (but ``policy_kwargs``) with the ``n_steps``
    of the rollouts that train ``steps`` agent-steps (:func:`plan_budget`).

    :param n_steps: PPO's steps per slot and rollout, never changed to fit the budget (default: the
        entry's, else the algorithm's default, made smaller for a budget below one rollout).
    :return: the keyword arguments, the agent-steps planned and how ``steps`` rounds to them, in words.
    """
    algo_kwargs = {key: value for key, value in entry.items() if key not in (*NON_ALGO_KEYS, "policy_kwargs")}
    default = inspect.signature(algorithm_class(algo).__init__).parameters["n_steps"].default
    rollout_n_steps, planned, budget = plan_budget(
        steps=steps,
        n_steps=int(n_steps if n_steps is not None else algo_kwargs.get("n_steps", default)),
        copies=copies,
        agents=agents,
        fixed_n_steps=n_steps is not None,
    )
    return {**algo_kwargs, "n_steps": rollout_n_steps}, planned, budget


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """Everything one training run is built from, resolved by :meth:`resolve`.

    :param env_id: the Gymnasium ID.
    :param policy: the model: its zoo YAML file (:data:`POLICY_CHOICES`).
    :param policy_class: the YAML's ``policy`` (an alias or a dotted class).
    :param algo: the algorithm (:data:`ALGORITHMS`).
    :param seed: the training seed.
    :param steps: the agent-steps asked for.
    :param planned_steps: the agent-steps trained: whole rollouts (:func:`plan_budget`).
    :param budget: how ``steps`` rounds to ``planned_steps``, in words.
    :param simulator: what simulates the env (see :class:`penguin_envs.families.EnvFamily`).
    :param copies: the env copies.
    :param agents: the learning agents of each copy.
    :param vec_env: how the copies are stepped (:data:`VEC_ENV_CHOICES`).
    :param env_kwargs: the env keyword arguments: the YAML's with the caller's over them.
    :param hyperparams: the algorithm's constructor arguments but ``policy_kwargs``, ``n_steps``
        that of the planned rollouts.
    :param policy_kwargs: the policy's keyword arguments: the YAML's with the caller's over them;
        a dotted ``symmetry_score`` is imported when the model is built.
    :param vec_env_wrapper: the YAML's VecEnv wrappers, :data:`AGENT_SLOTS` first.
    :param callback: the YAML's callbacks.
    :param threads: torch's intra-op threads.
    """

    env_id: str
    policy: str
    policy_class: str
    algo: str
    seed: int
    steps: int
    planned_steps: int
    budget: str
    simulator: str
    copies: int
    agents: int
    vec_env: str
    env_kwargs: dict[str, Any]
    hyperparams: dict[str, Any]
    policy_kwargs: dict[str, Any]
    vec_env_wrapper: tuple[ClassSpec, ...]
    callback: tuple[ClassSpec, ...]
    threads: int

    @property
    def slots(self) -> int:
        """The VecEnv slots: one per agent per copy, ``copies x agents``."""
        return self.copies * self.agents

    @property
    def flatten(self) -> bool:
        """Whether each agent's graph is one flat vector (:data:`AGENT_SLOTS`'s ``flatten``)."""
        return bool(self.vec_env_wrapper[0][1].get("flatten", False))

    @classmethod
    def resolve(
        cls,
        *,
        env_id: str,
        policy: str,
        steps: int | None = None,
        seed: int = 0,
        copies: int | None = None,
        simulator: str | None = None,
        n_steps: int | None = None,
        vec_env: str = "dummy",
        algo: str = "ppo",
        env_kwargs: Mapping[str, Any] | None = None,
        policy_kwargs: Mapping[str, Any] | None = None,
        hyperparams: Mapping[str, Any] | None = None,
        threads: int | None = None,
        config_dir: Path = CONFIG_DIR,
    ) -> RunConfig:
        """The run of ``policy`` on ``env_id``: the YAML entry of ``env_id`` in
        ``<config_dir>/<policy>.yml`` with the arguments over it, all checked before anything is
        built, the env ID first. The arguments left out come from the YAML (``steps``: its
        ``n_timesteps``, ``copies``: its ``n_envs``, ``n_steps``), ``simulator`` from the family's
        ``train_simulator`` (for MPE ``"batched"``, checked step for step against ``"mpe2"`` in
        ``tests/test_envs_batched.py``) and ``threads`` from ``$OMP_NUM_THREADS`` (else 1).

        :param n_steps: PPO's steps per slot and rollout; never changed to fit the budget when given.
        :param env_kwargs: over the YAML's ``env_kwargs``.
        :param policy_kwargs: over the YAML's ``policy_kwargs``.
        :param hyperparams: entries that replace the YAML entry's, as rl-zoo's ``--hyperparams`` does.
        :raises ValueError: for an unknown env ID, algo, policy, hyperparameter, policy keyword or
            simulator, a key that ``make train`` refuses (module docstring), malformed YAML, or a
            budget below one rollout of an explicit ``n_steps``.
        """
        from penguin_envs import family_of

        family_of(env_id)  # an unknown ID is named before any YAML is read
        if vec_env not in VEC_ENV_CHOICES:
            raise ValueError(f"vec_env must be one of {VEC_ENV_CHOICES}, got {vec_env!r}")
        entry, source = zoo_entry(
            policy=policy, env_id=env_id, algo=algo, overrides=hyperparams or {}, config_dir=config_dir
        )
        policy_class, merged_policy_kwargs = resolve_policy(entry, policy_kwargs or {}, algo, source)
        simulator, copies, agents, merged_env_kwargs = resolve_layout(
            env_id,
            entry,
            simulator=simulator,
            vec_env=vec_env,
            copies=copies,
            env_kwargs=env_kwargs or {},
            source=source,
        )
        requested = int(steps if steps is not None else entry["n_timesteps"])
        algo_kwargs, planned, budget = resolve_budget(
            entry, algo, steps=requested, n_steps=n_steps, copies=copies, agents=agents
        )
        return cls(
            env_id=env_id,
            policy=policy,
            policy_class=policy_class,
            algo=algo,
            seed=int(seed),
            steps=requested,
            planned_steps=planned,
            budget=budget,
            simulator=simulator,
            copies=copies,
            agents=agents,
            vec_env=vec_env,
            env_kwargs=merged_env_kwargs,
            hyperparams=yaml_data(algo_kwargs, "hyperparams", source),
            policy_kwargs=merged_policy_kwargs,
            vec_env_wrapper=class_specs(entry.get("vec_env_wrapper"), "vec_env_wrapper", source),
            callback=class_specs(entry.get("callback"), "callback", source),
            threads=threads or int(os.environ.get("OMP_NUM_THREADS", "1") or 1),
        )

    def to_dict(self) -> dict[str, Any]:
        """The ``config.yml`` record: :data:`CONFIG_KEYS` (``policy_kwargs`` as its repr inside
        ``hyperparams``) and ``slots``; YAML data throughout."""
        record: dict[str, Any] = {}
        for name, key in CONFIG_KEYS.items():
            value = getattr(self, name)
            if name in ("vec_env_wrapper", "callback"):
                value = zoo_form(value)
            elif name == "hyperparams":
                value = {**value, "policy_kwargs": repr(self.policy_kwargs)}
            record[key] = value
            if name == "agents":
                record["slots"] = self.slots
        return record

    @classmethod
    def from_dict(cls, record: Mapping[str, Any], source: str = "config.yml") -> RunConfig:
        """The configuration that :meth:`to_dict` recorded as ``record``.

        :param record: the ``config.yml`` entries; a key of :data:`RECORDED_ALIASES` reads as its field's.
        :param source: where ``record`` comes from, for messages.
        :raises ValueError: for a record without every key of :data:`CONFIG_KEYS` (one of an older
            ``train.py``: its keys read as before with ``yaml.safe_load``), with keys it does not
            know, with ``slots`` other than ``n_envs x agents``, or with ``policy_kwargs`` that
            are not Python literals (a function's repr, say).
        """
        record = {RECORDED_ALIASES.get(key, key): value for key, value in record.items()}
        missing = [key for key in CONFIG_KEYS.values() if key not in record]
        if missing:
            raise ValueError(
                f"{source} has no {', '.join(missing)}: an older train.py wrote it, which recorded no "
                "agent count, YAML wrappers or callbacks; yaml.safe_load reads its other keys"
            )
        unknown = sorted(set(record) - set(CONFIG_KEYS.values()) - set(RECORD_KEYS))
        if unknown:
            raise ValueError(f"{source} has keys that a run configuration does not know: {unknown}")
        values = {name: record[key] for name, key in CONFIG_KEYS.items()}
        values["hyperparams"] = dict(values["hyperparams"])
        recorded_policy_kwargs = values["hyperparams"].pop("policy_kwargs", "{}")
        try:
            values["policy_kwargs"] = ast.literal_eval(recorded_policy_kwargs)
        except (ValueError, SyntaxError) as error:
            raise ValueError(
                f"{source}: policy_kwargs {recorded_policy_kwargs} hold objects that config.yml records only "
                f"as their repr; resolve the run again instead ({error})"
            ) from error
        for name in ("vec_env_wrapper", "callback"):
            values[name] = class_specs(values[name], name, source)
        config = cls(**values)
        if record.get("slots", config.slots) != config.slots:
            raise ValueError(
                f"{source}: slots {record['slots']} != n_envs {config.copies} x agents {config.agents}"
            )
        return config

    @classmethod
    def read(cls, path: Path) -> RunConfig:
        """The configuration recorded in the ``config.yml`` at ``path`` (see :meth:`from_dict`)."""
        return cls.from_dict(read_yaml(path) or {}, str(path))

    def write(self, path: Path, **record: Any) -> None:
        """Write :meth:`to_dict` and the run's ``record`` entries (versions, times) to ``path``."""
        path.write_text(yaml.safe_dump({**self.to_dict(), **record}, sort_keys=False))

    def model_policy_kwargs(self) -> dict[str, Any]:
        """:attr:`policy_kwargs` as the policy takes them (a dotted ``symmetry_score`` imported)."""
        return import_symmetry_score(self.policy_kwargs)


#: ``config.yml``'s key of each recorded field of :class:`RunConfig` (``policy_kwargs`` is inside
#: ``hyperparams``); the copies are rl-zoo's ``n_envs``, the budget its ``n_timesteps``.
CONFIG_KEYS: dict[str, str] = {
    "env_id": "env_id",
    "policy": "policy",
    "policy_class": "policy_class",
    "seed": "seed",
    "steps": "n_timesteps",
    "planned_steps": "planned_timesteps",
    "budget": "budget",
    "copies": "n_envs",
    "agents": "agents",
    "env_kwargs": "env_kwargs",
    "simulator": "simulator",
    "vec_env": "vec_env",
    "vec_env_wrapper": "vec_env_wrapper",
    "callback": "callback",
    "algo": "algo",
    "hyperparams": "hyperparams",
    "threads": "torch_threads",
}
#: ``config.yml`` keys that older runs record for a field of :data:`CONFIG_KEYS` (the committed
#: results hold them), read as that field's key.
RECORDED_ALIASES: dict[str, str] = {"backend": "simulator"}
