"""Train a policy on a registered env from the zoo YAML files (what ``make train`` runs).

Example::

    python -m sb3_penguin.experiments.train --env SpreadBias-v0 --policy penguin --steps 50000 --seed 0

Every run writes, under ``logs/<env>/<policy>/<seed>/`` (a fresh suffix if that exists already):
``model.zip``, ``config.yml`` (the resolved hyperparameters, versions and git commit),
``monitor.csv`` (per-agent episodes), ``progress.csv`` and tensorboard event files.

PPO trains whole rollouts (``n_steps x copies x agents`` agent-steps), so ``--steps`` is rounded
up to whole rollouts (printed before training); a budget below one rollout trains one rollout
of a smaller ``n_steps`` unless ``--n-steps`` fixes it. ``--algo rllib_ppo`` trains with RLlib's
PPO loss (:class:`sb3_penguin.ppo.RLlibPPO`, the paper's PPO) instead of SB3's. The env ID, the
YAML and every hyperparameter and policy keyword are checked before anything is built or written.
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import importlib.metadata
import inspect
import math
import os
import shutil
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch as th
import yaml
from torch import nn

from sb3_penguin import edge_kernel
from sb3_penguin.experiments.provenance import PACKAGED_CONFIGS, REPOSITORY, run_metadata
from sb3_penguin.registry import ZOO_MODELS

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

#: The rl-zoo YAML files: shipped inside the package by a wheel, else a checkout's ``zoo_configs/``.
CONFIG_DIR = PACKAGED_CONFIGS if PACKAGED_CONFIGS.is_dir() else REPOSITORY / "zoo_configs"
#: The zoo YAML files: the paper's models, the MLP and the ablations (:mod:`sb3_penguin.registry`).
POLICY_CHOICES = ZOO_MODELS
#: How the env copies of a run are stepped: ``"dummy"`` in the training process (SB3's
#: ``DummyVecEnv``, or the MPE batched backend's own VecEnv), ``"subproc"`` one process per copy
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


def set_torch_threads(n_threads: int | None = None) -> int:
    """Set torch's intra-op threads deliberately (default ``$OMP_NUM_THREADS`` or 1)."""
    n_threads = n_threads or int(os.environ.get("OMP_NUM_THREADS", "1") or 1)
    th.set_num_threads(n_threads)
    return n_threads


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


def check_algo_keys(hyperparams: dict[str, Any], source: str, algo: str = "ppo") -> None:
    """Check a YAML entry's keys against the constructor of ``algo``'s class (and the rl-zoo keys).

    :param source: where the entry comes from, for the message (file and env ID).
    :raises ValueError: for an unknown key, naming the closest valid one and listing them all.
    """
    valid = algo_keys(algo)
    for key in hyperparams:
        if key not in valid:
            raise unknown_key_error("hyperparameter", str(key), valid, source)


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


def check_policy_kwargs(policy_class: type, policy_kwargs: dict[str, Any], source: str) -> None:
    """Check ``policy_kwargs`` against the parameters of ``policy_class``.

    :raises ValueError: for an unknown keyword, naming the closest valid one and listing them all.
    """
    valid = policy_parameters(policy_class)
    for key in policy_kwargs:
        if key not in valid:
            raise unknown_key_error(f"policy_kwargs key of {policy_class.__name__}", str(key), valid, source)


def plan_budget(
    steps: int, n_steps: int, n_slots: int, n_agents: int, fixed_n_steps: bool
) -> tuple[int, int, str]:
    """Round an agent-step budget to whole rollouts, as PPO does.

    PPO stops at the first whole rollout (``n_steps x n_slots`` agent-steps) at or beyond the
    budget. A budget smaller than one rollout trains one rollout of a smaller ``n_steps``
    (``ceil(steps / n_slots)``), unless ``n_steps`` was given explicitly.

    :param n_slots: VecEnv slots (copies x agents).
    :param fixed_n_steps: ``n_steps`` was asked for explicitly (``--n-steps``): never change it.
    :return: ``(n_steps, total agent-steps, message)``.
    :raises ValueError: for a budget below one rollout of an explicit ``n_steps``, or ``steps < 1``.
    """
    if steps < 1:
        raise ValueError(f"--steps must be a positive number of agent-steps, got {steps}")
    rollout = n_steps * n_slots
    copies = n_slots // n_agents
    layout = f"n_steps {n_steps:,} x {copies:,} {'copy' if copies == 1 else 'copies'} x {n_agents} agents"
    if steps < rollout:
        if fixed_n_steps:
            raise ValueError(
                f"--steps {steps:,} is smaller than one rollout of {rollout:,} agent-steps ({layout}); "
                f"pass --steps {rollout} or more, or a smaller --n-steps or --n-envs"
            )
        small = math.ceil(steps / n_slots)
        total = small * n_slots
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


def parse_policy_kwargs(value: str | dict | None) -> dict[str, Any]:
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


def resolve_class(path: str) -> Any:
    """Import ``package.module.Name``."""
    module, _, name = path.rpartition(".")
    return getattr(importlib.import_module(module), name)


def fresh_run_dir(root: Path, env_id: str, policy: str, seed: int) -> Path:
    """``root/env/policy/seed``, or ``seed_2``, ``seed_3``... so that no run is ever overwritten."""
    base = root / env_id / policy
    candidate, index = base / str(seed), 1
    while candidate.exists():
        index += 1
        candidate = base / f"{seed}_{index}"
    candidate.mkdir(parents=True)
    return candidate


def remove_empty_parents(path: Path, stop: Path) -> None:
    """Remove ``path`` and the folders above it while they are empty, below ``stop`` only.

    ``os.rmdir`` removes only empty folders, so nothing with content can be lost here.
    """
    while path != stop and stop in path.parents:
        try:
            path.rmdir()
        except OSError:
            return
        path = path.parent


def discard_run_dir(run_dir: Path, root: Path) -> None:
    """Remove ``run_dir`` and the folders above it that it leaves empty, up to ``root``."""
    shutil.rmtree(run_dir, ignore_errors=True)
    remove_empty_parents(run_dir.parent, root)


def close_vec_env(env: Any) -> None:
    """Close a VecEnv; subprocess envs that a Ctrl-C already ended are not an error (the run is saved)."""
    try:
        env.close()
    except (EOFError, OSError):  # BrokenPipeError, ConnectionResetError: the env processes are gone
        pass


def train(
    env_id: str = "SpreadBias-v0",
    policy: str = "penguin",
    steps: int | None = None,
    seed: int = 0,
    n_envs: int | None = None,
    log_root: Path = Path("logs"),
    config_dir: Path = CONFIG_DIR,
    env_kwargs: dict[str, Any] | None = None,
    policy_kwargs: dict[str, Any] | None = None,
    progress_bar: bool = True,
    verbose: int = 1,
    threads: int | None = None,
    backend: str | None = None,
    n_steps: int | None = None,
    vec_env: str = "dummy",
    *,
    algo: str = "ppo",
    hyperparams: dict[str, Any] | None = None,
) -> Path:
    """Train PPO on ``env_id`` with the YAML hyperparameters of ``policy`` and return the run folder.

    The budget is rounded up to whole rollouts (``n_steps x copies x agents`` agent-steps), and
    a budget below one rollout trains one rollout of a smaller ``n_steps`` (see
    :func:`plan_budget`); the rounding is printed before training. The run folder is made only
    once the model is built, and removed again if training fails before its first update.

    :param steps: total agent-steps (default: the YAML's ``n_timesteps``).
    :param n_envs: env copies (each has one VecEnv slot per agent); default from the YAML.
    :param env_kwargs: keyword arguments of the env (for example a bias of 0.6).
    :param policy_kwargs: merged over the YAML's ``policy_kwargs``.
    :param backend: the simulator (default: the family's ``train_backend``; for the MPE IDs
        ``"batched"``, checked step for step against ``"mpe2"`` in ``tests/test_envs_batched.py``).
    :param n_steps: PPO's steps per slot and rollout (default: the YAML's); never changed to fit
        the budget when given.
    :param vec_env: ``"dummy"`` (the copies step in this process) or ``"subproc"`` (one process per
        copy, SB3's ``SubprocVecEnv``; not for the MPE batched backend, which steps every copy at once).
    :param algo: a name in :data:`ALGORITHMS`: ``"ppo"`` (SB3's PPO) or ``"rllib_ppo"`` (RLlib's
        PPO loss, :class:`sb3_penguin.ppo.RLlibPPO`); recorded in ``config.yml``.
    :param hyperparams: entries that replace the YAML entry's, as rl-zoo's ``--hyperparams`` does
        (``{"policy_kwargs": "dict(action_bound=3.0)"}`` replaces the YAML's ``policy_kwargs``);
        checked like the YAML's.
    :raises ValueError: for an unknown env ID (checked first), algo, policy, hyperparameter or
        policy keyword, malformed YAML, or a budget below one rollout of an explicit ``n_steps``.
    """
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.monitor import ResultsWriter
    from stable_baselines3.common.vec_env import VecMonitor

    import penguin_envs
    import sb3_penguin  # noqa: F401 - registers the policy aliases
    from sb3_penguin.callbacks import SymmetryScoreCallback
    from sb3_penguin.policies import GraphActorCriticPolicy

    family = penguin_envs.family_of(env_id)  # an unknown ID is named before any YAML is read
    if vec_env not in VEC_ENV_CHOICES:
        raise ValueError(f"vec_env must be one of {VEC_ENV_CHOICES}, got {vec_env!r}")
    algo_class = algorithm_class(algo)
    n_threads = set_torch_threads(threads)
    overrides = dict(hyperparams or {})
    check_algo_keys(overrides, "the hyperparams argument (--hyperparams)", algo)
    hyperparams = {**load_hyperparams(policy, env_id, config_dir), **overrides}
    source = f"{hyperparams_path(policy, config_dir)} ({env_id})"
    check_algo_keys(hyperparams, source, algo)
    requested_steps = int(steps if steps is not None else hyperparams["n_timesteps"])
    copies = int(n_envs if n_envs is not None else hyperparams.get("n_envs", 1))
    env_kwargs = {**hyperparams.get("env_kwargs", {}), **(env_kwargs or {})}
    algo_kwargs = {key: value for key, value in hyperparams.items() if key not in NON_ALGO_KEYS}
    yaml_policy_kwargs = parse_policy_kwargs(algo_kwargs.get("policy_kwargs"))
    algo_kwargs["policy_kwargs"] = {**yaml_policy_kwargs, **(policy_kwargs or {})}
    policy_name = hyperparams["policy"]
    policy_class = resolve_class(policy_name) if "." in policy_name else policy_name
    policy_type = (
        policy_class if isinstance(policy_class, type) else algo_class.policy_aliases.get(policy_class)
    )
    if policy_type is not None:
        for key in algo_kwargs["policy_kwargs"]:
            where = source if key in yaml_policy_kwargs else "the policy_kwargs argument"
            check_policy_kwargs(policy_type, {key: None}, where)
    if backend is None:
        backend = family.train_backend

    vec_env_options: dict[str, Any] = {}
    if vec_env == "subproc":
        from stable_baselines3.common.vec_env import SubprocVecEnv

        if family.backends.get(backend) is not None:
            raise ValueError(
                f"vec_env='subproc' does not apply to {env_id}'s backend {backend!r}, which steps every copy "
                "in one process; use vec_env='dummy'"
            )
        vec_env_options = {"vec_env_cls": SubprocVecEnv}
    venv = penguin_envs.make_vec_env(
        env_id, n_envs=copies, seed=seed, backend=backend, **vec_env_options, **env_kwargs
    )
    try:
        yaml_n_steps = int(
            algo_kwargs.get("n_steps", inspect.signature(algo_class.__init__).parameters["n_steps"].default)
        )
        rollout_steps, total_steps, budget = plan_budget(
            requested_steps,
            int(n_steps) if n_steps is not None else yaml_n_steps,
            venv.num_envs,
            venv.num_envs // copies,
            fixed_n_steps=n_steps is not None,
        )
        algo_kwargs["n_steps"] = rollout_steps
        env = VecMonitor(venv)
        model = algo_class(policy_class, env, seed=seed, verbose=verbose, **algo_kwargs)
    except BaseException:
        venv.close()
        raise

    run_dir = fresh_run_dir(log_root, env_id, policy, seed)
    config = {
        "env_id": env_id,
        "policy": policy,
        "policy_class": policy_name,
        "seed": seed,
        "n_timesteps": requested_steps,
        "planned_timesteps": total_steps,
        "n_envs": copies,
        "env_kwargs": env_kwargs,
        "backend": backend,
        "vec_env": vec_env,
        "algo": algo,
        "hyperparams": {k: (repr(v) if k == "policy_kwargs" else v) for k, v in algo_kwargs.items()},
        "torch_threads": n_threads,
        # the native kernel or PyTorch's layers: the same function, at different speeds
        "native_kernel": edge_kernel.native_available(),
        "versions": run_metadata(),
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    try:
        (run_dir / "config.yml").write_text(yaml.safe_dump(config, sort_keys=False))
        # VecMonitor reads the ID from ``venv.spec``, which a VecEnv of several copies lacks.
        env.results_writer = ResultsWriter(
            str(run_dir / "monitor.csv"),
            header={"t_start": env.t_start, "env_id": env_id},
            extra_keys=env.info_keywords,
        )
        model.set_logger(
            configure(str(run_dir), ["stdout", "csv", "tensorboard"] if verbose else ["csv", "tensorboard"])
        )
        callbacks: list[BaseCallback] = (
            [SymmetryScoreCallback()] if isinstance(model.policy, GraphActorCriticPolicy) else []
        )
    except BaseException:
        env.close()
        discard_run_dir(run_dir, log_root)
        raise
    print(budget)
    print(
        f"Training {policy} ({policy_name}) with {algo} on {env_id} for {total_steps:,} agent-steps; "
        f"logging to {run_dir}"
    )
    interrupted = failed_early = False
    try:
        model.learn(total_steps, callback=CallbackList(callbacks), progress_bar=progress_bar)
    except KeyboardInterrupt:
        interrupted = True
        print("Interrupted: saving the model and logs before exiting.")
    except Exception:
        failed_early = model._n_updates == 0
        raise
    finally:
        if failed_early:  # nothing learnt: leave no run folder behind
            model.logger.close()
            close_vec_env(env)
            discard_run_dir(run_dir, log_root)
        else:
            model.save(run_dir / "model.zip")
            if model.logger.name_to_value:  # SB3 dumps an update's train/ statistics only at the next rollout
                model.logger.dump(model.num_timesteps)
            model.logger.close()
            close_vec_env(env)
            config["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
            config["num_timesteps"] = int(model.num_timesteps)
            config["interrupted"] = interrupted
            (run_dir / "config.yml").write_text(yaml.safe_dump(config, sort_keys=False))
    print(f"Saved model, config, monitor and tensorboard logs to {run_dir}")
    if interrupted:
        raise SystemExit(130)
    return run_dir


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description="Train a graph policy with PPO from the zoo YAML files.")
    parser.add_argument("--env", default="SpreadBias-v0", help="a registered Gymnasium ID")
    parser.add_argument("--policy", default="penguin", choices=POLICY_CHOICES)
    parser.add_argument("--steps", type=int, default=None, help="agent-steps (default: YAML n_timesteps)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-envs", type=int, default=None, help="env copies (default: YAML n_envs)")
    parser.add_argument(
        "--n-steps",
        type=int,
        default=None,
        help="PPO steps per slot and rollout (default: YAML n_steps, made smaller for a budget below one rollout)",
    )
    parser.add_argument("--log-dir", type=Path, default=Path("logs"))
    parser.add_argument("--conf-dir", type=Path, default=CONFIG_DIR)
    parser.add_argument(
        "--threads", type=int, default=None, help="torch threads (default: $OMP_NUM_THREADS or 1)"
    )
    parser.add_argument(
        "--backend", default=None, help="simulator (MPE: batched (default) or mpe2; highway: highway-env)"
    )
    parser.add_argument(
        "--vec-env",
        default="dummy",
        choices=VEC_ENV_CHOICES,
        help="dummy: the copies step in this process; subproc: one process per copy (highway)",
    )
    parser.add_argument(
        "--algo",
        default="ppo",
        choices=list(ALGORITHMS),
        help="ppo: SB3's PPO; rllib_ppo: RLlib's PPO loss, the paper's (sb3_penguin.ppo.RLlibPPO)",
    )
    parser.add_argument(
        "--hyperparams",
        nargs="+",
        default=[],
        metavar="KEY:VALUE",
        help='replace YAML entries, as rl-zoo does: --hyperparams policy_kwargs:"dict(action_bound=3.0)" kl_coeff:0.3',
    )
    parser.add_argument("--no-progress-bar", action="store_true")
    args = parser.parse_args(argv)
    train(
        args.env,
        args.policy,
        args.steps,
        args.seed,
        args.n_envs,
        args.log_dir,
        args.conf_dir,
        progress_bar=not args.no_progress_bar,
        threads=args.threads,
        backend=args.backend,
        n_steps=args.n_steps,
        vec_env=args.vec_env,
        algo=args.algo,
        hyperparams=parse_hyperparams(args.hyperparams),
    )


if __name__ == "__main__":
    main()
