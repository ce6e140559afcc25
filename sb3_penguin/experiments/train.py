"""Train a policy on a registered env from the zoo YAML files (what ``make train`` runs).

Example::

    python -m sb3_penguin.experiments.train --env SpreadBias-v0 --policy penguin --steps 50000 --seed 0

Every run writes, under ``logs/<env>/<policy>/<seed>/`` (a fresh suffix if that exists already):
``model.zip``, ``config.yml`` (the resolved hyperparameters, versions and git commit),
``monitor.csv`` (per-agent episodes), ``progress.csv`` and tensorboard event files.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import os
import time
from pathlib import Path
from typing import Any

import torch as th
import yaml
from torch import nn

from sb3_penguin.experiments.provenance import PACKAGED_CONFIGS, REPOSITORY, run_metadata

#: The rl-zoo YAML files: shipped inside the package by a wheel, else a checkout's ``zoo_configs/``.
CONFIG_DIR = PACKAGED_CONFIGS if PACKAGED_CONFIGS.is_dir() else REPOSITORY / "zoo_configs"
#: The zoo YAML files: the paper's models, the MLP and the two ablations (Blend, RPP).
POLICY_CHOICES = ("penguin", "e2gn2", "egnn", "gnn", "mlp", "blend", "rpp")
#: rl-zoo keys that configure the env or the run rather than the algorithm.
NON_ALGO_KEYS = (
    "n_timesteps",
    "n_envs",
    "policy",
    "vec_env_wrapper",
    "env_wrapper",
    "normalize",
    "env_kwargs",
)


def set_torch_threads(n_threads: int | None = None) -> int:
    """Set torch's intra-op threads deliberately (default ``$OMP_NUM_THREADS`` or 1)."""
    n_threads = n_threads or int(os.environ.get("OMP_NUM_THREADS", "1") or 1)
    th.set_num_threads(n_threads)
    return n_threads


def load_hyperparams(policy: str, env_id: str, config_dir: Path = CONFIG_DIR) -> dict[str, Any]:
    """The rl-zoo YAML entry for ``env_id`` in ``<config_dir>/<policy>.yml``."""
    if policy not in POLICY_CHOICES:
        raise ValueError(f"unknown policy {policy!r}; valid policies are {list(POLICY_CHOICES)}")
    path = config_dir / f"{policy}.yml"
    if not path.is_file():
        raise FileNotFoundError(
            f"no hyperparameter file {path}; the zoo YAML files ship with the package (default "
            f"{CONFIG_DIR}) and live in a clone's zoo_configs/; pass --conf-dir to a folder with {path.name}"
        )
    table = yaml.safe_load(path.read_text())
    if env_id not in table:
        valid = sorted(key for key in table if not key.startswith("."))
        raise ValueError(f"{path} has no entry for {env_id!r}; it has {valid}")
    return dict(table[env_id])


def parse_policy_kwargs(value: str | dict | None) -> dict[str, Any]:
    """rl-zoo's convention: ``policy_kwargs`` may be a string evaluated with ``nn`` and ``th``."""
    if value is None:
        return {}
    if isinstance(value, str):
        return eval(value, {"nn": nn, "th": th, "dict": dict})  # noqa: S307 - rl-zoo's own convention
    return dict(value)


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
) -> Path:
    """Train PPO on ``env_id`` with the YAML hyperparameters of ``policy`` and return the run folder.

    :param steps: total agent-steps (default: the YAML's ``n_timesteps``).
    :param n_envs: env copies (each has one VecEnv slot per agent); default from the YAML.
    :param env_kwargs: keyword arguments of the env (for example a bias of 0.6).
    :param policy_kwargs: merged over the YAML's ``policy_kwargs``.
    :param backend: the simulator (default: the family's ``train_backend``; for the MPE IDs
        ``"batched"``, checked step for step against ``"mpe2"`` in ``tests/test_envs_batched.py``).
    """
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecMonitor

    import penguin_envs
    import sb3_penguin  # noqa: F401 - registers the policy aliases
    from sb3_penguin.callbacks import SymmetryScoreCallback
    from sb3_penguin.policies import GraphActorCriticPolicy

    n_threads = set_torch_threads(threads)
    hyperparams = load_hyperparams(policy, env_id, config_dir)
    total_steps = int(steps if steps is not None else hyperparams["n_timesteps"])
    copies = int(n_envs if n_envs is not None else hyperparams.get("n_envs", 1))
    env_kwargs = {**hyperparams.get("env_kwargs", {}), **(env_kwargs or {})}
    algo_kwargs = {key: value for key, value in hyperparams.items() if key not in NON_ALGO_KEYS}
    algo_kwargs["policy_kwargs"] = {
        **parse_policy_kwargs(algo_kwargs.get("policy_kwargs")),
        **(policy_kwargs or {}),
    }
    policy_name = hyperparams["policy"]
    policy_class = resolve_class(policy_name) if "." in policy_name else policy_name
    if backend is None:
        backend = penguin_envs.family_of(env_id).train_backend

    run_dir = fresh_run_dir(log_root, env_id, policy, seed)
    config = {
        "env_id": env_id,
        "policy": policy,
        "policy_class": policy_name,
        "seed": seed,
        "n_timesteps": total_steps,
        "n_envs": copies,
        "env_kwargs": env_kwargs,
        "backend": backend,
        "algo": "ppo",
        "hyperparams": {k: (repr(v) if k == "policy_kwargs" else v) for k, v in algo_kwargs.items()},
        "torch_threads": n_threads,
        "versions": run_metadata(),
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    (run_dir / "config.yml").write_text(yaml.safe_dump(config, sort_keys=False))

    env = VecMonitor(
        penguin_envs.make_vec_env(env_id, n_envs=copies, seed=seed, backend=backend, **env_kwargs),
        filename=str(run_dir / "monitor.csv"),
    )
    model = PPO(policy_class, env, seed=seed, verbose=verbose, **algo_kwargs)
    model.set_logger(
        configure(str(run_dir), ["stdout", "csv", "tensorboard"] if verbose else ["csv", "tensorboard"])
    )
    callbacks = [SymmetryScoreCallback()] if isinstance(model.policy, GraphActorCriticPolicy) else []
    print(
        f"Training {policy} ({policy_name}) on {env_id} for {total_steps} agent-steps; logging to {run_dir}"
    )
    interrupted = False
    try:
        model.learn(total_steps, callback=CallbackList(callbacks), progress_bar=progress_bar)
    except KeyboardInterrupt:
        interrupted = True
        print("Interrupted: saving the model and logs before exiting.")
    finally:
        model.save(run_dir / "model.zip")
        if model.logger.name_to_value:  # SB3 dumps an update's train/ statistics only at the next rollout
            model.logger.dump(model.num_timesteps)
        model.logger.close()
        env.close()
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
    parser.add_argument("--log-dir", type=Path, default=Path("logs"))
    parser.add_argument("--conf-dir", type=Path, default=CONFIG_DIR)
    parser.add_argument(
        "--threads", type=int, default=None, help="torch threads (default: $OMP_NUM_THREADS or 1)"
    )
    parser.add_argument(
        "--backend", default=None, help="simulator (MPE: batched (default) or mpe2; highway: highway-env)"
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
    )


if __name__ == "__main__":
    main()
