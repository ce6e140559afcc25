"""Racetrack-v0 and Roundabout-v0: registration, API checkers, controlled vehicles, per-agent
rewards from each vehicle's own state, the crash policy, episode length, kwargs and seeding."""

from __future__ import annotations

import importlib
import warnings

import gymnasium as gym
import highway_env  # noqa: F401 - registers highway-env's own lowercase IDs
import numpy as np
import pytest
from conftest import highway_team
from gymnasium.utils.env_checker import check_env
from highway_env.envs.racetrack_env import RacetrackEnv
from highway_env.envs.roundabout_env import RoundaboutEnv
from pettingzoo.test import parallel_api_test
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import penguin_envs
from penguin_envs import HIGHWAY_IDS
from penguin_envs.highway.envs import MultiAgentRacetrackEnv, MultiAgentRoundaboutEnv

UPSTREAM = {"Racetrack-v0": ("racetrack-v0", RacetrackEnv), "Roundabout-v0": ("roundabout-v0", RoundaboutEnv)}
CLASSES = {"Racetrack-v0": MultiAgentRacetrackEnv, "Roundabout-v0": MultiAgentRoundaboutEnv}
#: Short episodes for the checkers: 5 steps of each env.
SHORT = {"Racetrack-v0": {"duration": 1.0}, "Roundabout-v0": {"duration": 5}}


def team(env_id: str, seed: int = 0, **kwargs):
    return highway_team(CLASSES[env_id], seed, **kwargs)


def place(vehicle, position, heading) -> None:
    """Teleport a vehicle and let highway-env update its lane."""
    vehicle.position = np.asarray(position, dtype=np.float64)
    vehicle.heading = float(heading)
    vehicle.on_state_update()


def place_on_lane(env, vehicle, lane_index, longitudinal: float, lateral: float = 0.0) -> None:
    lane = env.road.network.get_lane(lane_index)
    place(vehicle, lane.position(longitudinal, lateral), lane.heading_at(longitudinal))


def racetrack_oracle(env, vehicle, action: np.ndarray) -> float:
    """Upstream's racetrack reward, re-derived from the vehicle's own state (RacetrackEnv._reward)."""
    c = env.config
    _, lateral = vehicle.lane.local_coordinates(vehicle.position)
    reward = (
        c["lane_centering_reward"] / (1 + c["lane_centering_cost"] * lateral**2)
        + c["action_reward"] * np.linalg.norm(action)
        + c["collision_reward"] * vehicle.crashed
    )
    reward = (reward - c["collision_reward"]) / (1 - c["collision_reward"])
    return reward * vehicle.on_road


def roundabout_oracle(env, vehicle, action: int) -> float:
    """Upstream's roundabout reward, re-derived from the vehicle's own state (RoundaboutEnv._reward)."""
    c = env.config
    reward = (
        c["collision_reward"] * vehicle.crashed
        + c["high_speed_reward"] * vehicle.speed_index / 2
        + c["lane_change_reward"] * (action in (0, 2))
    )
    reward = (reward - c["collision_reward"]) / (c["high_speed_reward"] - c["collision_reward"])
    return reward * vehicle.on_road


def oracle(env, vehicle, action) -> float:
    if isinstance(env, MultiAgentRacetrackEnv):
        return racetrack_oracle(env, vehicle, action)
    return roundabout_oracle(env, vehicle, action)


def keep_lane(obs: dict[str, np.ndarray]) -> np.ndarray:
    """A proportional lane keeper on node 0's lateral and heading offsets (racetrack steering)."""
    features = obs["features"][:, 0]
    return np.clip(-3.0 * (features[:, 4] + features[:, 5]), -1, 1)[:, None].astype(np.float32)


def idle(env_id: str, obs: dict[str, np.ndarray]) -> np.ndarray:
    n = obs["mask"].shape[0]
    return keep_lane(obs) if env_id == "Racetrack-v0" else np.ones(n, dtype=np.int64)


# -- registration ------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
def test_registered_without_shadowing_highway_envs(env_id):
    upstream_id, upstream_class = UPSTREAM[env_id]
    assert gym.spec(env_id).entry_point == f"penguin_envs.highway.envs:{CLASSES[env_id].__name__}"
    assert gym.spec(upstream_id).entry_point == f"{upstream_class.__module__}:{upstream_class.__name__}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # highway-env's "v1 exists" deprecation notice
        upstream = gym.make(upstream_id).unwrapped
    assert type(upstream) is upstream_class
    assert upstream.config["observation"]["type"] != "VehicleGraph"
    assert isinstance(gym.make(env_id).unwrapped, CLASSES[env_id])


def test_registration_is_idempotent_and_survives_reloads():
    before = {env_id: gym.spec(env_id) for env_id in (*HIGHWAY_IDS, "racetrack-v0", "roundabout-v0")}
    importlib.reload(penguin_envs)
    penguin_envs.register_envs()
    importlib.reload(highway_env)
    assert all(gym.spec(env_id) is spec for env_id, spec in before.items())
    assert penguin_envs.HIGHWAY_IDS == ("Racetrack-v0", "Roundabout-v0")
    assert not set(HIGHWAY_IDS) & set(penguin_envs.MPE_IDS)


# -- API checkers ------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
def test_team_env_passes_check_env(env_id):
    env = gym.make(env_id, **SHORT[env_id])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unbounded positions; SB3's "is it an image?" notes
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped)


@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
def test_parallel_env_passes_parallel_api_test(env_id):
    env = penguin_envs.parallel_env(env_id)
    parallel_api_test(env, num_cycles=12)  # also sets max_cycles=12: episodes of 12 steps
    assert env.max_cycles == 12


@pytest.mark.parametrize(
    ("env_id", "agent_space"),
    [("Racetrack-v0", gym.spaces.Box(-1, 1, (1,), np.float32)), ("Roundabout-v0", gym.spaces.Discrete(5))],
)
def test_team_env_convention(env_id, agent_space):
    env = gym.make(env_id)
    n_nodes = {"Racetrack-v0": 5, "Roundabout-v0": 8}[env_id]
    assert env.observation_space["positions"].shape == (2, n_nodes, 2)
    assert env.observation_space["vectors"].shape == (2, n_nodes, 2, 2)
    assert env.observation_space["features"].shape == (2, n_nodes, 8)
    assert env.observation_space["mask"].shape == (2, n_nodes)
    assert env.unwrapped.agent_action_space == agent_space
    obs, info = env.reset(seed=0)
    assert obs in env.observation_space
    assert set(info) == {"agents_crashed", "agents_on_road", "agents_speeds"}
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(idle(env_id, obs))
        assert obs in env.observation_space
        assert isinstance(reward, float) and reward == pytest.approx(np.mean(info["agents_rewards"]))
        assert len(info["agents_rewards"]) == len(info["agents_terminated"]) == 2
        assert len(info["agents_reward_terms"]) == 2 and "collision_reward" in info["agents_reward_terms"][0]
        assert not terminated and not truncated


@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
def test_spaces_are_the_same_objects_across_resets(env_id):
    env = team(env_id)
    spaces = (env.observation_space, env.action_space, env.agent_observation_space, env.agent_action_space)
    env.reset(seed=1)
    assert (
        env.observation_space,
        env.action_space,
        env.agent_observation_space,
        env.agent_action_space,
    ) == spaces
    assert all(a is b for a, b in zip(spaces, (env.observation_space, env.action_space)))


# -- controlled vehicles -----------------------------------------------------------------------
@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
@pytest.mark.parametrize("n", [1, 3, 5])
def test_controlled_vehicle_count_is_honoured(env_id, n):
    env = gym.make(env_id, controlled_vehicles=n, observed_vehicles=n + 4)  # room to see everyone
    obs, _ = env.reset(seed=n)
    base = env.unwrapped
    vehicles = base.controlled_vehicles
    assert len(vehicles) == n and len({id(v) for v in vehicles}) == n
    assert all(any(v is w for w in base.road.vehicles) for v in vehicles)
    assert env.action_space.shape[0] == n and obs["mask"].shape[0] == n
    positions = np.array([v.position for v in vehicles])
    gaps = np.linalg.norm(positions[:, None] - positions[None], axis=-1) + np.eye(n) * 1e9
    assert gaps.min() >= 10.0  # spawned clear of each other
    assert all(v.on_road for v in vehicles)
    # each agent is node 0 of its own graph, and sees its n - 1 teammates flagged as such
    expected = (positions - base.road_origin) / base.config["length_scale"]
    np.testing.assert_allclose(obs["positions"][:, 0], expected, atol=1e-5)
    assert np.all(obs["features"][:, 0, 0] == 1)
    np.testing.assert_array_equal(obs["features"][:, :, 1].sum(axis=1), n - 1)
    par = penguin_envs.parallel_env(env_id, controlled_vehicles=n, observed_vehicles=n + 4)
    par_obs, _ = par.reset(seed=n)
    assert par.possible_agents == [f"agent_{i}" for i in range(n)] and len(par_obs) == n
    np.testing.assert_array_equal(par_obs[f"agent_{n - 1}"]["positions"], obs["positions"][n - 1])


def test_roundabout_agents_enter_from_every_entry_in_ring_order():
    env = team("Roundabout-v0", controlled_vehicles=5)
    entries = [v.lane_index[:2] for v in env.controlled_vehicles]
    assert entries == [("ser", "ses"), ("eer", "ees"), ("ner", "nes"), ("wer", "wes"), ("ser", "ses")]
    exits = [v.route[-1][1] for v in env.controlled_vehicles]
    assert exits == ["nxs", "wxs", "sxs", "exs", "nxs"]  # straight across, as upstream's ego
    south = [env.controlled_vehicles[i] for i in (0, 4)]
    assert np.linalg.norm(south[0].position - south[1].position) == pytest.approx(20.0)


@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
@pytest.mark.parametrize("seed", [0, 1])
def test_one_controlled_vehicle_reproduces_upstream_exactly(env_id, seed):
    upstream_id, _ = UPSTREAM[env_id]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        upstream = gym.make(upstream_id).unwrapped
    ours = team(env_id, seed=seed, controlled_vehicles=1)
    upstream.reset(seed=seed)
    for k in range(4):
        action = np.array([0.3 * np.sin(k)], np.float32) if env_id == "Racetrack-v0" else k % 5
        _, up_reward, up_terminated, _, _ = upstream.step(action)
        _, reward, terminated, _, info = ours.step(np.array([action]))
        assert len(upstream.road.vehicles) == len(ours.road.vehicles)
        for a, b in zip(upstream.road.vehicles, ours.road.vehicles):
            np.testing.assert_array_equal(a.position, b.position)
        assert info["agents_rewards"][0] == reward == pytest.approx(up_reward, abs=1e-12)
        assert terminated == up_terminated
        if terminated:
            break


# -- per-agent rewards -------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("laterals", "actions"),
    [
        ((0.0, 1.5), (0.0, 0.0)),
        ((0.0, 0.0), (0.0, 0.8)),
        ((-1.0, 0.5), (0.4, -0.2)),
        ((0.0, 1.0, 2.0), (0.0,) * 3),
    ],
)
def test_racetrack_rewards_are_each_vehicles_own(laterals, actions):
    env = team("Racetrack-v0", controlled_vehicles=len(laterals))
    for i, (vehicle, lateral) in enumerate(zip(env.controlled_vehicles, laterals)):
        place_on_lane(env, vehicle, ("a", "b", i % 2), 5.0 + 15.0 * i, lateral)
    action = np.array(actions, np.float32)[:, None]
    _, reward, _, _, info = env.step(action)
    expected = [racetrack_oracle(env, v, a) for v, a in zip(env.controlled_vehicles, action)]
    np.testing.assert_allclose(info["agents_rewards"], expected, atol=1e-9)
    assert len(set(np.round(expected, 6))) == len(expected)  # the situations differ, so must the rewards
    assert reward == pytest.approx(np.mean(expected))
    for terms, vehicle, a in zip(info["agents_reward_terms"], env.controlled_vehicles, action):
        assert terms["action_reward"] == pytest.approx(np.linalg.norm(a))
        assert terms["on_road_reward"] == vehicle.on_road


@pytest.mark.parametrize("actions", [(3, 4), (3, 0), (1, 2), (4, 3, 0)])
def test_roundabout_rewards_are_each_vehicles_own(actions):
    env = team("Roundabout-v0", controlled_vehicles=len(actions))
    _, reward, _, _, info = env.step(np.array(actions))
    expected = [roundabout_oracle(env, v, a) for v, a in zip(env.controlled_vehicles, actions)]
    np.testing.assert_allclose(info["agents_rewards"], expected, atol=1e-12)
    assert len(set(np.round(expected, 9))) == len(expected)
    assert reward == pytest.approx(np.mean(expected))
    speed_index = {3: 2, 4: 0}  # FASTER / SLOWER from 8 m/s among target speeds [0, 8, 16]
    for vehicle, a in zip(env.controlled_vehicles, actions):
        assert vehicle.speed_index == speed_index.get(a, 1)


# -- crash policy ------------------------------------------------------------------------------
def crash_into_traffic(env, agent: int) -> None:
    """Put controlled vehicle ``agent`` on top of a traffic vehicle: they collide in the next frame."""
    controlled = {id(v) for v in env.controlled_vehicles}
    traffic = next(v for v in env.road.vehicles if id(v) not in controlled)
    place(env.controlled_vehicles[agent], traffic.position + 0.5 * traffic.direction, traffic.heading)


OFF_ROAD = {"Racetrack-v0": (20.0, 40.0), "Roundabout-v0": (60.0, 60.0)}


@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
@pytest.mark.parametrize("agent", [0, 1])
def test_a_crash_ends_the_episode_for_all_with_own_rewards(env_id, agent):
    env = team(env_id, seed=2)
    if env_id == "Racetrack-v0":  # keep the other agent well clear on the first straight
        place_on_lane(env, env.controlled_vehicles[1 - agent], ("a", "b", 0), 5.0)
    crash_into_traffic(env, agent)
    action = np.zeros((2, 1), np.float32) if env_id == "Racetrack-v0" else np.ones(2, np.int64)
    _, _, terminated, truncated, info = env.step(action)
    assert terminated and not truncated
    own = [i == agent for i in range(2)]
    assert list(info["agents_terminated"]) == own == list(info["agents_crashed"])
    expected = [oracle(env, v, a) for v, a in zip(env.controlled_vehicles, action)]
    np.testing.assert_allclose(info["agents_rewards"], expected, atol=1e-9)
    assert info["agents_reward_terms"][agent]["collision_reward"] == 1.0
    assert info["agents_rewards"][agent] < info["agents_rewards"][1 - agent]
    # the PettingZoo view ends every agent together
    par = penguin_envs.parallel_env(env_id)
    par.reset(seed=2)
    if env_id == "Racetrack-v0":
        place_on_lane(par.team, par.team.controlled_vehicles[1 - agent], ("a", "b", 0), 5.0)
    crash_into_traffic(par.team, agent)
    _, rewards, terminations, truncations, infos = par.step(dict(zip(par.agents, action)))
    assert all(terminations.values()) and not any(truncations.values()) and par.agents == []
    assert [infos[a]["own_terminal"] for a in par.possible_agents] == own
    np.testing.assert_allclose(list(rewards.values()), expected, atol=1e-9)


@pytest.mark.parametrize(("env_id", "terminates"), [("Racetrack-v0", True), ("Roundabout-v0", False)])
def test_off_road_pays_zero_and_ends_the_racetrack_only(env_id, terminates):
    env = team(env_id, seed=0)
    place(env.controlled_vehicles[1], OFF_ROAD[env_id], 0.0)
    assert not env.controlled_vehicles[1].on_road
    action = np.zeros((2, 1), np.float32) if env_id == "Racetrack-v0" else np.ones(2, np.int64)
    _, _, terminated, _, info = env.step(action)
    assert info["agents_on_road"] == (True, False)
    assert info["agents_rewards"][1] == 0.0 and info["agents_rewards"][0] > 0.0
    assert terminated is terminates and info["agents_terminated"] == (False, terminates)


# -- episode length ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("env_id", "kwargs", "steps"),
    [
        ("Racetrack-v0", {}, 1500),
        ("Roundabout-v0", {}, 11),
        ("Racetrack-v0", {"duration": 1.6}, 8),  # upstream's float clock would run 9
        ("Roundabout-v0", {"duration": 3}, 3),
        ("Racetrack-v0", {"duration": 2, "policy_frequency": 3}, 6),
    ],
)
def test_episode_length_in_whole_policy_steps(env_id, kwargs, steps):
    env = team(env_id, **kwargs)
    assert env.max_episode_steps == steps
    if steps > 20:
        return
    obs = env.observation_type.observe()
    for k in range(steps):
        obs, _, terminated, truncated, _ = env.step(idle(env_id, obs))
        assert not terminated
        assert truncated == (k == steps - 1)


# -- configuration -----------------------------------------------------------------------------
MAKERS = {
    "gym.make": gym.make,
    "parallel_env": penguin_envs.parallel_env,
    "make_vec_env": penguin_envs.make_vec_env,
}


@pytest.mark.parametrize("make", MAKERS.values(), ids=MAKERS.keys())
@pytest.mark.parametrize(
    ("env_id", "kwargs", "suggestion"),
    [
        ("Racetrack-v0", {"controled_vehicles": 2}, "controlled_vehicles"),
        ("Roundabout-v0", {"lenght_scale": 10.0}, "length_scale"),
        ("Roundabout-v0", {"observation": {"type": "Kinematics"}}, None),
        ("Racetrack-v0", {"n_agents": 3}, None),
    ],
)
def test_unknown_kwargs_name_the_valid_ones(make, env_id, kwargs, suggestion):
    with pytest.raises(TypeError, match="Valid keyword arguments: .*controlled_vehicles") as error:
        make(env_id, **kwargs)
    assert env_id in str(error.value)
    if suggestion:
        assert f"did you mean {suggestion!r}" in str(error.value)


@pytest.mark.parametrize(
    ("env_id", "kwargs", "fragment"),
    [
        ("Racetrack-v0", {"controlled_vehicles": 0}, "controlled_vehicles=0 must be an integer >= 1"),
        ("Roundabout-v0", {"controlled_vehicles": 17}, "controlled_vehicles=17 must be <= 16"),
        ("Roundabout-v0", {"controlled_vehicles": 2.0}, "controlled_vehicles=2.0"),
        ("Racetrack-v0", {"length_scale": -1.0}, "length_scale=-1.0 must be a finite number > 0"),
        ("Roundabout-v0", {"velocity_scale": np.inf}, "velocity_scale=inf"),
        ("Racetrack-v0", {"origin": (1.0,)}, "origin=(1.0,)"),
        ("Racetrack-v0", {"action": {"type": "MultiAgentAction"}}, "action="),
        ("Roundabout-v0", {"duration": 0}, "duration=0"),
        ("Racetrack-v0", {"spawn_distance": -1.0}, "spawn_distance=-1.0"),
        ("Roundabout-v0", {"observed_vehicles": -1}, "observed_vehicles=-1"),
    ],
)
def test_bad_values_name_the_kwarg(env_id, kwargs, fragment):
    with pytest.raises(ValueError, match=f"{env_id}: {fragment}".replace("(", r"\(").replace(")", r"\)")):
        CLASSES[env_id](**kwargs)


def test_a_racetrack_too_full_to_spawn_says_so():
    with pytest.raises(RuntimeError, match="no clear spawn point .* spawn_distance=40.0"):
        MultiAgentRacetrackEnv(controlled_vehicles=40, spawn_distance=40.0)


def test_config_dict_highway_style_and_kwargs_win():
    env = gym.make("Racetrack-v0", config={"controlled_vehicles": 3, "duration": 7}, duration=2).unwrapped
    assert env.n_agents == 3 and env.config["duration"] == 2 and env.max_episode_steps == 10
    with pytest.raises(ValueError, match="render_mode"):
        MultiAgentRoundaboutEnv(render_mode="ascii")


@pytest.mark.parametrize(
    ("env_id", "action", "match"),
    [
        ("Racetrack-v0", np.zeros((2,), np.float32), r"shape \(2, 1\)"),
        ("Racetrack-v0", np.full((2, 1), np.nan, np.float32), "finite"),
        ("Roundabout-v0", np.array([1, 5]), r"\[0, 5\)"),
        ("Roundabout-v0", np.array([1.0, 2.0]), "2 integers"),
        ("Roundabout-v0", np.array([1, 2, 3]), "2 integers"),
    ],
)
def test_bad_actions_raise(env_id, action, match):
    env = team(env_id)
    with pytest.raises(ValueError, match=match):
        env.step(action)


# -- seeding and rendering ---------------------------------------------------------------------
@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
def test_same_seed_same_episode(env_id):
    def rollout(seed: int) -> list[np.ndarray]:
        env = gym.make(env_id)
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        out = [obs["positions"]]
        for _ in range(3):
            obs, reward, terminated, _, _ = env.step(env.action_space.sample())
            out += [obs["positions"], np.array([reward])]
            if terminated:
                break
        return out

    first, again, other = rollout(4), rollout(4), rollout(5)
    assert len(first) == len(again) and all(np.array_equal(a, b) for a, b in zip(first, again))
    assert not np.array_equal(first[0], other[0])


@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
def test_rgb_array_rendering_even_with_the_dummy_video_driver(env_id, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # highway-env itself would draw nothing then
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (600, 600, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()
    env.close()
