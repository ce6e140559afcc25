"""rl-zoo reaches the same parameter sharing: ``--gym-packages penguin_envs`` plus the YAML's
``vec_env_wrapper`` applied to the DummyVecEnv of Monitor-wrapped team envs that rl-zoo builds."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from conftest import ROOT

YAML = """
SpreadBias-v0:
  n_timesteps: 150
  policy: {policy}
  n_envs: 2
  n_steps: 25
  batch_size: 75
  n_epochs: 1
  env_kwargs:
    max_cycles: 10
  policy_kwargs: "dict(net_arch=[8])"
  vec_env_wrapper:
    - penguin_envs.vec_env.AgentSlotsVecEnv:
        flatten: {flatten}
"""


@pytest.mark.expensive
@pytest.mark.parametrize(("policy", "flatten"), [("MlpPolicy", "true"), ("MultiInputPolicy", "false")])
def test_rl_zoo_trains_with_agent_slots(tmp_path, policy, flatten):
    conf = tmp_path / "conf.yml"
    conf.write_text(YAML.format(policy=policy, flatten=flatten))
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "SpreadBias-v0"]
    cmd += ["--gym-packages", "penguin_envs", "--conf-file", str(conf), "-f", str(tmp_path / "logs")]
    cmd += ["--seed", "0", "--eval-freq", "-1", "--log-interval", "1"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    # 2 copies x 3 agents = 6 slots: SB3 counts 6 agent-steps per step and logs per-agent returns
    assert "total_timesteps | 150" in result.stdout
    assert "ep_len_mean     | 10" in result.stdout
    model = tmp_path / "logs" / "ppo" / "SpreadBias-v0_1" / "SpreadBias-v0.zip"
    assert model.exists()
    with zipfile.ZipFile(model) as archive:
        data = archive.read("data").decode()
    assert '"n_envs": 6' in data


EVAL_YAML = (
    YAML.replace("n_timesteps: 150", "n_timesteps: 300") + "  callback: penguin_envs.zoo.TeamEvaluation\n"
)


def _zoo(module: str, args: list[str], cwd: str = ROOT) -> subprocess.CompletedProcess:
    """Run ``python -m <module> <args>`` with one torch thread and return its result."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run(
        [sys.executable, "-m", module, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=240
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


@pytest.mark.expensive
def test_rl_zoo_evaluates_team_episodes_every_agent_steps_and_enjoys(tmp_path):
    conf = tmp_path / "conf.yml"
    conf.write_text(EVAL_YAML.format(policy="MlpPolicy", flatten="true"))
    logs = tmp_path / "logs"
    args = [
        "--algo",
        "ppo",
        "--env",
        "SpreadBias-v0",
        "--gym-packages",
        "penguin_envs",
        "--conf-file",
        str(conf),
    ]
    args += ["-f", str(logs), "--seed", "0", "--eval-freq", "60", "--eval-episodes", "3"]
    args += ["--eval-env-kwargs", "max_cycles:10"]
    _zoo("rl_zoo3.train", args)
    # 6 slots: 300 agent-steps = 50 VecEnv steps, one evaluation every 60 agent-steps (10 steps)
    evaluations = np.load(logs / "ppo" / "SpreadBias-v0_1" / "evaluations.npz")
    assert evaluations["timesteps"].tolist() == [60, 120, 180, 240, 300]
    results = evaluations["results"]
    assert results.shape == (5, 3)  # 3 team episodes each, each reported once
    assert all(len(set(np.round(row, 6))) == 3 for row in results)
    assert (evaluations["ep_lengths"] == 10).all()  # team steps

    args = ["--algo", "ppo", "--env", "SpreadBias-v0", "--gym-packages", "penguin_envs", "-f", str(logs)]
    args += ["--n-envs", "2", "--no-render", "-n", "60", "--reward-log", str(tmp_path / "enjoy")]
    _zoo("rl_zoo3.enjoy", args)
    # one Monitor file per team copy: 60 team steps = 6 episodes of 10 steps in each
    for copy in range(2):
        lines = (tmp_path / "enjoy" / f"{copy}.monitor.csv").read_text().splitlines()
        assert lines[1] == "r,l,t" and len(lines) == 2 + 6


def test_team_episodes_view_reports_each_team_episode_once():
    import gymnasium as gym
    from stable_baselines3.common.env_util import make_vec_env

    import penguin_envs  # noqa: F401  (registers the IDs)
    from penguin_envs.vec_env import AgentSlotsVecEnv
    from penguin_envs.zoo import TeamEpisodesVecEnv

    slots = AgentSlotsVecEnv(make_vec_env(lambda: gym.make("SpreadBias-v0", max_cycles=3), n_envs=2, seed=0))
    view = TeamEpisodesVecEnv(slots)
    assert view.num_envs == 2 and view.n_agents == 3
    obs = view.reset()
    assert obs["positions"].shape[0] == 6  # observations stay one per agent slot
    actions = np.zeros((6, *slots.action_space.shape), dtype=np.float32)
    for _ in range(3):
        _, rewards, dones, infos = view.step(actions)
    assert rewards.shape == (2,) and dones.tolist() == [True, True]
    assert all(info["episode"]["l"] == 3 for info in infos)
