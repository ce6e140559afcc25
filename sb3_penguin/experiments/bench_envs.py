"""Throughput of :func:`penguin_envs.make_vec_env` against SuperSuit on plain mpe2, in one run.

Measures agent-steps per second with random actions (pre-drawn, so sampling is not timed) of

- ``penguin_envs.make_vec_env(env_id, n_envs)`` (graph observations), and
- SuperSuit's ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1(..., base_class="stable_baselines3")``
  on mpe2's ``simple_spread_env.parallel_env(continuous_actions=True)`` (flat observations),

alternating the two for a few rounds and keeping each one's best round, which is the least
disturbed by other processes. Run ``python -m sb3_penguin.experiments.bench_envs [--seconds S]``.

:func:`measure_batched` (``--batched``) measures the batched simulator
(``make_vec_env(env_id, n_envs, simulator="batched")``) at a few copy counts against mpe2's plain
``simple_spread_env.parallel_env(continuous_actions=True)`` stepped with action dicts.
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


def penguin_stepper(
    env_id: str, n_envs: int, n_actions: int = 100, simulator: str = "mpe2"
) -> tuple[Callable, np.ndarray]:
    """A step function and pre-drawn random actions for ``make_vec_env(env_id, n_envs, simulator=simulator)``."""
    from penguin_envs import make_vec_env

    venv = make_vec_env(env_id, n_envs=n_envs, seed=0, simulator=simulator)
    venv.reset()
    rng = np.random.default_rng(0)
    # uniform in the unit square: the force range that matters (the env clips by norm to 1)
    actions = rng.uniform(-1.0, 1.0, (n_actions, venv.num_envs, 2)).astype(np.float32)
    return venv.step, actions


def supersuit_stepper(n_envs: int, n_actions: int = 100) -> tuple[Callable, np.ndarray]:
    """A step function and pre-drawn random actions for SuperSuit on mpe2 simple_spread."""
    import supersuit as ss

    from penguin_envs.mpe.compat import simple_spread_env

    env = simple_spread_env.parallel_env(continuous_actions=True)
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    venv = ss.concat_vec_envs_v1(venv, n_envs, num_cpus=0, base_class="stable_baselines3")
    venv.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(0.0, 1.0, (n_actions, venv.num_envs, 5)).astype(np.float32)
    return venv.step, actions


def mpe2_parallel_stepper(n_actions: int = 100) -> tuple[Callable, np.ndarray]:
    """A step function and pre-drawn random actions for mpe2's plain ``simple_spread_env.parallel_env``
    (3 agents; reset when the episode ends); each batch of actions is one env step of 3 agent-steps."""
    from penguin_envs.mpe.compat import simple_spread_env

    env = simple_spread_env.parallel_env(continuous_actions=True)
    env.reset(seed=0)
    agents = list(env.possible_agents)
    rng = np.random.default_rng(0)
    actions = rng.uniform(0.0, 1.0, (n_actions, len(agents), 5)).astype(np.float32)

    def step(batch: np.ndarray) -> None:
        env.step(dict(zip(agents, batch)))
        if not env.agents:
            env.reset()

    return step, actions


def measure_batched(
    env_id: str = "SpreadBias-v0",
    n_envs: tuple[int, ...] = (64, 256),
    seconds: float = 1.0,
    rounds: int = 3,
) -> dict:
    """Best-of-``rounds`` agent-steps/s of the batched simulator at each copy count in ``n_envs``, and
    of mpe2's plain ``simple_spread_env.parallel_env``, each round ``seconds`` per contender
    (about ``(len(n_envs) + 1) * rounds * seconds`` in all, plus a second of set-up).

    :return: ``{"mpe2_parallel_env": rate, "batched": {copies: rate}, "ratio": {copies: rate / mpe2},
        "best_ratio": max ratio}``, copy counts as string keys (JSON-ready).
    """
    contenders = {"mpe2_parallel_env": mpe2_parallel_stepper()}
    for copies in n_envs:
        contenders[str(copies)] = penguin_stepper(env_id, copies, n_actions=50, simulator="batched")
    for step, actions in contenders.values():
        _rate(step, actions[:5], 0.0)  # warm-up
    best = dict.fromkeys(contenders, 0.0)
    for _ in range(rounds):
        for name, (step, actions) in contenders.items():
            best[name] = max(best[name], _rate(step, actions, seconds))
    baseline = best.pop("mpe2_parallel_env")
    ratios = {copies: rate / baseline for copies, rate in best.items()}
    return {
        "mpe2_parallel_env": baseline,
        "batched": best,
        "ratio": ratios,
        "best_ratio": max(ratios.values()),
    }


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
    parser.add_argument(
        "--batched",
        type=int,
        nargs="*",
        metavar="COPIES",
        help="also measure simulator='batched' at these copy counts (default 64 256) against mpe2's parallel_env",
    )
    args = parser.parse_args(argv)
    result = measure(args.env, args.n_envs, args.seconds, args.rounds)
    print(
        f"penguin_envs.make_vec_env({args.env!r}, n_envs={args.n_envs}): {result['penguin_envs']:,.0f} agent-steps/s"
    )
    print(
        f"supersuit pettingzoo_env_to_vec_env_v1 + concat_vec_envs_v1(simple_spread, {args.n_envs}): "
        f"{result['supersuit']:,.0f} agent-steps/s"
    )
    print(f"ratio: {result['ratio']:.2f} (target >= 0.8)")
    if args.batched is not None:
        copies = tuple(args.batched) or (64, 256)
        batched = measure_batched(args.env, copies, args.seconds, args.rounds)
        print(f"mpe2 simple_spread_env.parallel_env: {batched['mpe2_parallel_env']:,.0f} agent-steps/s")
        for n, rate in batched["batched"].items():
            print(
                f"make_vec_env({args.env!r}, n_envs={n}, simulator='batched'): {rate:,.0f} agent-steps/s "
                f"({batched['ratio'][n]:.0f}x, target >= 20x)"
            )


if __name__ == "__main__":
    main()
