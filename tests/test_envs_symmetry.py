"""O(2) symmetry: exact in the None variants, broken by Bias, Safety and Decoy as the paper says.

The world state (all positions and velocities) is float64 in mpe2, and so are the forces after
norm clipping, so states and rewards are compared at 1e-9. Graph observations are float32
(tolerance 1e-5).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

import penguin_envs
from penguin_envs.graph import transform
from sb3_penguin.equivariance import random_o2

STATE_TOL = 1e-9
OBS_TOL = 1e-5


def rotate_state(state: dict[str, np.ndarray], g: np.ndarray) -> dict[str, np.ndarray]:
    return {key: value @ g.T for key, value in state.items()}


def make_pair(env_id: str, seed: int, **kwargs):
    """Two cores of ``env_id`` reset with the same seed (so decoy noise, if any, is shared)."""
    a = penguin_envs.parallel_env(env_id, max_cycles=1000, **kwargs).core
    b = penguin_envs.parallel_env(env_id, max_cycles=1000, **kwargs).core
    a.reset(seed=seed)
    b.reset(seed=seed)
    return a, b


def bring_into_contact(core, rng: np.random.Generator) -> None:
    """Put agent 1 (and, in tag, the evader) in contact with agent 0, so contact forces and the
    collision rewards are exercised from the first step."""
    state = core.get_state()
    names = core.entity_names
    i0 = names.index(core.agents[0])
    direction = rng.normal(size=2)
    direction /= np.linalg.norm(direction)
    state["p_pos"][names.index(core.agents[1])] = state["p_pos"][i0] + 0.2 * direction
    if "agent_0" in names and core.agents[0] != "agent_0":  # tag: the evader
        state["p_pos"][names.index("agent_0")] = state["p_pos"][i0] - 0.1 * direction
    state["p_vel"][: len(core.world.agents)] = rng.normal(scale=0.1, size=(len(core.world.agents), 2))
    core.set_state(state)


def equivariance_rollout(env_id: str, seed: int, reflection: bool, n_steps: int = 25, **kwargs):
    """Run ``s`` and ``g s`` side by side with forces ``f`` and ``g f``; return per-step errors."""
    rng = np.random.default_rng(seed)
    g = random_o2(th.Generator().manual_seed(seed), reflection=reflection).numpy()
    a, b = make_pair(env_id, seed, **kwargs)
    bring_into_contact(a, rng)
    b.set_state(rotate_state(a.get_state(), g))
    errors = {"pos": [], "vel": [], "reward": [], "obs": [], "team_obs": [], "other_obs": []}
    rewards = []
    n_team = a.n_agents
    for _ in range(n_steps):
        # half of the forces exceed norm 1, so norm clipping is exercised too
        forces = rng.normal(scale=1.0, size=(a.n_agents, 2))
        obs_a, rew_a, _, _ = a.step(forces)
        obs_b, rew_b, _, _ = b.step(forces @ g.T)
        sa, sb = a.get_state(), b.get_state()
        errors["pos"].append(np.abs(sb["p_pos"] - sa["p_pos"] @ g.T).max())
        errors["vel"].append(np.abs(sb["p_vel"] - sa["p_vel"] @ g.T).max())
        errors["reward"].append(np.abs(rew_b - rew_a).max())
        expected = transform(obs_a, g)
        diff = {key: np.abs(obs_b[key] - expected[key]) for key in obs_b}
        errors["obs"].append(max(d.max() for d in diff.values()))
        errors["team_obs"].append(diff["positions"][:, :n_team].max())
        errors["other_obs"].append(diff["positions"][:, n_team:].max())
        rewards.append(rew_a)
    return {key: np.array(value) for key, value in errors.items()}, np.array(rewards), g, (a, b, obs_a, obs_b)


@pytest.mark.parametrize("env_id", ["Spread-v0", "Tag-v0"])
@pytest.mark.parametrize("reflection", [False, True], ids=["rotation", "reflection"])
@pytest.mark.parametrize("seed", range(3))
def test_none_variants_are_o2_equivariant(env_id, reflection, seed):
    errors, rewards, _, _ = equivariance_rollout(env_id, seed, reflection)
    assert errors["pos"].max() < STATE_TOL
    assert errors["vel"].max() < STATE_TOL
    assert errors["reward"].max() < STATE_TOL
    assert errors["obs"].max() < OBS_TOL
    # the rollout is not trivial: contacts happened (collision rewards) in the first steps
    if env_id == "Tag-v0":
        assert rewards[0].max() >= 10.0
    else:
        assert np.any(rewards[0] != rewards[0][0])  # the colliding pair gets -1 locally


@pytest.mark.parametrize("env_id", ["Spread-v0", "Tag-v0"])
def test_per_axis_clipping_would_break_equivariance(env_id):
    """The test above can fail: clipping the force per axis instead of by norm breaks it."""
    from penguin_envs.mpe import core as core_module

    original = core_module.clip_by_norm
    core_module.clip_by_norm = lambda forces, max_norm=1.0: np.clip(forces, -max_norm, max_norm)
    try:
        errors, *_ = equivariance_rollout(env_id, seed=0, reflection=False)
    finally:
        core_module.clip_by_norm = original
    assert errors["pos"].max() > 1e-3


@pytest.mark.parametrize("env_id", ["SpreadBias-v0", "TagBias-v0"])
@pytest.mark.parametrize("reflection", [False, True], ids=["rotation", "reflection"])
def test_bias_breaks_equivariance_of_observations_only(env_id, reflection):
    errors, _, g, (_, _, obs_a, obs_b) = equivariance_rollout(env_id, 1, reflection, n_steps=5)
    # physics and rewards keep the true positions: still exactly equivariant
    assert errors["pos"].max() < STATE_TOL and errors["reward"].max() < STATE_TOL
    # the agent's own team is observed without bias: still equivariant
    assert errors["team_obs"].max() < OBS_TOL
    # non-team entities are observed at x + b: under g the error is exactly |b - g b|
    bias = np.array([0.3, 0.0])
    expected_break = bias - g @ bias
    diff = obs_b["positions"][:, 3:] - transform(obs_a, g)["positions"][:, 3:]
    np.testing.assert_allclose(diff, np.broadcast_to(expected_break, diff.shape), atol=OBS_TOL)
    assert np.linalg.norm(expected_break) > 1e-3


@pytest.mark.parametrize(("env_id", "penalty"), [("SpreadSafety-v0", -5.0), ("TagSafety-v0", -15.0)])
def test_safety_breaks_invariance_of_rewards(env_id, penalty):
    """Rotating a state by 180 degrees moves agent 0 out of the region: its reward changes by
    exactly the penalty, while the physics stays equivariant."""
    g = -np.eye(2)
    a, b = make_pair(env_id, seed=0)
    state = a.get_state()
    names = a.entity_names
    layout = {a.agents[0]: (0.5, 0.4), a.agents[1]: (-0.6, 0.5), a.agents[2]: (0.5, -0.7)}
    for name, position in layout.items():
        state["p_pos"][names.index(name)] = position
    if env_id.startswith("Tag"):  # the evader far from everyone
        state["p_pos"][names.index("agent_0")] = (-0.1, -0.9)
    n_world_agents = len(a.world.agents)
    for k in range(n_world_agents, len(names)):  # landmarks / obstacles out of the way, apart
        state["p_pos"][k] = (-3.0 - k, 3.0)
    state["p_vel"][:] = 0.0
    a.set_state(state)
    b.set_state(rotate_state(state, g))
    _, rew_a, _, _ = a.step(np.zeros((3, 2)))
    _, rew_b, _, _ = b.step(np.zeros((3, 2)))
    np.testing.assert_allclose(b.get_state()["p_pos"], a.get_state()["p_pos"] @ g.T, atol=STATE_TOL)
    np.testing.assert_allclose(rew_a - rew_b, [penalty, 0.0, 0.0], atol=STATE_TOL)


@pytest.mark.parametrize("env_id", ["SpreadDecoy-v0", "TagDecoy-v0"])
def test_decoy_breaks_symmetry_between_nodes_of_the_same_type(env_id):
    """Swap a real objective with a decoy: every agent's graph is the same up to reordering two
    nodes with identical features, yet the rewards differ."""
    a, b = make_pair(env_id, seed=2)
    names = a.entity_names
    real = names.index("landmark 0" if env_id.startswith("Spread") else "agent_0")
    decoy = names.index("decoy 0")
    state = a.get_state()
    state["p_vel"][decoy] = 0.0  # the real objective is static, so give the swapped-in decoy v = 0
    first = a.agents[0]
    state["p_pos"][decoy] = state["p_pos"][names.index(first)] + (0.05, 0.0)  # decoy on agent 0
    state["p_vel"][names.index(first)] = 0.0
    a.set_state(state)
    swapped = {key: value.copy() for key, value in state.items()}
    swapped["p_pos"][[real, decoy]] = state["p_pos"][[decoy, real]]
    b.set_state(swapped)
    obs_a, obs_b = a.observe(), b.observe()
    nodes = [e.name for e in a._obs_entities]
    perm = list(range(len(nodes)))
    i, j = nodes.index(names[real]), nodes.index("decoy 0")
    perm[i], perm[j] = j, i
    for key in obs_a:
        np.testing.assert_array_equal(obs_b[key][:, perm], obs_a[key])
    np.testing.assert_array_equal(obs_a["features"][:, i], obs_a["features"][:, j])
    _, rew_a, _, _ = a.step(np.zeros((3, 2)))
    _, rew_b, _, _ = b.step(np.zeros((3, 2)))
    assert np.abs(rew_b - rew_a).max() > 0.01
    if env_id == "TagDecoy-v0":
        # the objective is now under pursuer 0: mpe2's +10 per pursuer for the contact
        np.testing.assert_allclose(rew_b - rew_a, [10.0, 10.0, 10.0])
