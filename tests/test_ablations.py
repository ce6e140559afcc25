"""The two ablations of the learned symmetry score: Blend (alpha = 0.5) and RPP (Residual Pathway Priors)."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch as th
from conftest import FAST_PPO, learn_save_load, slot_observations
from stable_baselines3 import A2C, PPO

import penguin_envs
import sb3_penguin
from sb3_penguin.equivariance import equivariance_error, o2_samples
from sb3_penguin.networks import MODEL_CONFIGS
from sb3_penguin.policies import (
    RPP_BASIC_WEIGHT_DECAY,
    RPP_EQUIV_WEIGHT_DECAY,
    BlendPolicy,
    GraphActorCriticPolicy,
    RPPPolicy,
    branch_parameters,
)

ABLATIONS = {"BlendPolicy": BlendPolicy, "RPPPolicy": RPPPolicy}
#: Parameter names by branch, as the layer names its modules.
EQUIVARIANT = re.compile(r"\.layers\.\d+\.(phi_m|phi_u_in|phi_u_out|phi_e|phi_v)\.")
NON_EQUIVARIANT = re.compile(r"\.layers\.\d+\.(phi_n|phi_h_coord)\.")


def named_groups(policy: GraphActorCriticPolicy) -> dict[str, set[str]]:
    """The parameter names of each optimizer group, by the group's ``name`` (``"all"`` for a single group)."""
    names = {id(p): name for name, p in policy.named_parameters()}
    return {
        group.get("name", "all"): {names[id(p)] for p in group["params"]}
        for group in policy.optimizer.param_groups
    }


# --- registration and training ------------------------------------------------------------------


def test_rows_aliases_and_exports() -> None:
    assert MODEL_CONFIGS["blend"] == {"symmetry_score": 0.5}
    assert MODEL_CONFIGS["rpp"] == {"symmetry_score": 0.5}
    for name, cls in ABLATIONS.items():
        assert PPO.policy_aliases[name] is cls and A2C.policy_aliases[name] is cls
        assert getattr(sb3_penguin, name) is cls and name in sb3_penguin.__all__
    assert BlendPolicy.default_model_name == "blend" and RPPPolicy.default_model_name == "rpp"


@pytest.mark.parametrize("policy", sorted(ABLATIONS))
def test_ppo_learns_saves_and_loads(policy: str, tmp_path) -> None:
    _, model, loaded = learn_save_load(policy, "Spread-v0", tmp_path / "model.zip", with_env=True)
    assert named_groups(loaded.policy) == named_groups(model.policy)
    assert [g["weight_decay"] for g in loaded.policy.optimizer.param_groups] == [
        g["weight_decay"] for g in model.policy.optimizer.param_groups
    ]
    loaded.learn(100)  # the saved optimizer state fits the rebuilt parameter groups


@pytest.mark.parametrize("policy", sorted(ABLATIONS))
def test_a2c_learns(policy: str) -> None:
    env = penguin_envs.make_vec_env("Spread-v0", n_envs=1, seed=0)
    model = A2C(policy, env, seed=0, n_steps=8, verbose=0)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(64)
    assert any(not th.equal(a, b) for a, b in zip(before, model.policy.parameters()))
    assert isinstance(model.policy.optimizer, th.optim.RMSprop)


# --- Blend: both branches, alpha exactly 0.5, no estimator ------------------------------------


@pytest.mark.parametrize("policy", sorted(ABLATIONS))
def test_alpha_is_exactly_one_half_without_an_estimator(policy: str) -> None:
    env, obs = slot_observations()
    model = PPO(policy, env, seed=0, **FAST_PPO)
    networks = model.policy.mlp_extractor
    for network in (networks.policy_net, networks.value_net):
        assert network.estimator is None and network.score_fn is None
        assert network.constant_score == 0.5
        assert all(
            layer.has_equivariant_branch and layer.has_non_equivariant_branch for layer in network.layers
        )
    names = [name for name, _ in model.policy.named_parameters()]
    assert not any("estimator" in name for name in names)
    alpha = model.policy.node_alpha(obs)
    assert alpha.shape == obs["mask"].shape
    assert (alpha == 0.5).all()


# --- RPP: weight decay per branch -------------------------------------------------------------


@pytest.mark.parametrize("algo", [PPO, A2C])
@pytest.mark.parametrize(
    ("kwargs", "basic", "equiv"),
    [
        ({}, RPP_BASIC_WEIGHT_DECAY, RPP_EQUIV_WEIGHT_DECAY),
        ({"basic_weight_decay": 0.3, "equiv_weight_decay": 0.01}, 0.3, 0.01),
    ],
)
def test_rpp_parameter_groups(algo, kwargs, basic, equiv) -> None:
    env = penguin_envs.make_vec_env("Spread-v0", n_envs=1, seed=0)
    extra = {"batch_size": 48} if algo is PPO else {}
    model = algo("RPPPolicy", env, policy_kwargs=kwargs, n_steps=16, verbose=0, **extra)
    policy = model.policy
    groups = policy.optimizer.param_groups
    assert [g["name"] for g in groups] == ["non_equivariant", "equivariant", "shared"]
    # RPP's loss term wd * sum w^2 is torch's weight_decay = 2 * wd.
    decays = {g["name"]: g["weight_decay"] for g in groups}
    assert decays == {"non_equivariant": 2 * basic, "equivariant": 2 * equiv, "shared": 0.0}
    # Every parameter in exactly one group.
    ids = [id(p) for g in groups for p in g["params"]]
    assert len(ids) == len(set(ids)) == len(list(policy.parameters()))
    # The groups, by parameter name.
    names = {name for name, _ in policy.named_parameters()}
    by_group = named_groups(policy)
    assert by_group["non_equivariant"] == {n for n in names if NON_EQUIVARIANT.search(n)}
    assert by_group["equivariant"] == {n for n in names if EQUIVARIANT.search(n)}
    assert by_group["shared"] == names - by_group["non_equivariant"] - by_group["equivariant"]
    for network in ("policy_net", "value_net"):
        assert f"mlp_extractor.{network}.layers.0.phi_n.first.linear.weight" in by_group["non_equivariant"]
        assert f"mlp_extractor.{network}.layers.0.phi_m.first.linear.bias" in by_group["equivariant"]
        assert f"mlp_extractor.{network}.embedding.weight" in by_group["shared"]
        assert f"mlp_extractor.{network}.layers.1.phi_h_in.0.weight" in by_group["shared"]
        assert f"mlp_extractor.{network}.layers.1.phi_h_node.bias" in by_group["shared"]
    assert "mlp_extractor.policy_net.layers.1.phi_h_coord.weight" in by_group["non_equivariant"]
    assert "mlp_extractor.policy_net.layers.1.phi_u_out.weight" in by_group["equivariant"]
    assert {"log_std", "value_net.weight", "value_net.bias"} <= by_group["shared"]
    assert all(not re.search(r"phi_(m|n|u_in|u_out|e|v|h_coord)\.", n) for n in by_group["shared"])
    # The helper's split is the optimizer's.
    split = branch_parameters(policy)
    assert {branch: {n for n, _ in named} for branch, named in split.items()} == by_group


def test_a_step_with_zero_gradients_moves_only_the_decayed_parameters() -> None:
    env = penguin_envs.make_vec_env("Spread-v0", n_envs=1, seed=0)
    policy = PPO("RPPPolicy", env, seed=0, **FAST_PPO).policy
    before = {name: p.detach().clone() for name, p in policy.named_parameters()}
    for p in policy.parameters():
        p.grad = th.zeros_like(p)
    policy.optimizer.step()
    after = dict(policy.named_parameters())
    by_group = named_groups(policy)
    for name in by_group["shared"]:
        assert th.equal(after[name], before[name]), name
    for name in by_group["non_equivariant"] | by_group["equivariant"]:
        nonzero = before[name] != 0
        # Adam's first step with the gradient c * w moves every w != 0 (by about lr, towards 0).
        assert nonzero.any() and (after[name][nonzero] != before[name][nonzero]).all(), name


def test_sgd_step_shrinks_each_branch_by_its_own_decay() -> None:
    """With SGD and zero loss gradients, ``w' = (1 - lr * 2 wd) w``: RPP's ``wd * sum w^2`` exactly."""
    env = penguin_envs.make_vec_env("Spread-v0", n_envs=1, seed=0)
    lr, basic, equiv = 0.1, 0.5, 0.02
    model = PPO(
        "RPPPolicy",
        env,
        seed=0,
        learning_rate=lr,
        policy_kwargs={
            "optimizer_class": th.optim.SGD,
            "basic_weight_decay": basic,
            "equiv_weight_decay": equiv,
        },
        **FAST_PPO,
    )
    policy = model.policy
    before = {name: p.detach().clone() for name, p in policy.named_parameters()}
    for p in policy.parameters():
        p.grad = th.zeros_like(p)
    policy.optimizer.step()
    scale = {"non_equivariant": 1 - lr * 2 * basic, "equivariant": 1 - lr * 2 * equiv, "shared": 1.0}
    after = dict(policy.named_parameters())
    for group, names in named_groups(policy).items():
        for name in names:
            th.testing.assert_close(after[name], scale[group] * before[name], rtol=1e-6, atol=0)


def test_rpp_without_decay_steps_like_blend() -> None:
    """With both decays 0 RPP is Blend: same seed, same parameters after training."""
    env = penguin_envs.make_vec_env("Spread-v0", n_envs=1, seed=0)
    results = []
    for policy, kwargs in (
        ("BlendPolicy", {}),
        ("RPPPolicy", {"basic_weight_decay": 0, "equiv_weight_decay": 0}),
    ):
        model = PPO(policy, env, seed=0, policy_kwargs=kwargs, **FAST_PPO)
        model.learn(96)
        results.append(th.cat([p.detach().flatten() for p in model.policy.parameters()]))
    th.testing.assert_close(results[0], results[1], rtol=1e-5, atol=1e-6)


def test_rpp_decays_survive_save_and_load(tmp_path) -> None:
    env = penguin_envs.make_vec_env("Spread-v0", n_envs=1, seed=0)
    kwargs = {"basic_weight_decay": 0.3, "equiv_weight_decay": 0.01}
    PPO("RPPPolicy", env, seed=0, policy_kwargs=kwargs, **FAST_PPO).save(tmp_path / "model.zip")
    loaded = PPO.load(tmp_path / "model.zip", device="cpu")
    assert (loaded.policy.basic_weight_decay, loaded.policy.equiv_weight_decay) == (0.3, 0.01)
    assert [g["weight_decay"] for g in loaded.policy.optimizer.param_groups] == [0.6, 0.02, 0.0]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"basic_weight_decay": -1.0},
        {"equiv_weight_decay": float("nan")},
        {"optimizer_kwargs": {"weight_decay": 1e-3}},
    ],
)
def test_rpp_refuses_bad_decays(kwargs) -> None:
    env = penguin_envs.make_vec_env("Spread-v0", n_envs=1, seed=0)
    with pytest.raises(ValueError, match="weight_decay"):
        PPO("RPPPolicy", env, policy_kwargs=kwargs, **FAST_PPO)


# --- symmetry: neither ablation is equivariant ------------------------------------------------


def equivariance_errors(policy: GraphActorCriticPolicy, obs: dict[str, np.ndarray]) -> tuple[float, float]:
    """Largest error of the action mean (a vector) and of the value (a scalar) under O(2), in float64."""
    policy = policy.double()

    def mean_and_value(graph: dict[str, np.ndarray]) -> tuple[th.Tensor, th.Tensor]:
        obs_t = {key: th.as_tensor(value, dtype=th.float64) for key, value in graph.items()}
        mean = policy.action_net(policy.mlp_extractor.forward_actor(obs_t))
        return mean, policy.value_net(policy.mlp_extractor.forward_critic(obs_t))

    errors = equivariance_error(mean_and_value, [obs], ["graph"], ["vector", "scalar"], o2_samples(6, seed=1))
    return float(errors[0]), float(errors[1])


@pytest.mark.parametrize("env_id", ["Spread-v0", "Tag-v0"])
def test_ablations_are_not_equivariant(env_id: str) -> None:
    env, obs = slot_observations(env_id)
    obs64 = {k: v.astype(np.float64) for k, v in obs.items()}
    errors = {}
    for policy in ("E2GN2Policy", *sorted(ABLATIONS)):
        model = PPO(policy, env, seed=0, **FAST_PPO)
        model.learn(96)  # trained a little, so no check passes on near-zero outputs
        errors[policy] = equivariance_errors(model.policy, obs64)
    e2gn2_mean, e2gn2_value = errors["E2GN2Policy"]
    assert e2gn2_mean < 1e-9 and e2gn2_value < 1e-9
    for policy in ABLATIONS:
        mean_err, value_err = errors[policy]
        assert mean_err > 1e-4 and value_err > 1e-4, (policy, errors[policy])
        assert mean_err > 1e4 * max(e2gn2_mean, 1e-12) and value_err > 1e4 * max(e2gn2_value, 1e-12)


def test_zeroing_the_non_equivariant_group_leaves_an_equivariant_policy() -> None:
    """The group RPP decays most is exactly what breaks the symmetry: at its zero, RPP is equivariant."""
    env, obs = slot_observations("Tag-v0")
    obs64 = {k: v.astype(np.float64) for k, v in obs.items()}
    model = PPO("RPPPolicy", env, seed=0, **FAST_PPO)
    model.learn(96)
    assert min(equivariance_errors(model.policy, obs64)) > 1e-4
    with th.no_grad():
        for _, parameter in branch_parameters(model.policy)["non_equivariant"]:
            parameter.zero_()
    mean_err, value_err = equivariance_errors(model.policy, obs64)
    assert mean_err < 1e-9 and value_err < 1e-9
