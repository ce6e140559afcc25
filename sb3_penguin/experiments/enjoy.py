"""Render a trained agent's episode to a GIF (what ``make enjoy`` runs).

Example::

    python -m sb3_penguin.experiments.enjoy --env SpreadBias-v0 --policy penguin          # latest run
    python -m sb3_penguin.experiments.enjoy --run logs/SpreadBias-v0/penguin/0 --episodes 2
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import numpy as np


def quiet_display() -> None:
    """Make pygame (mpe2's and highway-env's renderers) headless and quiet, unless set already.

    Without a display, SDL prints ``error: XDG_RUNTIME_DIR is invalid or not set``; a private
    temporary ``XDG_RUNTIME_DIR`` and the dummy video and audio drivers silence it. Call before
    pygame is imported (:func:`main` does). Frames of ``rgb_array`` mode are drawn off-screen either way.
    """
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if not runtime or not os.path.isdir(runtime):
        os.environ["XDG_RUNTIME_DIR"] = tempfile.mkdtemp(prefix="xdg-runtime-")
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")


def agent_names(env: object, n_agents: int) -> list[str]:
    """The env's agent names (``agent_0..``, tag's ``adversary_0..``), else ``agent_<i>``."""
    names = getattr(getattr(env, "unwrapped", env), "agents", None)
    if isinstance(names, (list, tuple)) and len(names) == n_agents:
        return [str(name) for name in names]
    return [f"agent_{i}" for i in range(n_agents)]


def format_returns(names: list[str], per_agent: np.ndarray) -> str:
    """One episode's returns: ``team (mean of agents) -1.50 | agent_0 -1.00, agent_1 -2.00``."""
    agents = ", ".join(f"{name} {value:.2f}" for name, value in zip(names, per_agent))
    return f"team (mean of agents) {float(np.mean(per_agent)):.2f} | {agents}"


def latest_run(log_root: Path, env_id: str, policy: str) -> Path:
    """The most recently written run folder with a ``model.zip`` for ``env_id`` and ``policy``."""
    runs = sorted((log_root / env_id / policy).glob("*/model.zip"), key=lambda p: p.stat().st_mtime)
    if not runs:
        raise FileNotFoundError(
            f"no trained model under {log_root / env_id / policy}; train one first with "
            f"`make train ENV={env_id} POLICY={policy}`"
        )
    return runs[-1].parent


def record_per_agent(
    run_dir: Path, env_id: str | None = None, episodes: int = 1, seed: int = 0
) -> tuple[Path, list[str], np.ndarray]:
    """Play ``episodes`` deterministic episodes of the run's model, write ``episode.gif`` next to it.

    :return: the GIF's path, the env's agent names and the returns, shape ``(episodes, n_agents)``
        (row ``k``: each agent's return in episode ``k``, seeded ``seed + k``).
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
        totals: np.ndarray | None = None
        done = False
        while not done:
            actions, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(actions)
            rewards = np.asarray(info["agents_rewards"], dtype=np.float64)
            totals = rewards if totals is None else totals + rewards
            frames.append(env.render())
            done = terminated or truncated
        assert totals is not None
        returns.append(totals)
    names = agent_names(env, len(returns[0]))
    env.close()
    path = run_dir / "episode.gif"
    images = [Image.fromarray(np.asarray(frame)) for frame in frames if frame is not None]
    images[0].save(path, save_all=True, append_images=images[1:], duration=80, loop=0)
    return path, names, np.array(returns)


def record(
    run_dir: Path, env_id: str | None = None, episodes: int = 1, seed: int = 0
) -> tuple[Path, list[float]]:
    """:func:`record_per_agent`, summed up per episode.

    :return: the GIF's path and each episode's team return (the mean of the agents' returns).
    """
    path, _, returns = record_per_agent(run_dir, env_id, episodes, seed)
    return path, [float(value) for value in returns.mean(axis=1)]


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point."""
    quiet_display()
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
    path, names, returns = record_per_agent(run_dir, None, args.episodes, args.seed)
    for episode, totals in enumerate(returns):
        print(f"episode {episode} (seed {args.seed + episode}) returns: {format_returns(names, totals)}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
