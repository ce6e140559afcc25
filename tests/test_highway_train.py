"""The highway envs through the agent-slots VecEnv, PPO with every graph policy, and the train and
enjoy drivers (tiny budgets: highway-env is slow)."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

import penguin_envs
import sb3_penguin  # noqa: F401 - registers the policy aliases
from penguin_envs import HIGHWAY_IDS
from penguin_envs.highway.config import env_class
from penguin_envs.vec_env import AgentSlotsVecEnv

SHORT = {"Racetrack-v0": {"duration": 1.0}, "Roundabout-v0": {"duration": 3}}  # 5 and 3 steps
LENGTH = {"Racetrack-v0": 5, "Roundabout-v0": 3}
POLICIES = ("PenguinPolicy", "E2GN2Policy", "EGNNPolicy", "GNNPolicy")


def keep_going(env_id: str, n_slots: int) -> np.ndarray:
    """Straight ahead (racetrack) or IDLE (roundabout) for every slot."""
    return np.zeros((n_slots, 1), np.float32) if env_id == "Racetrack-v0" else np.ones(n_slots, np.int64)


@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
@pytest.mark.parametrize(("n_envs", "n_agents"), [(1, 2), (2, 3)])
def test_one_slot_per_vehicle_per_copy_with_its_own_reward(env_id, n_envs, n_agents):
    venv = penguin_envs.make_vec_env(env_id, n_envs=n_envs, seed=0, controlled_vehicles=n_agents)
    assert isinstance(venv, AgentSlotsVecEnv) and venv.num_envs == n_envs * n_agents
    team = venv.venv.envs[0]
    assert venv.action_space == team.agent_action_space
    assert venv.observation_space == team.agent_observation_space
    obs = venv.reset()
    assert obs["positions"].shape == (n_envs * n_agents, *team.agent_observation_space["positions"].shape)
    _, rewards, dones, infos = venv.step(keep_going(env_id, venv.num_envs))
    # the same copies stepped by hand: copy c is seeded 0 + c, and slot c * A + i is its agent i
    expected = []
    for copy in range(n_envs):
        env = env_class(env_id)(controlled_vehicles=n_agents)
        env.reset(seed=copy)
        expected += env.step(keep_going(env_id, n_agents))[-1]["agents_rewards"]
    np.testing.assert_allclose(rewards, expected, atol=1e-6)
    assert not dones.any() and all("agents_rewards" not in info for info in infos)


@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
def test_truncation_flags_terminal_observation_and_episode_stats(env_id):
    venv = penguin_envs.make_vec_env(env_id, n_envs=2, seed=0, **SHORT[env_id])
    venv.reset()
    returns = np.zeros(4)
    for k in range(LENGTH[env_id]):
        obs, rewards, dones, infos = venv.step(keep_going(env_id, 4))
        returns += rewards
        assert dones.all() == (k == LENGTH[env_id] - 1) and (dones.all() or not dones.any())
    for slot, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        terminal = info["terminal_observation"]
        assert set(terminal) == set(obs) and terminal["positions"].shape == obs["positions"].shape[1:]
        assert not np.array_equal(terminal["positions"], obs["positions"][slot])  # obs is the next episode's
        assert info["episode"]["l"] == LENGTH[env_id]
        assert info["episode"]["r"] == pytest.approx(returns[slot], abs=1e-5)


@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
def test_a_crash_ends_every_slot_of_its_copy_only(env_id):
    venv = penguin_envs.make_vec_env(env_id, n_envs=2, seed=2)
    venv.reset()
    env = venv.venv.envs[0]
    controlled = {id(v) for v in env.controlled_vehicles}
    traffic = next(v for v in env.road.vehicles if id(v) not in controlled)
    vehicle = env.controlled_vehicles[1]
    vehicle.position = traffic.position + 0.5 * traffic.direction
    vehicle.heading = traffic.heading
    vehicle.on_state_update()
    _, rewards, dones, infos = venv.step(keep_going(env_id, 4))
    assert dones.tolist() == [True, True, False, False]
    assert [info.get("TimeLimit.truncated") for info in infos[:2]] == [False, False]
    assert all("terminal_observation" in info and info["episode"]["l"] == 1 for info in infos[:2])
    assert rewards[1] < rewards[0]  # the crashed vehicle's own collision term


@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
def test_same_seed_same_slots(env_id):
    def rollout() -> list[np.ndarray]:
        venv = penguin_envs.make_vec_env(env_id, n_envs=2, seed=3)
        out = [venv.reset()["positions"]]
        for _ in range(2):
            obs, rewards, _, _ = venv.step(np.stack([venv.action_space.sample() for _ in range(4)]))
            out += [obs["positions"], rewards]
        return out

    assert all(np.array_equal(a, b) for a, b in zip(rollout(), rollout()))


@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
@pytest.mark.parametrize("policy", POLICIES)
def test_ppo_trains_every_graph_policy(env_id, policy):
    venv = VecMonitor(penguin_envs.make_vec_env(env_id, n_envs=1, seed=0, **SHORT[env_id]))
    model = PPO(policy, venv, n_steps=8, batch_size=8, n_epochs=2, seed=0, verbose=0)
    assert model.policy.action_head == "invariant"  # steering and meta-actions are read from h_0
    model.learn(16)
    assert model.num_timesteps == 16
    obs = venv.reset()
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (2, *venv.action_space.shape)
    assert all(actions[i] in venv.action_space for i in range(2))


@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
@pytest.mark.parametrize("flatten", [False, True])
def test_sb3_mlp_baseline(env_id, flatten):
    venv = penguin_envs.make_vec_env(env_id, n_envs=1, seed=0, flatten_obs=flatten, **SHORT[env_id])
    policy = "MlpPolicy" if flatten else "MultiInputPolicy"
    model = PPO(policy, venv, n_steps=4, batch_size=8, n_epochs=1, seed=0, policy_kwargs={"net_arch": [8]})
    model.learn(8)
    assert model.num_timesteps == 8
    actions, _ = model.predict(venv.reset(), deterministic=True)
    assert actions.shape == (venv.num_envs, *venv.action_space.shape)
    assert all(action in venv.action_space for action in actions)


def test_rl_zoo_style_monitor_vec_env_of_gym_make():
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor

    venv = AgentSlotsVecEnv(DummyVecEnv([lambda: Monitor(gym.make("Roundabout-v0", duration=2))] * 2))
    assert venv.num_envs == 4 and venv.action_space.n == 5
    venv.reset()
    for _ in range(2):
        _, _, dones, infos = venv.step(np.ones(4, np.int64))
    assert dones.all() and all(isinstance(info["episode"]["r"], float) for info in infos)


@pytest.mark.filterwarnings("ignore:You have specified a mini-batch size")  # 1 copy, the YAML's 44
def test_train_and_enjoy_drivers_on_roundabout(tmp_path):
    from sb3_penguin.experiments.enjoy import record
    from sb3_penguin.experiments.run_config import RunConfig
    from sb3_penguin.experiments.train import train

    config = RunConfig.resolve(
        env_id="Roundabout-v0", policy="penguin", steps=22, copies=1, env_kwargs={"duration": 2}
    )
    run = train(config=config, log_root=tmp_path, progress_bar=False, verbose=0)
    assert (run / "model.zip").exists() and (run / "monitor.csv").exists()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gif, returns = record(run, episodes=1)
    assert gif.exists() and gif.stat().st_size > 0 and len(returns) == 1


@pytest.mark.expensive
def test_rl_zoo_trains_roundabout_with_the_real_yaml(tmp_path):
    """rl-zoo with zoo_configs/penguin.yml: 8 copies x 2 vehicles x 11 steps = one 176-sample update."""
    root = Path(__file__).resolve().parents[1]
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "Roundabout-v0", "-n", "176"]
    cmd += ["--gym-packages", "penguin_envs", "--conf-file", str(root / "zoo_configs" / "penguin.yml")]
    cmd += ["-f", str(tmp_path), "--seed", "0", "--eval-freq", "-1", "--log-interval", "1"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "total_timesteps | 176" in result.stdout and "iterations      | 1" in result.stdout
    assert (tmp_path / "ppo" / "Roundabout-v0_1" / "Roundabout-v0.zip").exists()
