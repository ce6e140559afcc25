"""SB3 policies: learning smoke runs, save/load, action/value symmetry on real env observations."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.logger import configure

import penguin_envs
import sb3_penguin  # noqa: F401 - registers the aliases
from penguin_envs.graph import transform
from sb3_penguin.callbacks import SymmetryScoreCallback
from sb3_penguin.equivariance import o2_samples
from sb3_penguin.policies import (
    E2GN2Policy,
    EGNNPolicy,
    GNNPolicy,
    GraphActorCriticPolicy,
    PenguinExtractor,
    PenguinPolicy,
)

POLICY_NAMES = ["PenguinPolicy", "E2GN2Policy", "EGNNPolicy", "GNNPolicy"]
FAST_PPO = {"n_steps": 16, "batch_size": 48, "n_epochs": 2, "verbose": 0}


def slot_observations(env_id: str = "Spread-v0", n_envs: int = 2, steps: int = 3, seed: int = 0):
    """Real graph observations from the agent-slots VecEnv after a few random steps."""
    env = penguin_envs.make_vec_env(env_id, n_envs=n_envs, seed=seed)
    obs = env.reset()
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, *_ = env.step(rng.uniform(-1, 1, (env.num_envs, 2)).astype(np.float32))
    return env, obs


@pytest.mark.parametrize("policy", POLICY_NAMES)
@pytest.mark.parametrize("env_id", ["Spread-v0", "Tag-v0"])
def test_policy_learns_saves_and_loads(policy: str, env_id: str, tmp_path) -> None:
    env = penguin_envs.make_vec_env(env_id, n_envs=1, seed=0)
    model = PPO(policy, env, seed=0, **FAST_PPO)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(300)
    assert model.num_timesteps >= 300
    assert any(not th.equal(a, b) for a, b in zip(before, model.policy.parameters()))
    model.save(tmp_path / "model.zip")
    loaded = PPO.load(tmp_path / "model.zip")
    assert type(loaded.policy) is type(model.policy)
    obs = env.reset()
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
    )


def test_load_in_a_fresh_process(tmp_path) -> None:
    env, obs = slot_observations()
    model = PPO("PenguinPolicy", env, seed=0, **FAST_PPO)
    model.learn(100)
    model.save(tmp_path / "model.zip")
    np.savez(tmp_path / "obs.npz", **obs)
    expected = model.predict(obs, deterministic=True)[0]
    script = (
        "import numpy as np; from stable_baselines3 import PPO; "
        f"obs = dict(np.load({str(tmp_path / 'obs.npz')!r})); "
        f"m = PPO.load({str(tmp_path / 'model.zip')!r}); "
        f"np.save({str(tmp_path / 'actions.npy')!r}, m.predict(obs, deterministic=True)[0])"
    )
    subprocess.run([sys.executable, "-c", script], check=True, timeout=120)
    np.testing.assert_array_equal(np.load(tmp_path / "actions.npy"), expected)


# --- symmetry of the action distribution and the value ---------------------------------------


def policy_outputs_float64(policy: GraphActorCriticPolicy):
    """Action mean and value computed in float64, straight from the policy's modules."""
    policy = policy.double()

    def func(positions, vectors, features, mask):
        obs = {"positions": positions, "vectors": vectors, "features": features, "mask": mask}
        mean = policy.action_net(policy.mlp_extractor.forward_actor(obs))
        value = policy.value_net(policy.mlp_extractor.forward_critic(obs))
        return mean, value

    return func


def equivariance_errors(policy: GraphActorCriticPolicy, obs: dict[str, np.ndarray]) -> tuple[float, float]:
    func = policy_outputs_float64(policy)

    def as_tensors(o):
        return [th.as_tensor(o[k], dtype=th.float64) for k in ("positions", "vectors", "features", "mask")]

    with th.no_grad():
        return _errors(func, as_tensors, obs)


def _errors(func, as_tensors, obs) -> tuple[float, float]:
    mean, value = func(*as_tensors(obs))
    mean_err = value_err = 0.0
    for g in o2_samples(6, seed=1):
        moved_mean, moved_value = func(*as_tensors(transform(obs, g.numpy())))
        mean_err = max(mean_err, float((moved_mean - mean @ g.T).abs().max()))
        value_err = max(value_err, float((moved_value - value).abs().max()))
    return mean_err, value_err


@pytest.mark.parametrize(
    ("policy", "kwargs", "equivariant"),
    [
        ("E2GN2Policy", {}, True),
        ("EGNNPolicy", {}, True),
        ("PenguinPolicy", {"symmetry_score": 1.0}, True),
        ("GNNPolicy", {}, False),
        ("PenguinPolicy", {}, False),
    ],
)
@pytest.mark.parametrize("env_id", ["Spread-v0", "Tag-v0"])
def test_action_mean_is_equivariant_and_value_invariant(policy, kwargs, equivariant, env_id) -> None:
    env, obs = slot_observations(env_id)
    model = PPO(policy, env, seed=0, policy_kwargs=kwargs, **FAST_PPO)
    # Trained a little, so the check is not passed by an untrained network's near-zero outputs.
    model.learn(96)
    obs64 = {k: v.astype(np.float64) for k, v in obs.items()}
    mean_err, value_err = equivariance_errors(model.policy, obs64)
    if equivariant:
        assert mean_err < 1e-9 and value_err < 1e-9
    else:
        assert mean_err > 1e-4 and value_err > 1e-4


def test_std_is_isotropic_and_mean_has_no_linear() -> None:
    env, _ = slot_observations()
    policy = PPO("E2GN2Policy", env, **FAST_PPO).policy
    assert policy.log_std.shape == (1,)
    assert isinstance(policy.action_net, th.nn.Identity)
    dist = policy.get_distribution(policy.obs_to_tensor(env.reset())[0])
    std = dist.distribution.stddev
    assert std.shape[-1] == 2 and th.equal(std[..., 0], std[..., 1])


def test_equivariance_through_the_public_sb3_api_in_float32() -> None:
    env, obs = slot_observations()
    policy = PPO("E2GN2Policy", env, seed=0, **FAST_PPO).policy
    obs_t = policy.obs_to_tensor(obs)[0]
    mean = policy.get_distribution(obs_t).distribution.mean
    value = policy.predict_values(obs_t)
    for g in o2_samples(4, seed=2):
        moved = policy.obs_to_tensor(transform(obs, g.numpy().astype(np.float32)))[0]
        assert (policy.get_distribution(moved).distribution.mean - mean @ g.float().T).abs().max() < 1e-4
        assert (policy.predict_values(moved) - value).abs().max() < 1e-4


def test_symmetry_score_one_on_penguin_policy_builds_e2gn2() -> None:
    env, _ = slot_observations()
    penguin = PPO("PenguinPolicy", env, policy_kwargs={"symmetry_score": 1.0}, **FAST_PPO).policy
    e2gn2 = PPO("E2GN2Policy", env, **FAST_PPO).policy
    assert penguin.mlp_extractor.policy_net.estimator is None
    assert set(penguin.state_dict()) == set(e2gn2.state_dict())


def test_named_policies_and_aliases() -> None:
    for name, cls in zip(POLICY_NAMES, [PenguinPolicy, E2GN2Policy, EGNNPolicy, GNNPolicy]):
        assert PPO.policy_aliases[name] is cls and A2C.policy_aliases[name] is cls


@pytest.mark.parametrize("policy", POLICY_NAMES)
def test_symmetry_scores_per_node(policy: str) -> None:
    env, obs = slot_observations()
    model = PPO(policy, env, **FAST_PPO)
    alpha = model.policy.symmetry_scores(obs)
    assert alpha.shape == obs["mask"].shape
    expected = {"E2GN2Policy": 1.0, "EGNNPolicy": 1.0, "GNNPolicy": 0.0}
    if policy in expected:
        assert (alpha == expected[policy]).all()
    else:
        assert (alpha > 0).all() and (alpha < 1).all() and alpha.std() > 0
    single = model.policy.symmetry_scores({k: v[0] for k, v in obs.items()})
    np.testing.assert_allclose(single, alpha[0], rtol=1e-6)


def test_callback_logs_symmetry_score_stats(tmp_path) -> None:
    env = penguin_envs.make_vec_env("Tag-v0", n_envs=1, seed=0)
    model = PPO("PenguinPolicy", env, seed=0, **FAST_PPO)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(96, callback=SymmetryScoreCallback())
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    for stat in ("mean", "min", "max"):
        assert f"symmetry_score/{stat}" in header
    import csv

    rows = list(csv.DictReader((tmp_path / "progress.csv").open()))
    assert len(rows) >= 2
    row = rows[-1]
    assert (
        0
        < float(row["symmetry_score/min"])
        <= float(row["symmetry_score/mean"])
        <= float(row["symmetry_score/max"])
        < 1
    )


def test_graph_policy_on_a_flat_observation_space_explains_the_format() -> None:
    with pytest.raises(ValueError, match="graph observation space.*penguin_envs.make_vec_env"):
        PPO("PenguinPolicy", gym.make("CartPole-v1"))


def test_equivariant_head_needs_planar_box() -> None:
    env, _ = slot_observations()
    with pytest.raises(ValueError, match="bogus"):
        PPO("PenguinPolicy", env, policy_kwargs={"action_head": "bogus"})


# --- the features extractor -------------------------------------------------------------------


@pytest.mark.parametrize("algo", [PPO, A2C])
def test_penguin_extractor_works_with_other_algorithms(algo) -> None:
    env = penguin_envs.make_vec_env("Spread-v0", n_envs=1, seed=0)
    kwargs = {"n_steps": 16, "verbose": 0}
    if algo is PPO:
        kwargs.update(batch_size=48, n_epochs=1)
    model = algo(
        "MultiInputPolicy",
        env,
        policy_kwargs={
            "features_extractor_class": PenguinExtractor,
            "features_extractor_kwargs": {"model": "e2gn2"},
        },
        **kwargs,
    )
    model.learn(64)
    assert isinstance(model.policy.features_extractor, PenguinExtractor)


def test_penguin_extractor_features_are_invariant_for_e2gn2() -> None:
    _, obs = slot_observations()
    obs = {k: v.astype(np.float64) for k, v in obs.items()}
    space = penguin_envs.make_vec_env("Spread-v0").observation_space
    extractor = PenguinExtractor(space, model="e2gn2").double()
    as_t = lambda o: {k: th.as_tensor(v, dtype=th.float64) for k, v in o.items()}  # noqa: E731
    base = extractor(as_t(obs))
    assert base.shape == (obs["mask"].shape[0], 32)
    for g in o2_samples(4):
        assert (extractor(as_t(transform(obs, g.numpy()))) - base).abs().max() < 1e-9
    gnn = PenguinExtractor(space, model="gnn").double()
    g = o2_samples(1)[0]
    assert (gnn(as_t(transform(obs, g.numpy()))) - gnn(as_t(obs))).abs().max() > 1e-4


# --- reproducibility --------------------------------------------------------------------------


def test_same_seed_reproduces_the_same_learning_run() -> None:
    def run(seed: int):
        env = penguin_envs.make_vec_env("Spread-v0", n_envs=1, seed=seed)
        model = PPO("PenguinPolicy", env, seed=seed, **FAST_PPO)
        model.learn(192)
        return th.cat([p.detach().flatten() for p in model.policy.parameters()])

    first, second, other = run(0), run(0), run(1)
    assert th.equal(first, second)
    assert not th.equal(first, other)
