"""Throughput of the highway team envs: one env, the zoo YAML's copies in one process or in
subprocesses, and end-to-end PPO with each.

Run ``python -m sb3_penguin.experiments.bench_highway [--seconds S] [--output bench/highway.json]``.

- **One env**: stepped with pre-drawn random actions for ``S`` seconds, resetting when an episode
  ends (reset time included: random drivers crash often); upstream's single-vehicle env for
  reference. One env step moves every controlled vehicle, so agent-steps/s is env steps/s times N.
- **Copies**: ``make_vec_env(ID, 8)`` with SB3's ``DummyVecEnv`` (``"dummy"``: every copy in this
  process) and ``SubprocVecEnv`` (``"subproc"``: one process per copy), random actions; one
  VecEnv step is one env step of every copy.
- **PPO**: :func:`~sb3_penguin.experiments.train.train` of
  ``RunConfig.resolve(env_id=ID, policy="penguin", vec_env=...)`` (the zoo YAML) with one torch
  thread for a few updates; the rate is SB3's ``time/fps`` at the last update (model
  construction excluded, the first rollout included). These are the planning speeds of the highway runs,
  :data:`sb3_penguin.experiments.reproduce.presets.HIGHWAY_THROUGHPUT`.
"""

from __future__ import annotations

import argparse
import csv
import json
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np

#: The highway team envs and upstream's single-vehicle env of each.
HIGHWAY_UPSTREAM: dict[str, str] = {"Racetrack-v0": "racetrack-v0", "Roundabout-v0": "roundabout-v0"}
#: Ways of stepping the env copies (``RunConfig.resolve(vec_env=...)``).
VEC_ENVS: tuple[str, ...] = ("dummy", "subproc")
#: PPO updates timed per env and way of stepping (one Racetrack-v0 rollout is 24,000 agent-steps).
PPO_UPDATES: dict[str, int] = {"Racetrack-v0": 2, "Roundabout-v0": 10}
#: ``measure`` arguments of a quick check that every path runs (``--smoke``).
SMOKE: dict[str, Any] = {"ppo_updates": dict.fromkeys(HIGHWAY_UPSTREAM, 1), "n_envs": 2, "n_steps": 4}


def steps_per_second(env: gym.Env, seconds: float, seed: int = 0) -> tuple[float, int]:
    """Env steps per second of ``env`` under random actions, and the number of episodes ended."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(256)]
    steps, episodes, start = 0, 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, terminated, truncated, _ = env.step(actions[steps % len(actions)])
        steps += 1
        if terminated or truncated:
            episodes += 1
            env.reset()
    return steps / (time.perf_counter() - start), episodes


def vec_env_steps_per_second(
    env_id: str, vec_env: str, seconds: float, n_envs: int = 8, controlled_vehicles: int = 2, seed: int = 0
) -> float:
    """Env steps per second, summed over ``n_envs`` copies, of ``make_vec_env`` under random actions.

    :param vec_env: ``"dummy"`` or ``"subproc"`` (see :data:`VEC_ENVS`).
    :raises ValueError: for another ``vec_env``.
    """
    from stable_baselines3.common.vec_env import SubprocVecEnv

    import penguin_envs

    if vec_env not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {vec_env!r}")
    options: dict[str, Any] = {"vec_env_cls": SubprocVecEnv} if vec_env == "subproc" else {}
    venv = penguin_envs.make_vec_env(
        env_id, n_envs, seed=seed, controlled_vehicles=controlled_vehicles, **options
    )
    try:
        venv.reset()
        rng = np.random.default_rng(seed)
        space = venv.action_space
        actions = [
            rng.uniform(space.low, space.high, size=(venv.num_envs, *space.shape)).astype(space.dtype)
            if isinstance(space, gym.spaces.Box)
            else rng.integers(0, cast(gym.spaces.Discrete, space).n, size=venv.num_envs)  # meta-actions
            for _ in range(64)
        ]
        venv.step(actions[0])  # the first step after a reset starts every copy's episode
        steps, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            venv.step(actions[steps % len(actions)])
            steps += 1
        return steps * n_envs / (time.perf_counter() - start)
    finally:
        venv.close()


def ppo_agent_steps_per_second(
    env_id: str, vec_env: str, updates: int, seed: int = 0, n_steps: int | None = None
) -> float:
    """SB3's ``time/fps`` after ``updates`` PPO updates of PEnGUiN with the zoo YAML and one torch
    thread (``n_steps`` overrides the YAML's, for a quick check). torch's thread count is restored."""
    import torch as th

    from sb3_penguin.experiments.run_config import RunConfig
    from sb3_penguin.experiments.train import train

    threads = th.get_num_threads()
    try:
        with tempfile.TemporaryDirectory() as root:
            options: dict[str, Any] = dict(
                env_id=env_id, policy="penguin", seed=seed, n_steps=n_steps, vec_env=vec_env, threads=1
            )
            # One rollout's agent-steps, so that the budget is ``updates`` whole rollouts.
            one_rollout = RunConfig.resolve(**options)
            rollout = one_rollout.slots * int(one_rollout.hyperparams["n_steps"])
            config = RunConfig.resolve(**options, steps=updates * rollout)
            run_dir = train(config=config, log_root=Path(root), progress_bar=False, verbose=0)
            with open(run_dir / "progress.csv") as handle:
                rows = [row for row in csv.DictReader(handle) if row.get("time/fps")]
            return float(rows[-1]["time/fps"])
    finally:
        th.set_num_threads(threads)


def measure(
    seconds: float = 10.0,
    controlled_vehicles: int = 2,
    ppo_updates: dict[str, int] | None = None,
    n_envs: int = 8,
    n_steps: int | None = None,
    env_ids: tuple[str, ...] = tuple(HIGHWAY_UPSTREAM),
) -> dict[str, dict[str, Any]]:
    """Every measurement of the module docstring, per highway ID, printed as it is taken.

    :param ppo_updates: PPO updates per ID (default :data:`PPO_UPDATES`).
    :param n_steps: PPO steps per slot and rollout (default: the zoo YAML's).
    :param env_ids: which of :data:`HIGHWAY_UPSTREAM` to measure.
    """
    import highway_env  # noqa: F401 - registers upstream's IDs

    import penguin_envs  # noqa: F401 - registers ours

    ppo_updates = PPO_UPDATES if ppo_updates is None else ppo_updates
    results: dict[str, dict[str, Any]] = {}
    print(f"Highway throughput, {controlled_vehicles} controlled vehicles")
    for env_id, upstream_id in HIGHWAY_UPSTREAM.items():
        rate, _ = steps_per_second(
            gym.make(env_id, controlled_vehicles=controlled_vehicles).unwrapped, seconds
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # upstream's "v1 exists" notice
            upstream_rate, _ = steps_per_second(gym.make(upstream_id).unwrapped, seconds)
        row: dict[str, Any] = {
            "env_steps_per_s": rate,
            "agent_steps_per_s": rate * controlled_vehicles,
            f"upstream_{upstream_id}_env_steps_per_s": upstream_rate,
            "n_envs": n_envs,
            "vec_env_steps_per_s": {},
            "ppo_agent_steps_per_s": {},
        }
        print(
            f"  {env_id:<14} one env: {rate:7.1f} env-steps/s ({rate * controlled_vehicles:7.1f} agent-steps/s); "
            f"upstream {upstream_id} (1 vehicle): {upstream_rate:7.1f} env-steps/s"
        )
        for vec_env in VEC_ENVS:
            vec_rate = vec_env_steps_per_second(env_id, vec_env, seconds, n_envs, controlled_vehicles)
            row["vec_env_steps_per_s"][vec_env] = vec_rate
            print(f"  {env_id:<14} {n_envs} copies, {vec_env:>7}: {vec_rate:7.1f} env-steps/s")
        for vec_env in VEC_ENVS:
            ppo_rate = ppo_agent_steps_per_second(env_id, vec_env, ppo_updates[env_id], n_steps=n_steps)
            row["ppo_agent_steps_per_s"][vec_env] = ppo_rate
            print(
                f"  {env_id:<14} PPO PEnGUiN, {vec_env:>7}: {ppo_rate:7.1f} agent-steps/s "
                f"({ppo_updates[env_id]} updates, one torch thread)"
            )
        results[env_id] = row
    return results


def to_markdown(results: dict[str, dict[str, Any]]) -> list[str]:
    """Table rows (``| ID | what | rate |``) of :func:`measure`'s results."""
    lines = ["| env | measured | env-steps/s | agent-steps/s |", "|---|---|---|---|"]
    for env_id, row in results.items():
        upstream = next(k for k in row if k.startswith("upstream_"))
        upstream_id = upstream.removeprefix("upstream_").removesuffix("_env_steps_per_s")
        vehicles = row["agent_steps_per_s"] / row["env_steps_per_s"]
        lines.append(
            f"| `{env_id}` | one env, random actions | {row['env_steps_per_s']:,.1f} | {row['agent_steps_per_s']:,.1f} |"
        )
        lines.append(
            f"| `{upstream_id}` (upstream, 1 vehicle) | one env, random actions | {row[upstream]:,.1f} | - |"
        )
        for vec_env, rate in row["vec_env_steps_per_s"].items():
            lines.append(
                f"| `{env_id}` | {row['n_envs']} copies, `{vec_env}`, random actions | {rate:,.1f} | {rate * vehicles:,.1f} |"
            )
        for vec_env, rate in row["ppo_agent_steps_per_s"].items():
            lines.append(f"| `{env_id}` | PPO PEnGUiN, `{vec_env}`, one torch thread | - | {rate:,.1f} |")
    return lines


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point: measure, print, and write the JSON and Markdown results."""
    import sys

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="length of each env measurement")
    parser.add_argument("--controlled-vehicles", type=int, default=2)
    parser.add_argument("--output", type=Path, default=None, help="write JSON here (and .md beside it)")
    parser.add_argument("--smoke", action="store_true", help="tiny sizes, to check that the benchmark runs")
    args = parser.parse_args(argv)
    smoke: dict[str, Any] = (
        {"ppo_updates": dict.fromkeys(HIGHWAY_UPSTREAM, 1), "n_envs": 2, "n_steps": 4} if args.smoke else {}
    )
    results = measure(args.seconds, args.controlled_vehicles, **smoke)
    if args.output is not None:
        command = "python -m sb3_penguin.experiments.bench_highway " + " ".join(
            argv if argv is not None else sys.argv[1:]
        )
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps({"command": command, "highway": results}, indent=2))
        args.output.with_suffix(".md").write_text(f"`{command}`\n\n" + "\n".join(to_markdown(results)) + "\n")
        print(f"wrote {args.output} and {args.output.with_suffix('.md')}")


if __name__ == "__main__":
    main()
