"""The agent-slots VecEnv: layout, own rewards, truncation and bootstrapping, seeding, episode
statistics, and SB3 PPO on it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import random_forces as random_actions
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import penguin_envs
from penguin_envs.mpe.team import MPETeamEnv
from penguin_envs.vec_env import AgentSlotsVecEnv, TeamEnv


@pytest.mark.parametrize("env_id", ["Spread-v0", "SpreadDecoy-v0", "TagSafety-v0"])
@pytest.mark.parametrize("n_envs", [1, 3])
def test_one_slot_per_agent_per_copy_with_its_own_reward(env_id, n_envs):
    venv = penguin_envs.make_vec_env(env_id, n_envs=n_envs, seed=11)
    teams = [MPETeamEnv(env_id) for _ in range(n_envs)]
    assert venv.num_envs == 3 * n_envs
    assert venv.observation_space == teams[0].core.observation_space
    assert venv.action_space == gym.spaces.Box(-1000, 1000, (2,), np.float32)
    obs = venv.reset()
    team_obs = [team.reset(seed=11 + k)[0] for k, team in enumerate(teams)]
    for key in obs:
        np.testing.assert_array_equal(obs[key], np.concatenate([t[key] for t in team_obs]))
    for actions in random_actions(venv, 5):
        obs, rewards, dones, infos = venv.step(actions)
        expected = []
        for k, team in enumerate(teams):
            team_obs, _, _, _, info = team.step(actions[3 * k : 3 * k + 3])
            expected.extend(info["agents_rewards"])
            for key in obs:
                np.testing.assert_array_equal(obs[key][3 * k : 3 * k + 3], team_obs[key])
        np.testing.assert_allclose(rewards, expected, rtol=1e-6)
        assert rewards.dtype == np.float32 and dones.shape == (3 * n_envs,) and not dones.any()
        assert len(infos) == 3 * n_envs


def test_agents_of_a_copy_get_different_rewards():
    venv = penguin_envs.make_vec_env("TagSafety-v0", n_envs=1, seed=0)
    venv.reset()
    core = venv.venv.envs[0].core
    state = core.get_state()
    state["p_pos"][: core.n_agents] = [(0.5, 0.5), (-0.5, 0.5), (-0.5, -0.5)]  # only pursuer 0 inside
    core.set_state(state)
    _, rewards, _, _ = venv.step(np.zeros((3, 2), np.float32))
    assert rewards[0] == pytest.approx(rewards[1] - 15.0)


@pytest.mark.parametrize("max_cycles", [25, 4])
@pytest.mark.parametrize("flatten", [False, True])
def test_truncation_flags_and_terminal_observation(max_cycles, flatten):
    venv = penguin_envs.make_vec_env(
        "SpreadBias-v0", n_envs=2, seed=3, max_cycles=max_cycles, flatten_obs=flatten
    )
    reference = [MPETeamEnv("SpreadBias-v0", max_cycles=max_cycles) for _ in range(2)]
    venv.reset()
    for k, team in enumerate(reference):
        team.reset(seed=3 + k)
    actions = random_actions(venv, max_cycles + 1)
    for t, batch in enumerate(actions):
        obs, _, dones, infos = venv.step(batch)
        last = [team.step(batch[3 * k : 3 * k + 3]) for k, team in enumerate(reference)]
        if t < max_cycles - 1 or t == max_cycles:
            assert not dones.any()
            assert not any("terminal_observation" in info for info in infos)
            continue
        # the cut-off at max_cycles: a truncation that SB3 must bootstrap
        assert dones.all()
        assert all(info["TimeLimit.truncated"] is True for info in infos)
        for slot, info in enumerate(infos):
            terminal = last[slot // 3][0]
            expected = {key: value[slot % 3] for key, value in terminal.items()}
            got = info["terminal_observation"]
            if flatten:
                assert got.shape == venv.observation_space.shape
                np.testing.assert_array_equal(
                    got, np.concatenate([expected[key].ravel() for key in sorted(expected)])
                )
            else:
                for key in expected:
                    np.testing.assert_array_equal(got[key], expected[key])
            assert last[slot // 3][3] is True  # the team env truncated...
            assert last[slot // 3][2] is False  # ...and did not terminate
        # the returned observation is the first of the next episode, not the terminal one
        first = venv.venv.envs[0].core.observe()
        if flatten:
            np.testing.assert_array_equal(obs[:3], np.stack([venv._agent_slice(first, a) for a in range(3)]))
            assert not np.array_equal(obs[:3], np.stack([venv._agent_slice(last[0][0], a) for a in range(3)]))
        else:
            np.testing.assert_array_equal(obs["positions"][:3], first["positions"])
            assert not np.array_equal(obs["positions"][:3], last[0][0]["positions"])


def test_episode_statistics_are_per_agent_returns():
    venv = penguin_envs.make_vec_env("TagSafety-v0", n_envs=2, seed=5, max_cycles=6)
    venv.reset()
    returns = np.zeros(venv.num_envs)
    episodes = []
    for t, batch in enumerate(random_actions(venv, 13)):
        _, rewards, dones, infos = venv.step(batch)
        returns += rewards
        for slot, info in enumerate(infos):
            if "episode" in info:
                assert dones[slot]
                assert info["episode"]["l"] == 6
                assert info["episode"]["r"] == pytest.approx(returns[slot], abs=1e-4)
                episodes.append(info["episode"]["r"])
        returns[dones] = 0.0
        assert ("episode" in infos[0]) == (t in (5, 11))
    assert len(episodes) == 2 * venv.num_envs
    assert len(set(np.round(episodes, 4))) > 1  # not a team total copied to every slot


@pytest.mark.parametrize("env_id", ["SpreadDecoy-v0", "Tag-v0"])
def test_same_seed_same_trajectories(env_id):
    def rollout(seed: int) -> tuple[np.ndarray, np.ndarray]:
        venv = penguin_envs.make_vec_env(env_id, n_envs=2, seed=seed, max_cycles=10)
        obs = [venv.reset()["positions"]]
        rewards = []
        for batch in random_actions(venv, 25):  # crosses two automatic resets
            o, r, _, _ = venv.step(batch)
            obs.append(o["positions"])
            rewards.append(r)
        return np.array(obs), np.array(rewards)

    obs_a, rew_a = rollout(7)
    obs_b, rew_b = rollout(7)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(rew_a, rew_b)
    obs_c, _ = rollout(8)
    assert not np.array_equal(obs_a, obs_c)
    assert not np.array_equal(obs_a[:, :3], obs_a[:, 3:])  # the copies are seeded differently


def test_seed_method_reseeds_the_next_reset():
    venv = penguin_envs.make_vec_env("Spread-v0", n_envs=2)
    assert venv.seed(4) == [4, 5]
    first = venv.reset()["positions"]
    venv.seed(4)
    np.testing.assert_array_equal(venv.reset()["positions"], first)


def _tiny_ppo(env, policy: str, seed: int) -> PPO:
    return PPO(policy, env, n_steps=25, batch_size=75, n_epochs=1, seed=seed, policy_kwargs={"net_arch": [8]})


@pytest.mark.parametrize(("policy", "flatten"), [("MultiInputPolicy", False), ("MlpPolicy", True)])
def test_ppo_with_seed_trains_reproducibly_and_logs_per_agent_returns(policy, flatten):
    th.set_num_threads(1)
    runs = []
    for _ in range(2):
        env = penguin_envs.make_vec_env("SpreadBias-v0", n_envs=1, flatten_obs=flatten, max_cycles=10)
        model = _tiny_ppo(env, policy, seed=0).learn(total_timesteps=150)
        runs.append(
            (
                [info["r"] for info in model.ep_info_buffer],
                th.cat([p.flatten() for p in model.policy.parameters()]),
            )
        )
    (returns_a, params_a), (returns_b, params_b) = runs
    # 150 agent-steps = 2 rollouts of 25 steps x 3 slots; episodes of 10 steps -> 5 per slot
    assert len(returns_a) == 15
    assert returns_a == returns_b
    assert th.equal(params_a, params_b)


def test_ppo_bootstraps_the_truncation():
    """SB3 adds gamma * V(terminal_observation) to the reward of truncated slots: it must see them."""
    env = penguin_envs.make_vec_env("Spread-v0", n_envs=1, seed=0, max_cycles=5)
    model = _tiny_ppo(env, "MultiInputPolicy", seed=0)
    calls = []
    original = model.policy.predict_values
    model.policy.predict_values = lambda obs: calls.append(obs) or original(obs)
    model.learn(total_timesteps=75)
    # one value call per slot per truncation (5 episodes of 5 steps x 3 slots), plus the last value
    assert len(calls) == 5 * 3 + 1


def test_wraps_rl_zoo_style_monitor_vec_env():
    """What rl-zoo builds: SB3's make_vec_env over gym.make with a Monitor per copy."""
    team_venv = sb3_make_vec_env(lambda: gym.make("TagBias-v0", max_cycles=5), n_envs=2, seed=0)
    venv = AgentSlotsVecEnv(team_venv)
    assert venv.num_envs == 6
    assert venv.env_is_wrapped(gym.Wrapper) == [True] * 6
    assert venv.get_attr("n_agents") == [3] * 6
    assert venv.get_attr("n_agents", indices=[4]) == [3]
    assert len(venv.env_method("reset", indices=[0, 1, 2])) == 1  # once per copy
    venv.reset()
    for batch in random_actions(venv, 5):
        _, rewards, dones, infos = venv.step(batch)
    assert dones.all()
    # the Monitor's team-level entry is replaced by each agent's own return
    assert {info["episode"]["l"] for info in infos} == {5}
    team_returns = [venv.venv.envs[k].get_episode_rewards()[-1] for k in range(2)]
    per_agent = np.array([info["episode"]["r"] for info in infos]).reshape(2, 3)
    np.testing.assert_allclose(per_agent.mean(axis=1), team_returns, rtol=1e-5)


@pytest.mark.expensive
def test_subproc_vec_env():
    venv = penguin_envs.make_vec_env("Tag-v0", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    try:
        obs = venv.reset()
        obs, rewards, _, _ = venv.step(random_actions(venv, 1)[0])
        assert obs["positions"].shape == (6, 6, 2) and rewards.shape == (6,)
    finally:
        venv.close()


@pytest.mark.parametrize(
    ("actions", "match"),
    [
        (np.zeros((5, 2)), "shape"),
        (np.zeros((6,)), "shape"),
        (np.zeros((6, 3)), "shape"),
        (np.full((6, 2), np.nan), "finite"),
        (np.full((6, 2), -np.inf), "finite"),
    ],
    ids=["slots", "flat", "3d", "nan", "inf"],
)
def test_bad_actions_raise(actions, match):
    venv = penguin_envs.make_vec_env("Spread-v0", n_envs=2, seed=0)
    venv.reset()
    with pytest.raises(ValueError, match=match):
        venv.step(actions)


def test_rejects_non_team_vec_env():
    with pytest.raises(ValueError, match="team action space"):
        AgentSlotsVecEnv(sb3_make_vec_env("Pendulum-v1", n_envs=1))


@pytest.mark.parametrize("simulator", ["mpe2", "batched"])
def test_nan_action_error_names_the_copy_and_agent(simulator):
    venv = penguin_envs.make_vec_env("Spread-v0", n_envs=2, seed=0, simulator=simulator)
    venv.reset()
    actions = np.zeros((6, 2))
    actions[4, 1] = np.nan
    with pytest.raises(ValueError, match=r"finite .*slot 4 \(copy 1, agent 1\): \[0\.0, nan\]"):
        venv.step(actions)


@pytest.mark.parametrize("env_id", penguin_envs.ENV_IDS)
def test_what_gymnasium_makes_is_a_team_env(env_id: str) -> None:
    made = gym.make(env_id)
    try:
        assert isinstance(made, TeamEnv) and isinstance(made.unwrapped, TeamEnv)
    finally:
        made.close()


def test_an_object_without_step_is_not_a_team_env() -> None:
    """Negative control of the test above: the protocol check sees a missing method."""

    class NoStep:
        observation_space = action_space = gym.spaces.Box(-1, 1, (3, 2))

        def reset(self, *, seed=None, options=None):
            return np.zeros((3, 2)), {}

        def render(self):
            return None

        def close(self):
            return None

    class WithStep(NoStep):
        def step(self, action):
            return np.zeros((3, 2)), 0.0, False, False, {"agents_rewards": (0.0,) * 3}

    assert not isinstance(NoStep(), TeamEnv)
    assert isinstance(WithStep(), TeamEnv)
