"""The stability options of the graph policies: the radial squash of the action mean
(``action_bound``), bounded value-network positions (``value_position_bound``), the bounded
distance feature of the message MLPs (``distance_bound``) and the Equivariance Estimator's own
learning rate (``estimator_lr_scale``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from conftest import FAST_PPO, slot_observations
from stable_baselines3 import PPO
from stable_baselines3.common.logger import Logger

import sb3_penguin  # noqa: F401 - registers the aliases
from sb3_penguin.bounds import BOUND_KEYS, DEFAULT_BOUND, check_bound, radial_squash
from sb3_penguin.edge_kernel import native_available, use_kernel
from sb3_penguin.equivariance import assert_equivariant, equivariance_error, o2_samples
from sb3_penguin.policies import GraphActorCriticPolicy

#: Every option that bounds an output, alone and together.
BOUNDS = [
    {"action_bound": 3.0},
    {"value_position_bound": 3.0},
    {"distance_bound": 3.0},
    {"action_bound": 3.0, "value_position_bound": 3.0},
    {"action_bound": 3.0, "value_position_bound": 3.0, "distance_bound": 3.0},
]
#: Position scales of the growth tests.
SCALES = (1.0, 4.0, 16.0, 64.0)


def mean_and_value(policy: GraphActorCriticPolicy):
    """The action mean and the value of a graph observation, in the policy's dtype."""

    def func(obs: dict[str, np.ndarray | th.Tensor]) -> tuple[th.Tensor, th.Tensor]:
        obs_t = {key: th.as_tensor(value, dtype=policy.log_std.dtype) for key, value in obs.items()}
        mean = policy.action_net(policy.mlp_extractor.forward_actor(obs_t))
        value = policy.value_net(policy.mlp_extractor.forward_critic(obs_t))
        return mean, value

    return func


def float64(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {key: value.astype(np.float64) for key, value in obs.items()}


def trained_policy(policy: str, env_id: str = "Spread-v0", **kwargs) -> tuple[GraphActorCriticPolicy, dict]:
    """A policy trained a little (so that no check passes on an untrained network's near-zero
    outputs), in float64, and observations of its env. Only the bounds in ``kwargs`` apply
    (``bounded=False``) unless ``kwargs`` says ``bounded``."""
    kwargs = {"bounded": False, **kwargs}
    env, obs = slot_observations(env_id)
    model = PPO(policy, env, seed=0, policy_kwargs=kwargs, **FAST_PPO)
    model.learn(96)
    return model.policy.double(), float64(obs)


def growth(
    policy: GraphActorCriticPolicy, obs: dict[str, np.ndarray], scales: tuple[float, ...] = SCALES
) -> tuple[list[float], list[float]]:
    """Largest action-mean norm and largest |value| with every position multiplied by each of ``scales``."""
    func = mean_and_value(policy)
    means, values = [], []
    with th.no_grad():
        for scale in scales:
            mean, value = func({**obs, "positions": obs["positions"] * scale})
            means.append(float(mean.norm(dim=-1).max()))
            values.append(float(value.abs().max()))
    return means, values


# --- the squash itself ------------------------------------------------------------------------


def test_radial_squash_bounds_the_norm_and_keeps_the_direction() -> None:
    vectors = th.randn(1000, 2, dtype=th.float64, generator=th.Generator().manual_seed(0)) * 10.0
    squashed = radial_squash(vectors, 3.0)
    norms, squashed_norms = vectors.norm(dim=-1), squashed.norm(dim=-1)
    assert (squashed_norms < 3.0).all()
    th.testing.assert_close(squashed_norms, 3.0 * th.tanh(norms / 3.0))
    th.testing.assert_close(squashed / squashed_norms[:, None], vectors / norms[:, None])
    small = th.tensor([[1e-4, -2e-4]], dtype=th.float64)
    th.testing.assert_close(radial_squash(small, 3.0), small)


def test_radial_squash_has_finite_gradients_at_zero() -> None:
    vectors = th.zeros(3, 2, dtype=th.float64, requires_grad=True)
    radial_squash(vectors, 1.0).sum().backward()
    assert th.isfinite(vectors.grad).all()
    th.testing.assert_close(vectors.grad, th.ones_like(vectors))


def test_radial_squash_is_equivariant_and_a_per_axis_squash_is_not() -> None:
    vectors = th.randn(64, 2, dtype=th.float64, generator=th.Generator().manual_seed(1)) * 5.0
    assert_equivariant(lambda v: radial_squash(v, 2.0), [vectors], ["vector"], ["vector"])
    # Negative control: tanh per axis bounds each component, and breaks the symmetry.
    errors = equivariance_error(
        lambda v: 2.0 * th.tanh(v / 2.0), [vectors], ["vector"], ["vector"], o2_samples(4)
    )
    assert errors[0] > 1e-2


@pytest.mark.parametrize("bad", [0.0, -1.0, float("inf"), float("nan"), "3", True])
def test_a_bound_must_be_a_positive_finite_number(bad) -> None:
    with pytest.raises(ValueError, match="finite number > 0"):
        check_bound("action_bound", bad)


def test_action_bound_needs_the_equivariant_head() -> None:
    env, _ = slot_observations()
    with pytest.raises(ValueError, match="invariant head"):
        PPO("PenguinPolicy", env, policy_kwargs={"action_bound": 3.0, "action_head": "invariant"}, **FAST_PPO)


# --- exact O(2) equivariance with every option -----------------------------------------------


@pytest.mark.parametrize("options", BOUNDS, ids=lambda o: "+".join(o))
@pytest.mark.parametrize(
    ("policy", "kwargs"),
    [("E2GN2Policy", {}), ("EGNNPolicy", {}), ("PenguinPolicy", {"symmetry_score": 1.0})],
)
@pytest.mark.parametrize("env_id", ["Spread-v0", "Tag-v0"])
def test_equivariant_networks_stay_equivariant_with_each_bound(policy, kwargs, options, env_id) -> None:
    model, obs = trained_policy(policy, env_id, **kwargs, **options)
    # Observations far out, where the bounds act: the squashes are not near the identity there.
    obs = {**obs, "positions": obs["positions"] * 8.0}
    errors = assert_equivariant(mean_and_value(model), [obs], ["graph"], ["vector", "scalar"], n_samples=6)
    assert errors.max() < 1e-9


@pytest.mark.parametrize("options", BOUNDS, ids=lambda o: "+".join(o))
@pytest.mark.parametrize("policy", ["GNNPolicy", "PenguinPolicy"])
def test_networks_that_break_the_symmetry_still_break_it_with_each_bound(policy, options) -> None:
    # Negative control: the same check fails where the network is not equivariant.
    model, obs = trained_policy(policy, **options)
    obs = {**obs, "positions": obs["positions"] * 8.0}
    errors = equivariance_error(mean_and_value(model), [obs], ["graph"], ["vector", "scalar"], o2_samples(6))
    assert errors[0] > 1e-4 and errors[1] > 1e-4


# --- bounded growth when the observed geometry is scaled --------------------------------------


def at_most_linear(outputs: list[float], scales: tuple[float, ...] = SCALES) -> bool:
    """Whether no step of ``scales`` grows an output by more than the scale itself (10% slack)."""
    steps = zip(outputs, outputs[1:], scales, scales[1:])
    return all(after <= 1.1 * (high / low) * before + 1e-12 for before, after, low, high in steps)


@pytest.mark.parametrize("options", BOUNDS[-2:], ids=lambda o: "+".join(o))
@pytest.mark.parametrize("policy", ["PenguinPolicy", "E2GN2Policy", "BlendPolicy", "EGNNPolicy"])
def test_bounded_outputs_do_not_grow_with_the_observed_geometry(policy, options) -> None:
    model, obs = trained_policy(policy, **options)
    means, values = growth(model, obs)
    assert max(means) <= 3.0 * (1.0 + 1e-12)
    # At most linear growth; in fact the value network never reads a position beyond norm 3, so
    # far out its output stops changing.
    assert all(value <= scale / SCALES[0] * values[0] for value, scale in zip(values, SCALES))
    assert abs(values[-1] - values[-2]) <= 1e-2 * (1.0 + values[-2])


@pytest.mark.parametrize("policy", ["PenguinPolicy", "E2GN2Policy", "BlendPolicy"])
def test_unbounded_e2gn2_style_outputs_grow_faster_than_linearly(policy) -> None:
    # Negative control for the growth test: the paper's networks are polynomials of high degree in
    # the observed distances, so the same measurement fails without the bounds.
    model, obs = trained_policy(policy)
    means, values = growth(model, obs)
    largest = SCALES[-1] / SCALES[0]
    assert means[-1] > largest * means[0]
    assert values[-1] > largest * values[0]


@pytest.mark.parametrize("policy", ["PenguinPolicy", "E2GN2Policy", "BlendPolicy", "EGNNPolicy"])
def test_the_default_networks_grow_at_most_linearly(policy) -> None:
    # The defaults (bounded=True) are the three bounds at DEFAULT_BOUND; the negative control is
    # test_unbounded_e2gn2_style_outputs_grow_faster_than_linearly (bounded=False).
    model, obs = trained_policy(policy, bounded=True)
    assert model.mlp_extractor.bounds == dict.fromkeys(BOUND_KEYS, DEFAULT_BOUND)
    means, values = growth(model, obs)
    # Bounded action means; values that grow at most linearly and stop changing far out.
    assert max(means) <= DEFAULT_BOUND * (1.0 + 1e-12)
    assert at_most_linear(values) and abs(values[-1] - values[-2]) <= 1e-2 * (1.0 + values[-2])


def test_the_default_gnn_is_unbounded_and_grows_at_most_linearly() -> None:
    # Without the equivariant branch the defaults add no bound: the GNN is the paper's network,
    # a SiLU MLP of the positions, which is affine in the scale far out. Nearer in, the SiLUs'
    # bends make a step of 4 in the scale grow an output by more than 4, so the check starts at 256.
    model, obs = trained_policy("GNNPolicy", bounded=True)
    assert model.mlp_extractor.bounds == dict.fromkeys(BOUND_KEYS)
    far = (256.0, 1024.0, 4096.0, 16384.0)
    means, values = growth(model, obs, far)
    assert at_most_linear(means, far) and at_most_linear(values, far)


@pytest.mark.parametrize("policy", ["E2GN2Policy", "EGNNPolicy"])
def test_a_distance_bound_alone_makes_equivariant_networks_grow_at_most_linearly(policy) -> None:
    # The bounded edge feature bounds the invariant stream, so the value stays bounded and the
    # coordinate update is linear in the coordinates: with alpha = 1 nothing else is needed.
    model, obs = trained_policy(policy, distance_bound=3.0)
    means, values = growth(model, obs)
    assert at_most_linear(means) and at_most_linear(values)
    assert max(values) <= 2.0 * values[0] + 1e-3


@pytest.mark.parametrize("policy", ["E2GN2Policy", "EGNNPolicy"])
def test_without_a_distance_bound_the_same_networks_grow_faster_than_linearly(policy) -> None:
    # Negative control for the test above: the same criterion on the paper's networks.
    model, obs = trained_policy(policy)
    means, values = growth(model, obs)
    assert not (at_most_linear(means) and at_most_linear(values))


# --- the native kernel and PyTorch agree with the options --------------------------------------


@pytest.mark.skipif(not native_available(), reason="no native library")
@pytest.mark.parametrize("policy", ["PenguinPolicy", "E2GN2Policy", "GNNPolicy"])
def test_native_kernel_and_pytorch_agree_with_the_options(policy) -> None:
    model, obs = trained_policy(policy, bounded=True)
    obs = {**obs, "positions": obs["positions"] * 8.0}
    func = mean_and_value(model)
    with th.no_grad():
        native = func(obs)
        with use_kernel("torch"):
            pytorch = func(obs)
    for got, expected in zip(native, pytorch):
        th.testing.assert_close(got, expected, rtol=1e-10, atol=1e-10)


# --- the Equivariance Estimator's own learning rate -------------------------------------------


def estimator_step(scale: float) -> float:
    """The ratio of the estimator's parameter step to its plain-SGD step at the schedule's lr."""
    env, obs = slot_observations()
    model = PPO(
        "PenguinPolicy",
        env,
        seed=0,
        learning_rate=1e-3,
        policy_kwargs={"estimator_lr_scale": scale, "optimizer_class": th.optim.SGD},
        **FAST_PPO,
    )
    model.set_logger(Logger(folder=None, output_formats=[]))
    policy = model.policy
    model._update_learning_rate(
        policy.optimizer
    )  # what PPO.train does first: every group at the schedule's lr
    assert all(group["lr"] == 1e-3 for group in policy.optimizer.param_groups)
    estimator = policy.mlp_extractor.policy_net.estimator.net[0].weight
    before = estimator.detach().clone()
    obs_t = policy.obs_to_tensor(obs)[0]
    policy.optimizer.zero_grad()
    values, log_prob, _ = policy.evaluate_actions(obs_t, th.zeros(len(obs_t["positions"]), 2))
    (values.sum() + log_prob.sum()).backward()
    expected = -1e-3 * estimator.grad.detach().clone()
    policy.optimizer.step()
    assert all(group["lr"] == 1e-3 for group in policy.optimizer.param_groups)
    step = estimator.detach() - before
    return float((step * expected).sum() / (expected * expected).sum())


def test_estimator_lr_scale_scales_the_estimators_steps_only() -> None:
    assert estimator_step(10.0) == pytest.approx(10.0, rel=1e-3)
    assert estimator_step(1.0) == pytest.approx(1.0, rel=1e-3)


def test_estimator_lr_scale_groups_and_save_load(tmp_path) -> None:
    env, obs = slot_observations()
    model = PPO("PenguinPolicy", env, seed=0, policy_kwargs={"estimator_lr_scale": 10.0}, **FAST_PPO)
    groups = {group["name"]: group for group in model.policy.optimizer.param_groups}
    estimators = [
        model.policy.mlp_extractor.policy_net.estimator,
        model.policy.mlp_extractor.value_net.estimator,
    ]
    assert {id(p) for p in groups["estimator"]["params"]} == {
        id(p) for e in estimators for p in e.parameters()
    }
    assert groups["estimator"]["lr_scale"] == 10.0 and "lr_scale" not in groups["rest"]
    model.learn(96)
    model.save(tmp_path / "model.zip")
    loaded = PPO.load(tmp_path / "model.zip", env=env)
    assert loaded.policy.estimator_lr_scale == 10.0
    assert [g.get("lr_scale", 1.0) for g in loaded.policy.optimizer.param_groups] == [10.0, 1.0]
    np.testing.assert_array_equal(
        loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )


@pytest.mark.parametrize("policy", ["E2GN2Policy", "GNNPolicy", "BlendPolicy"])
def test_estimator_lr_scale_needs_a_learned_score(policy) -> None:
    env, _ = slot_observations()
    with pytest.raises(ValueError, match="needs an Equivariance Estimator"):
        PPO(policy, env, policy_kwargs={"estimator_lr_scale": 10.0}, **FAST_PPO)


def test_options_survive_save_and_load(tmp_path) -> None:
    env, obs = slot_observations()
    options = {"action_bound": 3.0, "value_position_bound": 2.0, "distance_bound": 1.5}
    model = PPO("PenguinPolicy", env, seed=0, policy_kwargs=options, **FAST_PPO)
    model.learn(96)
    model.save(tmp_path / "model.zip")
    loaded = PPO.load(tmp_path / "model.zip", env=env)
    assert loaded.policy.mlp_extractor.action_bound == 3.0
    assert loaded.policy.mlp_extractor.value_position_bound == 2.0
    networks = (loaded.policy.mlp_extractor.policy_net, loaded.policy.mlp_extractor.value_net)
    assert [network.distance_bound for network in networks] == [1.5, 1.5]
    np.testing.assert_array_equal(
        loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )


def test_bounded_must_be_a_bool() -> None:
    env, _ = slot_observations()
    with pytest.raises(ValueError, match="bounded must be True or False"):
        PPO("PenguinPolicy", env, policy_kwargs={"bounded": "yes"}, **FAST_PPO)


def test_the_default_bounds_leave_an_invariant_action_head_unbounded() -> None:
    env, _ = slot_observations()
    model = PPO("E2GN2Policy", env, policy_kwargs={"action_head": "invariant"}, **FAST_PPO)
    assert model.policy.mlp_extractor.bounds == {
        "action_bound": None,
        "value_position_bound": DEFAULT_BOUND,
        "distance_bound": DEFAULT_BOUND,
    }


def test_a_state_dict_says_which_bounds_it_was_saved_with() -> None:
    env, obs = slot_observations()
    model = PPO(
        "PenguinPolicy", env, seed=0, policy_kwargs={"bounded": False, "action_bound": 2.0}, **FAST_PPO
    )
    state = model.policy.state_dict()
    assert state["mlp_extractor._extra_state"] == {
        "action_bound": 2.0,
        "value_position_bound": None,
        "distance_bound": None,
    }
    # Into a policy built with the defaults: it becomes the saved one, and predicts as it does.
    other = PPO("PenguinPolicy", env, seed=1, **FAST_PPO)
    assert other.policy.mlp_extractor.bounds == dict.fromkeys(BOUND_KEYS, DEFAULT_BOUND)
    other.policy.load_state_dict(state)
    assert other.policy.mlp_extractor.bounds == state["mlp_extractor._extra_state"]
    assert [
        n.distance_bound
        for n in (other.policy.mlp_extractor.policy_net, other.policy.mlp_extractor.value_net)
    ] == [
        None,
        None,
    ]
    np.testing.assert_array_equal(
        other.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )


def test_a_state_dict_without_bounds_loads_with_only_the_bounds_given() -> None:
    # A state dict without saved bounds holds the paper's networks with the bounds its
    # policy_kwargs gave: loaded into a policy built from those kwargs, it is rebuilt so.
    env, _ = slot_observations()
    old = PPO(
        "PenguinPolicy",
        env,
        seed=0,
        policy_kwargs={"bounded": False, "value_position_bound": 2.0},
        **FAST_PPO,
    )
    state = {k: v for k, v in old.policy.state_dict().items() if k != "mlp_extractor._extra_state"}
    loaded = PPO("PenguinPolicy", env, seed=1, policy_kwargs={"value_position_bound": 2.0}, **FAST_PPO)
    assert loaded.policy.mlp_extractor.bounds["distance_bound"] == DEFAULT_BOUND
    loaded.policy.load_state_dict(state)
    assert loaded.policy.mlp_extractor.bounds == {
        "action_bound": None,
        "value_position_bound": 2.0,
        "distance_bound": None,
    }
