"""Train a policy on a registered env from the zoo YAML files (what ``make train`` runs).

Example::

    python -m sb3_penguin.train --env SpreadBias-v0 --policy penguin --steps 50000 --seed 0

Every run writes, under ``logs/<env>/<policy>/<seed>/`` (a fresh suffix if that exists already):
``model.zip``, ``config.yml`` (the resolved hyperparameters, versions and git commit),
``monitor.csv`` (per-agent episodes), ``progress.csv`` and tensorboard event files.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import importlib.metadata
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import torch as th
import yaml
from torch import nn

_PACKAGED_CONFIGS = Path(__file__).resolve().parent / "zoo_configs"
#: The rl-zoo YAML files: shipped inside the package by a wheel, else a checkout's ``zoo_configs/``.
CONFIG_DIR = (
    _PACKAGED_CONFIGS
    if _PACKAGED_CONFIGS.is_dir()
    else Path(__file__).resolve().parent.parent / "zoo_configs"
)
POLICY_CHOICES = ("penguin", "e2gn2", "egnn", "gnn", "mlp")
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


def resolve_policy_kwargs(value: str | dict | None) -> dict[str, Any]:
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


def git_commit() -> str:
    """The current git commit of the project (``unknown`` outside a checkout)."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True, text=True, timeout=5
        )
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


#: The commit when this module was imported: a long-lived worker runs the code it imported, even
#: if HEAD moves on later, so this, not HEAD at each run's start, is the code a run used.
IMPORTED_AT_COMMIT = git_commit()


#: Distributions whose versions every run records (``config.yml`` -> ``versions``).
RECORDED_PACKAGES = (
    "mpe2",
    "pettingzoo",
    "highway-env",
    "supersuit",
    "numpy",
    "stable-baselines3",
    "gymnasium",
    "torch",
)
#: The committed lock, present in a checkout (an installed wheel has none).
LOCK_FILE = Path(__file__).resolve().parent.parent / "requirements" / "lock.txt"


def locked_versions(lock_file: Path = LOCK_FILE) -> dict[str, str]:
    """``{distribution: version}`` of the ``name==version`` lines of a lock file (names normalised)."""
    pins = {}
    for line in lock_file.read_text().splitlines():
        name, sep, pinned = line.partition("==")
        if sep and not line.startswith((" ", "#")):
            pins[normalize_name(name)] = pinned.strip()
    return pins


def normalize_name(name: str) -> str:
    """A distribution name in PEP 503 form: ``Stable_Baselines3`` -> ``stable-baselines3``."""
    return re.sub(r"[-_.]+", "-", name).lower()


def lock_record(lock_file: Path = LOCK_FILE) -> dict[str, Any]:
    """The lock's SHA-256 and the recorded packages whose installed version differs from it."""
    if not lock_file.is_file():
        return {"lock_sha256": None, "lock_note": f"no lock at {lock_file} (installed outside a checkout)"}
    pins = locked_versions(lock_file)
    differ = {}
    for name in RECORDED_PACKAGES:
        installed, locked = package_version(name), pins.get(name)
        if locked is None or release_of(installed) != release_of(locked):
            differ[name] = {"installed": installed, "locked": locked}
    return {"lock_sha256": hashlib.sha256(lock_file.read_bytes()).hexdigest(), "differs_from_lock": differ}


def release_of(text: str | None) -> str | None:
    """A version without its local label: ``2.13.0+cpu`` -> ``2.13.0``."""
    return None if text is None else text.split("+")[0]


def package_version(name: str) -> str | None:
    """The installed version of distribution ``name``, or None (read without importing it)."""
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def run_metadata() -> dict[str, Any]:
    """Package versions, the lock's hash, platform and git commit, stored with every run."""
    import sb3_penguin

    return {
        "sb3_penguin": sb3_penguin.__version__,
        **{normalize_name(name).replace("-", "_"): package_version(name) for name in RECORDED_PACKAGES},
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "git_commit": IMPORTED_AT_COMMIT,
        **lock_record(),
    }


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
    :param backend: ``"batched"`` (default for MPE IDs: bit-for-bit equal to mpe2 in
        ``tests/test_envs_batched.py`` and far faster) or ``"mpe2"`` (the reference).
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
        **resolve_policy_kwargs(algo_kwargs.get("policy_kwargs")),
        **(policy_kwargs or {}),
    }
    policy_name = hyperparams["policy"]
    policy_class = resolve_class(policy_name) if "." in policy_name else policy_name
    if backend is None:
        backend = "batched" if env_id in penguin_envs.ENV_IDS else "mpe2"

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
        "--backend", choices=("batched", "mpe2"), default=None, help="MPE simulator (default batched)"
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
