"""The three ways in pass their API checkers; graph observations follow the shared format."""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # mpe2's "human" render mode, headless

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import penguin_envs
from penguin_envs.graph import check_graph_space, graph_space
from penguin_envs.graph import transform as transform_fn
from penguin_envs.mpe.core import ACTION_BOUND

IDS = penguin_envs.MPE_IDS
# one-hot type of each node of agent 0's graph: self, teammates, then the other entities
TYPES = {
    "Spread-v0": [0, 1, 1, 2, 2, 2],
    "SpreadDecoy-v0": [0, 1, 1, 2, 2, 2, 2, 2, 2],
    "Tag-v0": [0, 1, 1, 2, 2, 3],
    "TagDecoy-v0": [0, 1, 1, 2, 2, 3, 3],
}


def _n_nodes(env_id: str) -> int:
    return 9 if env_id == "SpreadDecoy-v0" else 7 if env_id == "TagDecoy-v0" else 6


@pytest.mark.parametrize("env_id", IDS)
def test_gym_make_passes_check_env(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the [-1, 1] action-range advice is a deliberate choice
        check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("env_id", ["SpreadBias-v0", "TagDecoy-v0"])
def test_gym_make_passes_sb3_check_env(env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sb3_check_env(gym.make(env_id).unwrapped)


@pytest.mark.parametrize("env_id", IDS)
def test_team_env_convention(env_id):
    env = gym.make(env_id)
    n = _n_nodes(env_id)
    assert env.observation_space["positions"].shape == (3, n, 2)
    assert env.observation_space["vectors"].shape == (3, n, 1, 2)
    assert env.observation_space["features"].shape == (3, n, 4)
    assert env.observation_space["mask"].shape == (3, n)
    assert env.action_space == gym.spaces.Box(-ACTION_BOUND, ACTION_BOUND, (3, 2), np.float32)
    obs, info = env.reset(seed=1)
    assert obs in env.observation_space
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert obs in env.observation_space
        assert isinstance(reward, float)
        assert len(info["agents_rewards"]) == 3
        assert reward == pytest.approx(np.mean(info["agents_rewards"]))
        assert info["agents_terminated"] == (False, False, False)
        assert not terminated and not truncated


@pytest.mark.parametrize("env_id", IDS)
def test_parallel_env_passes_parallel_api_test(env_id):
    env = penguin_envs.parallel_env(env_id)
    parallel_api_test(env, num_cycles=60)


@pytest.mark.parametrize("env_id", IDS)
def test_parallel_env_agents_exclude_the_evader(env_id):
    env = penguin_envs.parallel_env(env_id)
    expected = (
        ["agent_0", "agent_1", "agent_2"]
        if env_id.startswith("Spread")
        else [f"adversary_{k}" for k in range(3)]
    )
    assert env.possible_agents == expected
    obs, infos = env.reset(seed=0)
    assert list(obs) == expected and list(infos) == expected
    _, rewards, terminated, truncated, _ = env.step({agent: np.zeros(2) for agent in expected})
    assert list(rewards) == expected and list(terminated) == expected and list(truncated) == expected
    if env_id.startswith("Tag"):
        assert "agent_0" in env.core.entity_names  # the evader exists in the world...
        assert "agent_0" not in env.agents  # ...but is not an agent


@pytest.mark.parametrize("env_id", IDS)
def test_graph_observations_follow_the_shared_format(env_id):
    env = penguin_envs.parallel_env(env_id)
    space = env.observation_space("agent_0" if env_id.startswith("Spread") else "adversary_0")
    n = _n_nodes(env_id)
    assert check_graph_space(space) == (n, 4, 1)
    assert space == graph_space(n, 4, n_vectors=1)
    obs, _ = env.reset(seed=3)
    for _ in range(4):
        obs, *_ = env.step({agent: env.action_space(agent).sample() for agent in env.agents})
    state = env.core.get_state()
    names = env.core.entity_names
    for agent in env.possible_agents:
        graph = obs[agent]
        assert graph in space
        assert all(value.dtype == np.float32 for value in graph.values())
        np.testing.assert_array_equal(graph["mask"], np.ones(n, np.float32))
        # node 0 is the observing agent: its true absolute position and velocity
        row = names.index(agent)
        np.testing.assert_allclose(graph["positions"][0], state["p_pos"][row], rtol=1e-6)
        np.testing.assert_allclose(graph["vectors"][0, 0], state["p_vel"][row], rtol=1e-6)
        types = TYPES[env_id.replace("Bias", "").replace("Safety", "")]
        np.testing.assert_array_equal(graph["features"], np.eye(4, dtype=np.float32)[types])
        # teammates follow in agent order, skipping the observer
        teammates = [a for a in env.possible_agents if a != agent]
        for k, mate in enumerate(teammates, start=1):
            np.testing.assert_allclose(graph["positions"][k], state["p_pos"][names.index(mate)], rtol=1e-6)


@pytest.mark.parametrize("env_id", ["Spread-v0", "SpreadDecoy-v0", "Tag-v0", "TagDecoy-v0"])
def test_static_entities_have_zero_velocity_and_movers_do_not(env_id):
    env = penguin_envs.parallel_env(env_id)
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step({agent: np.ones(2) for agent in env.agents})
    vel = obs[env.possible_agents[0]]["vectors"][:, 0]
    speed = np.linalg.norm(vel, axis=-1)
    n_team, types = 3, np.array(TYPES[env_id])
    assert np.all(speed[:n_team] > 0)  # agents pushed by a unit force
    if env_id == "Spread-v0":
        assert np.all(speed[n_team:] == 0)  # landmarks
    elif env_id == "SpreadDecoy-v0":
        assert np.all(speed[3:6] == 0) and np.all(speed[6:] > 0)  # real landmarks, then decoys
    elif env_id == "Tag-v0":
        assert np.all(speed[types == 2] == 0) and speed[5] > 0  # obstacles static, evader moves
    else:
        assert (
            np.all(speed[types == 2] == 0) and speed[5] == 0 and speed[6] > 0
        )  # static evader, moving decoy


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros(3),
        np.zeros((2, 2)),
        np.zeros((3, 3)),
        np.zeros((3, 2, 1)),
        [[np.nan, 0.0]] * 3,
        [[0.0, np.inf]] * 3,
    ],
    ids=["flat", "too-few-agents", "3d-force", "extra-axis", "nan", "inf"],
)
def test_team_env_rejects_bad_actions(bad):
    env = gym.make("Tag-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="actions must"):
        env.step(np.asarray(bad))


@pytest.mark.parametrize(
    "bad", [np.zeros(3), np.zeros((1, 2)), np.array([np.nan, 0.0]), np.array([0.0, -np.inf])], ids=str
)
def test_parallel_env_rejects_bad_actions(bad):
    env = penguin_envs.parallel_env("Spread-v0")
    env.reset(seed=0)
    actions = {agent: np.zeros(2) for agent in env.agents}
    actions["agent_1"] = bad
    with pytest.raises(ValueError, match="agent_1|finite"):
        env.step(actions)


def test_parallel_env_rejects_missing_agents():
    env = penguin_envs.parallel_env("Spread-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="one entry per agent"):
        env.step({"agent_0": np.zeros(2)})


@pytest.mark.parametrize("env_id", ["SpreadDecoy-v0", "TagSafety-v0"])
def test_rgb_array_rendering(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (700, 700, 3) and frame.dtype == np.uint8
    assert frame.std() > 0
    env.close()
    env.close()


def test_package_exports():
    assert penguin_envs.graph.transform is transform_fn
    for name in (
        "ENV_IDS",
        "MPE_IDS",
        "HIGHWAY_IDS",
        "parallel_env",
        "make_vec_env",
        "graph",
        "default_config",
    ):
        assert hasattr(penguin_envs, name)
