"""Train a policy on a registered env from the zoo YAML files (what ``make train`` runs).

Example::

    python -m sb3_penguin.experiments.train --env SpreadBias-v0 --policy penguin --steps 50000 --seed 0

The command line, the zoo YAML entry and the defaults are resolved once into a
:class:`~sb3_penguin.experiments.run_config.RunConfig` (the env ID, the YAML and every
hyperparameter and policy keyword checked before anything is built or written), which
:func:`train` trains. Every run writes, under ``logs/<env>/<policy>/<seed>/`` (a fresh suffix if
that exists already): ``model.zip``, ``config.yml`` (the run configuration, versions and git
commit), ``monitor.csv`` (per-agent episodes), ``progress.csv`` and tensorboard event files.

PPO trains whole rollouts (``n_steps x copies x agents`` agent-steps), so ``--steps`` is rounded
up to whole rollouts (printed before training); a budget below one rollout trains one rollout
of a smaller ``n_steps`` unless ``--n-steps`` fixes it. ``--algo rllib_ppo`` trains with RLlib's
PPO loss (:class:`sb3_penguin.ppo.RLlibPPO`, the paper's PPO) instead of SB3's.
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch as th

from sb3_penguin import edge_kernel, network_kernel
from sb3_penguin.experiments.provenance import cpu_model, run_metadata
from sb3_penguin.experiments.run_config import (
    ALGORITHMS,
    CONFIG_DIR,
    POLICY_CHOICES,
    VEC_ENV_CHOICES,
    DeprecatedOption,
    RunConfig,
    algorithm_class,
    parse_hyperparams,
    resolve_class,
)

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecEnv, VecMonitor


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


def build_env(config: RunConfig) -> tuple[VecEnv, VecMonitor]:
    """The VecEnv of ``config``: its copies with one slot per agent (the YAML's first
    ``vec_env_wrapper``), a per-agent episode monitor, then the YAML's further wrappers in order.

    :return: the outermost VecEnv and the monitor (:func:`attach_logs` points it at the run folder).
    :raises ValueError: if the env's slots are not ``config.slots``.
    """
    from stable_baselines3.common.vec_env import SubprocVecEnv, VecMonitor

    import penguin_envs

    options: dict[str, Any] = {"vec_env_cls": SubprocVecEnv} if config.vec_env == "subproc" else {}
    venv = penguin_envs.make_vec_env(
        config.env_id,
        n_envs=config.copies,
        seed=config.seed,
        simulator=config.simulator,
        flatten_obs=config.flatten,
        **options,
        **config.env_kwargs,
    )
    try:
        if venv.num_envs != config.slots:
            raise ValueError(
                f"{config.env_id} built {venv.num_envs} slots, not copies x agents = {config.copies} x "
                f"{config.agents}: its family's agents_key does not count its agents"
            )
        monitor = VecMonitor(venv)
        env: VecEnv = monitor
        for path, kwargs in config.vec_env_wrapper[1:]:
            env = resolve_class(path)(env, **kwargs)
    except BaseException:
        venv.close()
        raise
    return env, monitor


def build_model(config: RunConfig, env: VecEnv, *, verbose: int) -> BaseAlgorithm:
    """The algorithm of ``config`` on ``env``, with its hyperparameters and policy keywords."""
    import sb3_penguin  # noqa: F401 - registers the policy aliases

    policy = resolve_class(config.policy_class) if "." in config.policy_class else config.policy_class
    return algorithm_class(config.algo)(
        policy,
        env,
        seed=config.seed,
        verbose=verbose,
        **config.hyperparams,
        policy_kwargs=config.model_policy_kwargs(),
    )


def attach_logs(
    *, model: BaseAlgorithm, monitor: VecMonitor, env_id: str, run_dir: Path, verbose: int
) -> None:
    """Write the monitor's episodes to ``run_dir/monitor.csv`` (its header names ``env_id``) and
    SB3's logs (csv, tensorboard and, with ``verbose``, stdout) to ``run_dir``."""
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.monitor import ResultsWriter

    # VecMonitor reads the ID from ``venv.spec``, which a VecEnv of several copies lacks.
    monitor.results_writer = ResultsWriter(
        str(run_dir / "monitor.csv"),
        header={"t_start": monitor.t_start, "env_id": env_id},
        extra_keys=monitor.info_keywords,
    )
    formats = ["stdout", "csv", "tensorboard"] if verbose else ["csv", "tensorboard"]
    model.set_logger(configure(str(run_dir), formats))


def build_callbacks(config: RunConfig, model: BaseAlgorithm) -> BaseCallback:
    """The YAML's ``callback`` entries, built with their keyword arguments (as rl-zoo builds them),
    and :class:`~sb3_penguin.callbacks.SymmetryScoreCallback` for a graph policy."""
    from stable_baselines3.common.callbacks import CallbackList

    from sb3_penguin.callbacks import SymmetryScoreCallback
    from sb3_penguin.policies import GraphActorCriticPolicy

    callbacks: list[BaseCallback] = [resolve_class(path)(**kwargs) for path, kwargs in config.callback]
    if isinstance(model.policy, GraphActorCriticPolicy):
        callbacks.append(SymmetryScoreCallback())
    return CallbackList(callbacks)


def run_record(model: BaseAlgorithm) -> dict[str, Any]:
    """What ``config.yml`` records about the run besides its configuration, at its start: among
    it the bounds the graph policy was built with (None for another policy)."""
    from sb3_penguin.policies import GraphActorCriticPolicy

    policy = model.policy
    return {
        "bounds": policy.mlp_extractor.bounds if isinstance(policy, GraphActorCriticPolicy) else None,
        # the native kernel or PyTorch's layers: the same function, at different speeds and rounding
        "native_kernel": edge_kernel.native_available(),
        "compute_path": network_kernel.compute_path(),
        "cpu": cpu_model(),
        "versions": run_metadata(),
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def learn(
    *,
    model: BaseAlgorithm,
    env: VecEnv,
    callback: BaseCallback,
    config: RunConfig,
    record: dict[str, Any],
    run_dir: Path,
    log_root: Path,
    progress_bar: bool,
) -> bool:
    """Train ``model`` for ``config.planned_steps``, then save the model, the logs and the finished
    ``config.yml``; a run that fails before its first update leaves no folder behind.

    :return: whether Ctrl-C interrupted training (the run is saved all the same).
    """
    interrupted = failed_early = False
    try:
        model.learn(config.planned_steps, callback=callback, progress_bar=progress_bar)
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
            config.write(
                run_dir / "config.yml",
                **record,
                finished=time.strftime("%Y-%m-%d %H:%M:%S"),
                num_timesteps=int(model.num_timesteps),
                interrupted=interrupted,
            )
    return interrupted


def train(
    *, config: RunConfig, log_root: Path = Path("logs"), progress_bar: bool = True, verbose: int = 1
) -> Path:
    """Train the run ``config`` (:meth:`RunConfig.resolve <sb3_penguin.experiments.run_config.RunConfig.resolve>`)
    and return its folder, ``<log_root>/<env>/<policy>/<seed>``.

    ``config.budget`` (how the budget rounds to whole rollouts) is printed before training.
    The run folder is made only once the model is built, and removed again if training fails
    before its first update. Ctrl-C saves the run and exits with status 130.

    :param verbose: SB3's verbosity; 0 keeps SB3's logs off stdout.
    """
    th.set_num_threads(config.threads)  # deliberately: two torch processes on all cores slow each other
    env, monitor = build_env(config)
    try:
        model = build_model(config, env, verbose=verbose)
    except BaseException:
        env.close()
        raise
    run_dir = fresh_run_dir(log_root, config.env_id, config.policy, config.seed)
    record = run_record(model)
    try:
        config.write(run_dir / "config.yml", **record)
        attach_logs(model=model, monitor=monitor, env_id=config.env_id, run_dir=run_dir, verbose=verbose)
        callback = build_callbacks(config, model)
    except BaseException:
        env.close()
        discard_run_dir(run_dir, log_root)
        raise
    print(config.budget)
    print(
        f"Training {config.policy} ({config.policy_class}) with {config.algo} on {config.env_id} for "
        f"{config.planned_steps:,} agent-steps; logging to {run_dir}"
    )
    interrupted = learn(
        model=model,
        env=env,
        callback=callback,
        config=config,
        record=record,
        run_dir=run_dir,
        log_root=log_root,
        progress_bar=progress_bar,
    )
    print(f"Saved model, config, monitor and tensorboard logs to {run_dir}")
    if interrupted:
        raise SystemExit(130)
    return run_dir


def build_parser() -> argparse.ArgumentParser:
    """The command line of :func:`main`."""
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
        "--simulator", default=None, help="MPE: batched (default) or mpe2; highway: highway-env"
    )
    parser.add_argument("--backend", dest="simulator", action=DeprecatedOption, replacement="--simulator")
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
    return parser


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point: resolve the run configuration, then train it."""
    args = build_parser().parse_args(argv)
    config = RunConfig.resolve(
        env_id=args.env,
        policy=args.policy,
        steps=args.steps,
        seed=args.seed,
        copies=args.n_envs,
        simulator=args.simulator,
        n_steps=args.n_steps,
        vec_env=args.vec_env,
        algo=args.algo,
        hyperparams=parse_hyperparams(args.hyperparams),
        threads=args.threads,
        config_dir=args.conf_dir,
    )
    train(config=config, log_root=args.log_dir, progress_bar=not args.no_progress_bar)


if __name__ == "__main__":
    main()
