"""Env steps per second of the highway team envs with random actions (and upstream's for reference).

Run ``python -m sb3_penguin.experiments.bench_highway [--seconds S] [--controlled-vehicles N]``. Each env is
stepped with pre-drawn random actions for ``S`` seconds, resetting when an episode ends (reset
time included: random drivers crash often). One env step moves every controlled vehicle, so
agent-steps/s is env steps/s times N.
"""

from __future__ import annotations

import argparse
import time
import warnings

import gymnasium as gym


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


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point."""
    import highway_env  # noqa: F401 - registers upstream's IDs

    import penguin_envs  # noqa: F401 - registers ours

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--controlled-vehicles", type=int, default=2)
    parser.add_argument("--no-upstream", action="store_true", help="skip upstream's single-agent envs")
    args = parser.parse_args(argv)
    n = args.controlled_vehicles
    for env_id, upstream_id in (("Racetrack-v0", "racetrack-v0"), ("Roundabout-v0", "roundabout-v0")):
        rate, episodes = steps_per_second(gym.make(env_id, controlled_vehicles=n).unwrapped, args.seconds)
        print(
            f"{env_id} ({n} vehicles): {rate:.1f} env-steps/s, {rate * n:.1f} agent-steps/s, {episodes} episodes"
        )
        if not args.no_upstream:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # upstream's "v1 exists" notice
                upstream = gym.make(upstream_id).unwrapped
            rate, episodes = steps_per_second(upstream, args.seconds)
            print(f"  upstream {upstream_id} (1 vehicle, its own observation): {rate:.1f} env-steps/s")


if __name__ == "__main__":
    main()
