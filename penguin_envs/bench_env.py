"""Throughput of :func:`penguin_envs.make_vec_env` against SuperSuit on plain mpe2, in one run.

Measures agent-steps per second with random actions (pre-drawn, so sampling is not timed) of

- ``penguin_envs.make_vec_env(env_id, n_envs)`` (graph observations), and
- SuperSuit's ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1(..., base_class="stable_baselines3")``
  on mpe2's ``simple_spread_v3.parallel_env(continuous_actions=True)`` (flat observations),

alternating the two for a few rounds and keeping each one's best round, which is the least
disturbed by other processes. Run ``python -m penguin_envs.bench_env [--seconds S]``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np


def _rate(step: Callable[[np.ndarray], object], actions: np.ndarray, seconds: float) -> float:
    """Agent-steps per second of ``step`` over at least ``seconds`` (cycling ``actions``)."""
    n_slots = actions.shape[1]
    count, start = 0, time.perf_counter()
    while True:
        for batch in actions:
            step(batch)
        count += len(actions)
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return count * n_slots / elapsed


def penguin_stepper(env_id: str, n_envs: int, n_actions: int = 100) -> tuple[Callable, np.ndarray]:
    """A step function and pre-drawn random actions for ``make_vec_env(env_id, n_envs)``."""
    from penguin_envs import make_vec_env

    venv = make_vec_env(env_id, n_envs=n_envs, seed=0)
    venv.reset()
    rng = np.random.default_rng(0)
    # uniform in the unit square: the force range that matters (the env clips by norm to 1)
    actions = rng.uniform(-1.0, 1.0, (n_actions, venv.num_envs, 2)).astype(np.float32)
    return venv.step, actions


def supersuit_stepper(n_envs: int, n_actions: int = 100) -> tuple[Callable, np.ndarray]:
    """A step function and pre-drawn random actions for SuperSuit on mpe2 simple_spread_v3."""
    import supersuit as ss
    from mpe2 import simple_spread_v3

    env = simple_spread_v3.parallel_env(continuous_actions=True)
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    venv = ss.concat_vec_envs_v1(venv, n_envs, num_cpus=0, base_class="stable_baselines3")
    venv.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(0.0, 1.0, (n_actions, venv.num_envs, 5)).astype(np.float32)
    return venv.step, actions


def measure(env_id: str = "SpreadBias-v0", n_envs: int = 8, seconds: float = 2.0, rounds: int = 3) -> dict:
    """Best-of-``rounds`` agent-steps/s of both, each round ``seconds`` long per contender."""
    ours, ours_actions = penguin_stepper(env_id, n_envs)
    theirs, theirs_actions = supersuit_stepper(n_envs)
    _rate(ours, ours_actions[:10], 0.0)  # warm-up
    _rate(theirs, theirs_actions[:10], 0.0)
    best_ours, best_theirs = 0.0, 0.0
    for _ in range(rounds):
        best_ours = max(best_ours, _rate(ours, ours_actions, seconds))
        best_theirs = max(best_theirs, _rate(theirs, theirs_actions, seconds))
    return {"penguin_envs": best_ours, "supersuit": best_theirs, "ratio": best_ours / best_theirs}


def main(argv: list[str] | None = None) -> None:
    """Print both throughputs and their ratio."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="SpreadBias-v0", help="penguin_envs ID to measure")
    parser.add_argument("--n-envs", type=int, default=8, help="copies of the team in each VecEnv")
    parser.add_argument("--seconds", type=float, default=2.0, help="length of one timed round")
    parser.add_argument("--rounds", type=int, default=3, help="rounds per contender (best is kept)")
    args = parser.parse_args(argv)
    result = measure(args.env, args.n_envs, args.seconds, args.rounds)
    print(
        f"penguin_envs.make_vec_env({args.env!r}, n_envs={args.n_envs}): {result['penguin_envs']:,.0f} agent-steps/s"
    )
    print(
        f"supersuit pettingzoo_env_to_vec_env_v1 + concat_vec_envs_v1(simple_spread_v3, {args.n_envs}): "
        f"{result['supersuit']:,.0f} agent-steps/s"
    )
    print(f"ratio: {result['ratio']:.2f} (target >= 0.8)")


if __name__ == "__main__":
    main()
