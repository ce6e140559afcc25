"""The batched MPE simulator against mpe2, step for step (the JaxMARL approach, tests/mpe/test_mpe.py).

Both simulators start from the same states (the same seeds, or a state copied into both with
``set_state``), get the same actions, and must give the same world states, graph observations
(float64, before the float32 cast), rewards, done flags, ``TimeLimit.truncated``,
``terminal_observation`` and ``episode`` statistics, to :data:`TOL`. Collision episodes are driven
by scripted actions and assert that contacts happened, so they cannot pass vacuously. The decoys'
random forces come from per-copy generators seeded as the mpe2 simulator seeds its copies, so their
equivalence is checked, not skipped.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import torch as th
from conftest import TOL, TOL32
from conftest import random_forces as random_actions
from stable_baselines3 import PPO

import penguin_envs
from penguin_envs.mpe.batched_vec_env import BatchedMPEVecEnv
from penguin_envs.vec_env import AgentSlotsVecEnv

IDS = penguin_envs.MPE_IDS


def simulators(
    env_id: str, n_envs: int, seed: int, **kwargs: Any
) -> tuple[AgentSlotsVecEnv, BatchedMPEVecEnv]:
    reference = penguin_envs.make_vec_env(env_id, n_envs=n_envs, seed=seed, **kwargs)
    batched = penguin_envs.make_vec_env(env_id, n_envs=n_envs, seed=seed, simulator="batched", **kwargs)
    assert isinstance(reference, AgentSlotsVecEnv) and isinstance(batched, BatchedMPEVecEnv)
    return reference, batched


def cores(reference: AgentSlotsVecEnv) -> list:
    return [env.core for env in reference.venv.envs]


def reference_obs64(reference: AgentSlotsVecEnv) -> dict[str, np.ndarray]:
    """MPECore.observe without its float32 cast, stacked over the copies."""
    positions, vectors = [], []
    for core in cores(reference):
        pos = np.array([entity.state.p_pos for entity in core._obs_entities])
        vel = np.array([entity.state.p_vel for entity in core._obs_entities])
        positions.append((pos + core._shift)[core._perm])
        vectors.append(vel[core._perm][:, :, None, :])
    return {"positions": np.concatenate(positions), "vectors": np.concatenate(vectors)}


class Tracker:
    """Compares the two simulators after each step and records the largest differences."""

    def __init__(self, reference: AgentSlotsVecEnv, batched: BatchedMPEVecEnv) -> None:
        self.reference, self.batched = reference, batched
        self.max_error = {"state": 0.0, "obs64": 0.0, "obs32": 0.0, "reward": 0.0, "episode_r": 0.0}

    def _record(self, key: str, a: Any, b: Any, tol: float) -> None:
        a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        assert a.shape == b.shape, (key, a.shape, b.shape)
        error = float(np.max(np.abs(a - b))) if a.size else 0.0
        self.max_error[key] = max(self.max_error[key], error)
        assert error <= tol, f"{key} differs by {error}"

    def compare_obs(self, obs_ref: Any, obs_bat: Any) -> None:
        if isinstance(obs_ref, dict):
            assert obs_ref.keys() == obs_bat.keys()
            for key in obs_ref:
                assert obs_bat[key].dtype == obs_ref[key].dtype == np.float32
                self._record("obs32", obs_ref[key], obs_bat[key], TOL32)
        else:
            assert obs_bat.dtype == obs_ref.dtype == np.float32
            self._record("obs32", obs_ref, obs_bat, TOL32)

    def compare_state(self) -> None:
        for k, core in enumerate(cores(self.reference)):
            expected, got = core.get_state(), self.batched.get_state(k)
            for key in ("p_pos", "p_vel"):
                self._record("state", expected[key], got[key], TOL)
        expected = reference_obs64(self.reference)
        got = self.batched.observe(np.float64, flatten=False)
        for key in expected:
            self._record("obs64", expected[key], got[key], TOL)

    def step(self, actions: np.ndarray) -> tuple:
        out_ref = self.reference.step(actions)
        out_bat = self.batched.step(actions)
        (obs_r, rew_r, done_r, info_r), (obs_b, rew_b, done_b, info_b) = out_ref, out_bat
        self.compare_obs(obs_r, obs_b)
        assert rew_b.dtype == rew_r.dtype == np.float32
        self._record("reward", rew_r, rew_b, TOL)
        np.testing.assert_array_equal(done_r, done_b)
        assert len(info_r) == len(info_b) == self.reference.num_envs
        for a, b in zip(info_r, info_b):
            assert a.keys() == b.keys()
            assert a["TimeLimit.truncated"] is b["TimeLimit.truncated"]
            if "episode" in a:
                assert a["episode"].keys() == b["episode"].keys() == {"r", "l", "t"}
                assert a["episode"]["l"] == b["episode"]["l"]
                self._record("episode_r", a["episode"]["r"], b["episode"]["r"], TOL)
                self.compare_obs(a["terminal_observation"], b["terminal_observation"])
        self.compare_state()
        return out_ref


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [(env_id, {}) for env_id in IDS]
    + [
        # beyond the paper: more agents (np.sum's pairwise branch from 8 terms), composed asymmetries
        ("Spread-v0", {"n_agents": 9, "local_ratio": 0.3, "obs_bias": (0.1, -0.2), "n_decoys": 2}),
        (
            "Tag-v0",
            {
                "n_agents": 4,
                "n_obstacles": 3,
                "n_decoys": 2,
                "spawn_outside_region": True,
                "safety_penalty": -1.0,
            },
        ),
    ],
    ids=[*IDS, "Spread-9-agents-composed", "Tag-4-pursuers-composed"],
)
def test_seeded_rollouts_match_mpe2(env_id: str, kwargs: dict) -> None:
    """Same seeds, same random actions: 120 steps over 3 episodes with automatic resets."""
    reference, batched = simulators(env_id, n_envs=2, seed=3, max_cycles=40, **kwargs)
    tracker = Tracker(reference, batched)
    tracker.compare_obs(reference.reset(), batched.reset())
    tracker.compare_state()
    n_episodes = 0
    for t, actions in enumerate(random_actions(reference, 120)):
        _, _, dones, infos = tracker.step(actions)
        assert dones.all() == ((t + 1) % 40 == 0) and dones.any() == dones.all()
        n_episodes += sum("episode" in info for info in infos)
    assert n_episodes == 3 * reference.num_envs
    assert all(error <= TOL for key, error in tracker.max_error.items() if key != "obs32")


# -- collision episodes ------------------------------------------------------------------------
def spread_setup(core) -> Callable[[dict[str, np.ndarray]], np.ndarray]:
    """Agents close together, each pushed towards the team's centroid: they keep colliding."""
    state = core.get_state()
    state["p_pos"][:3] = [(-0.2, 0.0), (0.2, 0.05), (0.0, -0.25)]
    state["p_vel"][:3] = [(0.5, 0.0), (-0.5, 0.0), (0.0, 0.5)]
    core.set_state(state)
    rng = np.random.default_rng(1)

    def policy(state: dict[str, np.ndarray]) -> np.ndarray:
        agents = state["p_pos"][:3]
        return 3.0 * (agents.mean(axis=0) - agents) + rng.normal(scale=0.3, size=agents.shape)

    return policy


def tag_setup(core) -> Callable[[dict[str, np.ndarray]], np.ndarray]:
    """Pursuers chase the evader (at full force); pursuer 0 has an obstacle in its way."""
    state = core.get_state()
    names = core.entity_names
    evader = names.index("agent_0")
    if core.config["objective_positions"] is None:
        state["p_pos"][evader] = (0.0, 0.02)
    state["p_pos"][:3] = [(0.9, 0.0), (-0.6, 0.5), (-0.5, -0.6)]
    state["p_pos"][names.index("landmark 0")] = (state["p_pos"][0] + state["p_pos"][evader]) / 2
    state["p_pos"][names.index("landmark 1")] = (-1.5, 1.5)
    state["p_vel"][:] = 0.0
    core.set_state(state)

    def policy(state: dict[str, np.ndarray]) -> np.ndarray:
        return 10.0 * (state["p_pos"][evader] - state["p_pos"][:3])  # clipped to norm 1 by the env

    return policy


@pytest.mark.parametrize("env_id", IDS)
def test_collision_episodes_match_mpe2(env_id: str) -> None:
    """Copied start states and scripted, colliding actions: 120 steps of contact forces."""
    reference, batched = simulators(env_id, n_envs=1, seed=0, max_cycles=150)
    reference.reset()
    batched.reset()
    core = cores(reference)[0]
    policy = (spread_setup if env_id.startswith("Spread") else tag_setup)(core)
    batched.set_state(core.get_state(), 0)
    tracker = Tracker(reference, batched)
    tracker.compare_state()
    names = core.entity_names
    contacts = {"agent-agent": 0, "pursuer-evader": 0, "pursuer-obstacle": 0}
    top_speed, rewards_seen, start = 0.0, [], core.get_state()["p_pos"]
    for _ in range(120):
        state = core.get_state()
        _, rewards, _, _ = tracker.step(policy(state).astype(np.float32))
        rewards_seen.append(rewards)
        pos, vel = core.get_state()["p_pos"], core.get_state()["p_vel"]
        agents = pos[:3]
        gaps = np.linalg.norm(agents[:, None] - agents[None], axis=-1)[np.triu_indices(3, 1)]
        size = core.world.agents[0].size
        contacts["agent-agent"] += int(np.sum(gaps < 2 * size))
        top_speed = max(top_speed, float(np.max(np.linalg.norm(vel[:3], axis=-1))))
        if env_id.startswith("Tag"):
            evader = pos[names.index("agent_0")]
            contacts["pursuer-evader"] += int(np.sum(np.linalg.norm(agents - evader, axis=-1) < 0.125))
            obstacle = pos[names.index("landmark 0")]
            contacts["pursuer-obstacle"] += int(np.sum(np.linalg.norm(agents - obstacle, axis=-1) < 0.275))
    rewards_seen = np.array(rewards_seen)
    if env_id.startswith("Spread"):
        assert contacts["agent-agent"] >= 50, contacts
        # the -1 per collision shows in the mixed reward: agents of a copy get different rewards
        assert np.any(rewards_seen.max(axis=1) - rewards_seen.min(axis=1) >= 0.5 - 1e-6)
    else:
        assert contacts["pursuer-evader"] >= 10 and contacts["pursuer-obstacle"] >= 1, contacts
        assert np.any(rewards_seen >= 10.0)
        assert top_speed == pytest.approx(1.0)  # the max-speed clip was active
    if "Decoy" in env_id:
        decoys = [names.index(name) for name in names if name.startswith("decoy")]
        assert np.all(np.linalg.norm(core.get_state()["p_pos"][decoys] - start[decoys], axis=-1) > 1e-3)
    if "Safety" in env_id:
        assert np.any(rewards_seen <= core.scenario.region.penalty + 1e-6)


def test_reset_mid_episode_and_per_copy_reset_keep_the_streams_in_step() -> None:
    """An early reset rewinds the pre-drawn decoy noise; a reset of one copy desynchronises it."""
    reference, batched = simulators("SpreadDecoy-v0", n_envs=2, seed=5, max_cycles=12)
    tracker = Tracker(reference, batched)
    tracker.compare_obs(reference.reset(), batched.reset())
    actions = random_actions(reference, 40, seed=2)
    for batch in actions[:7]:
        tracker.step(batch)
    tracker.compare_obs(reference.reset(), batched.reset())  # unseeded, mid-episode
    tracker.compare_state()
    for batch in actions[7:10]:
        tracker.step(batch)
    out_ref = reference.env_method("reset", indices=[3])  # copy 1 only
    out_bat = batched.env_method("reset", indices=[3])
    assert len(out_ref) == len(out_bat) == 1
    for key in out_ref[0][0]:
        np.testing.assert_allclose(out_bat[0][0][key], out_ref[0][0][key], atol=TOL32)
    tracker.compare_state()
    episodes = 0
    for batch in actions[10:]:
        _, _, dones, infos = tracker.step(batch)
        assert not dones[:3].all() or not dones[3:].all()  # the copies now end at different steps
        episodes += sum("episode" in info for info in infos)
    assert episodes > 0


def test_flat_observations_match_mpe2() -> None:
    reference, batched = simulators("TagBias-v0", n_envs=2, seed=1, max_cycles=5, flatten_obs=True)
    assert batched.observation_space == reference.observation_space
    tracker = Tracker(reference, batched)
    tracker.compare_obs(reference.reset(), batched.reset())
    for batch in random_actions(reference, 11):
        tracker.step(batch)


# -- API ---------------------------------------------------------------------------------------
def test_spaces_seeding_and_attributes() -> None:
    reference, batched = simulators("TagSafety-v0", n_envs=3, seed=0)
    assert batched.num_envs == reference.num_envs == 9
    assert batched.observation_space == reference.observation_space
    assert batched.action_space == reference.action_space
    assert batched.seed(4) == reference.seed(4) == [4, 5, 6]
    first = batched.reset()
    batched.seed(4)
    np.testing.assert_array_equal(batched.reset()["positions"], first["positions"])
    assert batched.render_mode is None and batched.get_attr("render_mode") == [None] * 9
    assert batched.get_attr("n_agents", indices=[4]) == reference.get_attr("n_agents", indices=[4]) == [3]
    assert batched.env_is_wrapped(object) == [False] * 9
    state = batched.env_method("get_state", indices=[5])[0]
    np.testing.assert_array_equal(state["p_pos"], batched.get_state(1)["p_pos"])
    assert batched.entity_names == cores(reference)[0].entity_names


@pytest.mark.parametrize(
    ("actions", "match"),
    [(np.zeros((5, 2)), "shape"), (np.zeros((6,)), "shape"), (np.full((6, 2), np.nan), "finite")],
    ids=["slots", "flat", "nan"],
)
def test_bad_actions_raise(actions: np.ndarray, match: str) -> None:
    batched = penguin_envs.make_vec_env("Spread-v0", n_envs=2, seed=0, simulator="batched")
    batched.reset()
    with pytest.raises(ValueError, match=match):
        batched.step(actions)


def test_non_mpe_ids_and_vec_env_cls_are_refused() -> None:
    for env_id in penguin_envs.HIGHWAY_IDS:
        with pytest.raises(
            ValueError, match="unknown simulator 'batched' for .*-v0; its simulators: highway-env"
        ):
            penguin_envs.make_vec_env(env_id, simulator="batched")
    with pytest.raises(ValueError, match="vec_env_cls"):
        penguin_envs.make_vec_env("Spread-v0", simulator="batched", vec_env_cls=object)
    with pytest.raises(ValueError, match="Unknown"):
        penguin_envs.make_vec_env("Sprad-v0", simulator="batched")
    with pytest.raises(TypeError, match="unknown keyword"):
        penguin_envs.make_vec_env("Spread-v0", simulator="batched", n_agent=3)


# -- SB3 ---------------------------------------------------------------------------------------
def test_ppo_trains_identically_on_both_simulators() -> None:
    """Same seed, same env outputs: PPO's rollouts, logged returns and weights are the same."""
    th.set_num_threads(1)
    runs = []
    for simulator in ("mpe2", "batched"):
        env = penguin_envs.make_vec_env("SpreadBias-v0", n_envs=2, max_cycles=10, simulator=simulator)
        model = PPO(
            "MultiInputPolicy",
            env,
            n_steps=25,
            batch_size=75,
            n_epochs=1,
            seed=0,
            policy_kwargs={"net_arch": [8]},
        )
        model.learn(total_timesteps=300)
        runs.append(
            (
                [info["r"] for info in model.ep_info_buffer],
                th.cat([p.flatten() for p in model.policy.parameters()]),
            )
        )
    (returns_a, params_a), (returns_b, params_b) = runs
    assert len(returns_a) == 5 * 6  # 2 rollouts of 25 steps per slot, episodes of 10 steps, 6 slots
    np.testing.assert_allclose(returns_b, returns_a, atol=1e-6)
    th.testing.assert_close(params_b, params_a, atol=1e-6, rtol=0.0)


def test_penguin_policy_runs_on_the_batched_simulator() -> None:
    import sb3_penguin  # noqa: F401 - registers the policy aliases

    th.set_num_threads(1)
    env = penguin_envs.make_vec_env("Tag-v0", n_envs=4, seed=0, simulator="batched")
    model = PPO("PenguinPolicy", env, n_steps=25, batch_size=100, n_epochs=1, seed=0)
    model.learn(total_timesteps=600)
    assert model.num_timesteps >= 600 and len(model.ep_info_buffer) > 0


def test_benchmark_function_runs() -> None:
    from sb3_penguin.experiments.bench_envs import main, measure_batched

    result = measure_batched("Tag-v0", n_envs=(2,), seconds=0.02, rounds=1)
    assert set(result) == {"mpe2_parallel_env", "batched", "ratio", "best_ratio"}
    assert result["batched"]["2"] > 0 and result["best_ratio"] == result["ratio"]["2"]
    main(["--seconds", "0.02", "--rounds", "1", "--n-envs", "2", "--batched", "2"])
