"""SB3 policies: learning smoke runs, save/load, action/value symmetry on real env observations."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import FAST_PPO, ROOT, committed_model, learn_save_load, slot_observations
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.logger import configure

import penguin_envs
import sb3_penguin  # noqa: F401 - registers the aliases
from sb3_penguin.callbacks import (
    ALPHA_SHARES,
    HIGH_ALPHA,
    LOW_ALPHA,
    SymmetryScoreCallback,
    rollout_symmetry_stats,
)
from sb3_penguin.equivariance import assert_equivariant, equivariance_error, o2_samples
from sb3_penguin.policies import (
    E2GN2Policy,
    EGNNPolicy,
    GNNPolicy,
    GraphActorCriticPolicy,
    PenguinExtractor,
    PenguinPolicy,
)

POLICY_NAMES = ["PenguinPolicy", "E2GN2Policy", "EGNNPolicy", "GNNPolicy"]


@pytest.mark.parametrize("policy", POLICY_NAMES)
@pytest.mark.parametrize("env_id", ["Spread-v0", "Tag-v0"])
def test_policy_learns_saves_and_loads(policy: str, env_id: str, tmp_path) -> None:
    learn_save_load(policy, env_id, tmp_path / "model.zip")


@pytest.mark.expensive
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


# The committed models below are runs of results/quick (copies: tests/data/committed_models.py).


@pytest.mark.parametrize("run", ["TagSafety-v0/penguin/0", "TagSafety-v0/gnn/0", "SpreadBias-v0/egnn/0"])
def test_committed_models_load_strictly_and_predict_deterministically(run: str) -> None:
    path = committed_model(f"quick/{run}")
    model = PPO.load(path, device="cpu")
    # PPO.load is already strict; loading the state dict again names any missing or extra key.
    result = model.policy.load_state_dict(model.policy.state_dict(), strict=True)
    assert not result.missing_keys and not result.unexpected_keys
    fresh = type(model.policy)(
        model.observation_space, model.action_space, lambda _: 0.0, **model.policy_kwargs
    )
    result = fresh.load_state_dict(model.policy.state_dict(), strict=True)
    assert not result.missing_keys and not result.unexpected_keys
    model.observation_space.seed(0)
    obs = {key: value[None] for key, value in model.observation_space.sample().items()}
    obs["mask"] = np.ones_like(obs["mask"])
    first = model.predict(obs, deterministic=True)[0]
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], first)
    np.testing.assert_array_equal(fresh.predict(obs, deterministic=True)[0], first)
    assert np.isfinite(first).all()


#: The medium grid's seed-0 Spread-v0 PEnGUiN, as the output-growth study keeps it.
MEDIUM_MODEL = ROOT / "results" / "output-growth" / "models" / "Spread-v0" / "penguin" / "0" / "model.zip"


def test_a_committed_model_loads_without_a_deprecation_and_predicts() -> None:
    saved = json.loads(zipfile.ZipFile(MEDIUM_MODEL).read("data"))["policy_kwargs"]
    assert saved == {"n_layers": 2, "hidden_dim": 32}
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        model = PPO.load(MEDIUM_MODEL, device="cpu")
    assert isinstance(model.policy, PenguinPolicy) and model.policy.model_name == "penguin"
    model.observation_space.seed(0)
    obs = {key: value[None] for key, value in model.observation_space.sample().items()}
    obs["mask"] = np.ones_like(obs["mask"])
    actions = model.predict(obs, deterministic=True)[0]
    assert actions.shape == (1, 2) and np.isfinite(actions).all()
    alpha = model.policy.node_alpha(obs)
    assert alpha.shape == obs["mask"].shape and ((alpha > 0) & (alpha < 1)).all()


def same_state(first: th.nn.Module, second: th.nn.Module) -> bool:
    """The same state dict keys and values (tensors equal, extra states such as the bounds alike)."""
    a, b = first.state_dict(), second.state_dict()
    return a.keys() == b.keys() and all(
        th.equal(a[k], b[k]) if isinstance(a[k], th.Tensor) else a[k] == b[k] for k in a
    )


def graph_policy(
    policy_class: type[GraphActorCriticPolicy] = PenguinPolicy, **kwargs
) -> GraphActorCriticPolicy:
    space = penguin_envs.make_vec_env("Spread-v0").observation_space
    th.manual_seed(0)
    return policy_class(space, gym.spaces.Box(-1, 1, (2,)), lambda _: 3e-4, **kwargs)


def test_the_deprecated_model_keyword_warns_and_builds_the_same_policy() -> None:
    with pytest.warns(DeprecationWarning, match="model is deprecated; use model_name"):
        old = graph_policy(model="e2gn2")
    new = graph_policy(model_name="e2gn2")
    assert old.model_name == new.model_name == "e2gn2" and old.network_kwargs == new.network_kwargs
    assert same_state(old, new)
    assert "model" not in old._get_constructor_parameters()
    with pytest.raises(TypeError, match="model is deprecated, pass model_name only"):
        graph_policy(model="e2gn2", model_name="gnn")


def test_policy_kwargs_with_the_deprecated_model_keyword_train_save_and_load(tmp_path) -> None:
    env = penguin_envs.make_vec_env("Spread-v0", n_envs=1, seed=0)
    with pytest.warns(DeprecationWarning, match="use model_name"):
        model = PPO("PenguinPolicy", env, seed=0, policy_kwargs={"model": "gnn"}, **FAST_PPO)
    assert model.policy.model_name == "gnn" and model.policy.mlp_extractor.policy_net.constant_score == 0.0
    model.save(tmp_path / "model.zip")
    with pytest.warns(DeprecationWarning, match="use model_name"):
        loaded = PPO.load(tmp_path / "model.zip", device="cpu")
    obs = env.reset()
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
    )


def test_a_policy_file_saved_with_the_model_keyword_loads(tmp_path) -> None:
    """``policy.save()`` stores the constructor keywords, which a file may hold as ``model``."""
    policy = graph_policy(model_name="e2gn2")
    data = policy._get_constructor_parameters()
    data["model"] = data.pop("model_name")
    th.save({"state_dict": policy.state_dict(), "data": data}, tmp_path / "policy.pth")
    with pytest.warns(DeprecationWarning, match="use model_name"):
        loaded = PenguinPolicy.load(str(tmp_path / "policy.pth"), device="cpu")
    assert loaded.model_name == "e2gn2" and loaded.mlp_extractor.policy_net.estimator is None
    obs = {key: value[None] for key, value in policy.observation_space.sample().items()}
    np.testing.assert_array_equal(
        policy.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
    )


# --- symmetry of the action distribution and the value ---------------------------------------


def as_tensors(obs: dict[str, np.ndarray], dtype: th.dtype = th.float64) -> dict[str, th.Tensor]:
    return {key: th.as_tensor(value, dtype=dtype) for key, value in obs.items()}


def policy_outputs_float64(policy: GraphActorCriticPolicy):
    """Action mean and value of a graph observation in float64, straight from the policy's modules."""
    policy = policy.double()

    def func(obs: dict[str, np.ndarray]) -> tuple[th.Tensor, th.Tensor]:
        obs_t = as_tensors(obs)
        mean = policy.action_net(policy.mlp_extractor.forward_actor(obs_t))
        value = policy.value_net(policy.mlp_extractor.forward_critic(obs_t))
        return mean, value

    return func


def equivariance_errors(policy: GraphActorCriticPolicy, obs: dict[str, np.ndarray]) -> tuple[float, float]:
    """Largest error of the mean (a vector) and of the value (a scalar) under rotations and reflections."""
    errors = equivariance_error(
        policy_outputs_float64(policy), [obs], ["graph"], ["vector", "scalar"], o2_samples(6, seed=1)
    )
    return float(errors[0]), float(errors[1])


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

    def mean_and_value(graph: dict[str, np.ndarray]) -> tuple[th.Tensor, th.Tensor]:
        obs_t = policy.obs_to_tensor(graph)[0]
        return policy.get_distribution(obs_t).distribution.mean, policy.predict_values(obs_t)

    matrices = o2_samples(4, seed=2, dtype=th.float32)
    errors = equivariance_error(mean_and_value, [obs], ["graph"], ["vector", "scalar"], matrices)
    assert errors[0] < 1e-4 and errors[1] < 1e-4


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
def test_node_alpha_per_node(policy: str) -> None:
    env, obs = slot_observations()
    model = PPO(policy, env, **FAST_PPO)
    alpha = model.policy.node_alpha(obs)
    assert alpha.shape == obs["mask"].shape
    expected = {"E2GN2Policy": 1.0, "EGNNPolicy": 1.0, "GNNPolicy": 0.0}
    if policy in expected:
        assert (alpha == expected[policy]).all()
    else:
        assert (alpha > 0).all() and (alpha < 1).all() and alpha.std() > 0
    single = model.policy.node_alpha({k: v[0] for k, v in obs.items()})
    np.testing.assert_allclose(single, alpha[0], rtol=1e-6)


def test_callback_logs_symmetry_score_stats(tmp_path) -> None:
    env = penguin_envs.make_vec_env("Tag-v0", n_envs=1, seed=0)
    model = PPO("PenguinPolicy", env, seed=0, **FAST_PPO)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(96, callback=SymmetryScoreCallback())
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    for stat in ("mean", "min", "max", *ALPHA_SHARES):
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
            "features_extractor_kwargs": {"model_name": "e2gn2"},
        },
        **kwargs,
    )
    model.learn(64)
    assert isinstance(model.policy.features_extractor, PenguinExtractor)


def test_penguin_extractor_features_are_invariant_for_e2gn2() -> None:
    _, obs = slot_observations()
    obs = {k: v.astype(np.float64) for k, v in obs.items()}
    space = penguin_envs.make_vec_env("Spread-v0").observation_space
    extractor = PenguinExtractor(space, model_name="e2gn2").double()
    assert extractor(as_tensors(obs)).shape == (obs["mask"].shape[0], 32)
    assert_equivariant(
        lambda graph: extractor(as_tensors(graph)), [obs], ["graph"], ["scalar"], n_samples=4, tolerance=1e-9
    )
    gnn = PenguinExtractor(space, model_name="gnn").double()
    error = equivariance_error(
        lambda graph: gnn(as_tensors(graph)), [obs], ["graph"], ["scalar"], o2_samples(1)
    )
    assert error.max() > 1e-4


def test_the_extractor_takes_the_deprecated_model_keyword() -> None:
    space = penguin_envs.make_vec_env("Spread-v0").observation_space
    th.manual_seed(0)
    with pytest.warns(DeprecationWarning, match="model is deprecated; use model_name"):
        old = PenguinExtractor(space, model="gnn")
    th.manual_seed(0)
    new = PenguinExtractor(space, model_name="gnn")
    assert old.network.constant_score == new.network.constant_score == 0.0
    assert same_state(old, new)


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


#: Means and values of committed models, computed by the code they were saved with (the affine
#: edge MLP), on fixed observations.
PREDICTIONS = ROOT / "tests" / "data" / "committed_model_predictions.npz"


@pytest.mark.parametrize(
    "run",
    [
        "TagSafety-v0/penguin/0",
        "SpreadBias-v0/e2gn2/0",
        "SpreadDecoy-v0/egnn/0",
        "Tag-v0/gnn/0",
        "TagSafety-v0/penguin_hand/0",
    ],
)
def test_models_saved_with_the_affine_edge_mlp_predict_as_before(run: str) -> None:
    expected = np.load(PREDICTIONS)
    key = run.replace("/", "__")
    model = PPO.load(committed_model(f"quick/{run}"), device="cpu")
    networks = model.policy.mlp_extractor
    assert {layer.phi_m.edge_mlp for layer in networks.policy_net.layers if hasattr(layer, "phi_m")} <= {
        "affine"
    }
    assert model.policy.network_kwargs["edge_mlp"] == "affine"
    obs = {
        name: th.as_tensor(expected[f"{key}/obs/{name}"])
        for name in ("positions", "vectors", "features", "mask")
    }
    with th.no_grad():
        mean = model.policy.get_distribution(obs).distribution.mean.numpy()
        value = model.policy.predict_values(obs).numpy()
    np.testing.assert_allclose(mean, expected[f"{key}/mean"], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(value, expected[f"{key}/value"], rtol=1e-5, atol=1e-6)


def test_a_new_model_saves_and_reloads_the_reference_edge_mlp(tmp_path) -> None:
    env = penguin_envs.make_vec_env("Spread-v0", n_envs=1, seed=0)
    model = PPO("PenguinPolicy", env, n_steps=8, batch_size=8, n_epochs=1, seed=0)
    assert model.policy.network_kwargs["edge_mlp"] == "reference"
    model.save(tmp_path / "model.zip")
    loaded = PPO.load(tmp_path / "model.zip", device="cpu")
    assert loaded.policy.network_kwargs["edge_mlp"] == "reference"
    obs = env.reset()
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
    )


@pytest.mark.parametrize(
    ("optimizer_class", "optimizer_kwargs", "expected"),
    [
        (th.optim.Adam, None, {"fused": True, "foreach": None}),
        (th.optim.Adam, {"foreach": True}, {"fused": None, "foreach": True}),
        (th.optim.Adam, {"fused": False}, {"fused": False, "foreach": None}),
        (th.optim.RMSprop, None, {"foreach": True}),
    ],
)
def test_the_optimizer_steps_in_one_kernel_unless_told_otherwise(
    optimizer_class, optimizer_kwargs, expected
) -> None:
    env = penguin_envs.make_vec_env("Spread-v0", n_envs=1, seed=0)
    policy_kwargs = {"optimizer_class": optimizer_class, "optimizer_kwargs": optimizer_kwargs}
    model = PPO("PenguinPolicy", env, policy_kwargs=policy_kwargs, **FAST_PPO)
    options = model.policy.optimizer.defaults
    assert {key: options.get(key) for key in expected} == expected
    model.learn(32)


@pytest.mark.parametrize(("score", "below", "above"), [(0.2, 1.0, 0.0), (0.5, 0.0, 0.0), (0.9, 0.0, 1.0)])
def test_the_logged_shares_of_low_and_high_alpha_count_the_real_nodes(
    score: float, below: float, above: float
) -> None:
    env = penguin_envs.make_vec_env("SpreadDecoy-v0", n_envs=1, seed=0)
    model = PPO("PenguinPolicy", env, seed=0, policy_kwargs={"symmetry_score": score}, **FAST_PPO)
    observations = env.reset()
    stats = rollout_symmetry_stats(model.policy, observations)
    assert stats[ALPHA_SHARES[0]] == below and stats[ALPHA_SHARES[1]] == above
    # A learned score: the shares are those of the real nodes' alphas, computed directly.
    learned = PPO("PenguinPolicy", env, seed=0, **FAST_PPO)
    alpha = learned.policy.node_alpha(observations)[observations["mask"] > 0.5]
    stats = rollout_symmetry_stats(learned.policy, observations)
    assert stats[ALPHA_SHARES[0]] == pytest.approx(np.mean(alpha < LOW_ALPHA))
    assert stats[ALPHA_SHARES[1]] == pytest.approx(np.mean(alpha > HIGH_ALPHA))
