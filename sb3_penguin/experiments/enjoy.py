"""Render a trained agent's episode to a GIF (what ``make enjoy`` runs).

Example::

    python -m sb3_penguin.experiments.enjoy --env SpreadBias-v0 --policy penguin          # latest run
    python -m sb3_penguin.experiments.enjoy --run logs/SpreadBias-v0/penguin/0 --episodes 2
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def latest_run(log_root: Path, env_id: str, policy: str) -> Path:
    """The most recently written run folder with a ``model.zip`` for ``env_id`` and ``policy``."""
    runs = sorted((log_root / env_id / policy).glob("*/model.zip"), key=lambda p: p.stat().st_mtime)
    if not runs:
        raise FileNotFoundError(
            f"no trained model under {log_root / env_id / policy}; train one first with "
            f"`make train ENV={env_id} POLICY={policy}`"
        )
    return runs[-1].parent


def record(
    run_dir: Path, env_id: str | None = None, episodes: int = 1, seed: int = 0
) -> tuple[Path, list[float]]:
    """Play ``episodes`` deterministic episodes of the run's model, write ``episode.gif`` next to it.

    :return: the GIF's path and each episode's mean per-agent return.
    """
    import gymnasium as gym
    import yaml
    from PIL import Image
    from stable_baselines3 import PPO

    import penguin_envs  # noqa: F401 - registers the IDs
    import sb3_penguin  # noqa: F401 - registers the policy aliases

    config = yaml.safe_load((run_dir / "config.yml").read_text())
    env_id = env_id or config["env_id"]
    model = PPO.load(run_dir / "model.zip", device="cpu")
    env = gym.make(env_id, render_mode="rgb_array", **config.get("env_kwargs", {}))
    frames, returns = [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        frames.append(env.render())
        total, done = 0.0, False
        while not done:
            actions, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(actions)
            total += float(np.mean(info["agents_rewards"]))
            frames.append(env.render())
            done = terminated or truncated
        returns.append(total)
    env.close()
    path = run_dir / "episode.gif"
    images = [Image.fromarray(np.asarray(frame)) for frame in frames if frame is not None]
    images[0].save(path, save_all=True, append_images=images[1:], duration=80, loop=0)
    return path, returns


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description="Render a trained agent's episode to a GIF.")
    parser.add_argument("--env", default="SpreadBias-v0")
    parser.add_argument("--policy", default="penguin")
    parser.add_argument(
        "--run", type=Path, default=None, help="run folder (default: the latest for env/policy)"
    )
    parser.add_argument("--log-dir", type=Path, default=Path("logs"))
    parser.add_argument("--episodes", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    run_dir = args.run or latest_run(args.log_dir, args.env, args.policy)
    path, returns = record(run_dir, None, args.episodes, args.seed)
    print(f"episode returns per agent: {[round(r, 2) for r in returns]}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
