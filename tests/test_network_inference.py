"""A rollout step in one native call per network (``network_inference``): the Equivariance
Estimator, the bounds and the heads inside the call, against the PyTorch layers and SB3's forward."""

from __future__ import annotations

import pytest
import torch as th
from test_network_kernel import OperatorCalls, graphs, needs_native, padding

from sb3_penguin.bounds import radial_squash
from sb3_penguin.edge_kernel import use_kernel
from sb3_penguin.networks import MODEL_CONFIGS, build_network

pytestmark = needs_native


def reference(network, positions, vectors, features, mask, position_bound, head, output_bound):
    """Node 0's output and alpha by the PyTorch layers and the PyTorch edge block."""
    if position_bound is not None:
        positions = radial_squash(positions, position_bound)
    with th.no_grad(), use_kernel("torch"):
        out = network(positions, vectors, features, mask, agent_only=True)
    if head is not None:
        return head(out.h[:, 0]), out.alpha
    if out.u is None:
        return out.h[:, 0], out.alpha
    node0 = out.u[:, 0]
    return (node0 if output_bound is None else radial_squash(node0, output_bound)), out.alpha


def relative_error(got: th.Tensor, expected: th.Tensor) -> float:
    assert got.shape == expected.shape
    return float(((got - expected).abs() / (1.0 + expected.abs())).max().detach())


@pytest.mark.parametrize("model", sorted(MODEL_CONFIGS))
@pytest.mark.parametrize("padded", [False, True])
@pytest.mark.parametrize("bound", [None, 3.0])
@pytest.mark.parametrize("output", ["coordinates", "head", "h"])
def test_inference_matches_the_layers_in_float64(model, padded, bound, output) -> None:
    th.manual_seed(0)
    network = build_network(
        model, 4, 1, distance_bound=bound, compute_final_coordinates=output == "coordinates"
    ).double()
    head = th.nn.Linear(network.hidden_dim, 3).double() if output == "head" else None
    positions, vectors, features = graphs(batch=6, nodes=5)
    positions = 2.0 * positions  # beyond the bounds
    mask = padding(6, 5) if padded else None
    args = (positions, vectors, features, mask, bound, head, bound)
    with th.no_grad():
        got = network.node0_inference(
            positions, vectors, features, mask, position_bound=bound, head=head, output_bound=bound
        )
    assert got is not None
    expected = reference(network, *args)
    assert relative_error(got[0], expected[0]) <= 1e-12
    assert relative_error(got[1], expected[1]) <= 1e-12


def test_the_comparison_catches_a_wrong_estimator_margin() -> None:
    """Negative control: the native alpha read with another margin than the reference's differs."""
    th.manual_seed(0)
    network = build_network("penguin", 4, 1).double()
    positions, vectors, features = graphs(batch=6, nodes=5)
    expected = reference(network, positions, vectors, features, None, None, None, None)
    assert network.estimator is not None
    network.estimator.eps = 0.1
    with th.no_grad():
        got = network.node0_inference(positions, vectors, features)
    assert got is not None
    assert relative_error(got[1], expected[1]) > 1e-3
    assert relative_error(got[0], expected[0]) > 1e-6


def test_inference_declines_where_it_does_not_apply() -> None:
    """With gradients on, a callable alpha, or the PyTorch kernel, the call says None (forward then
    runs the layers)."""
    th.manual_seed(0)
    inputs = graphs(batch=3, nodes=4)
    network = build_network("penguin", 4, 1).double()
    assert network.node0_inference(*inputs) is None  # gradients on
    with th.no_grad():
        assert network.node0_inference(*inputs) is not None
        with use_kernel("torch"):
            assert network.node0_inference(*inputs) is None
        hand_designed = build_network("gnn", 4, 1, symmetry_score=lambda p, f: th.sigmoid(p[..., 0])).double()
        assert hand_designed.node0_inference(*inputs) is None


def test_the_inference_operator_has_no_gradient() -> None:
    th.manual_seed(0)
    func, args = inference_call(build_network("penguin", 4, 1).double(), *graphs())
    weights = [w.detach().requires_grad_() for w in args[0]]
    out, _ = func(weights, *args[1:])
    with pytest.raises(RuntimeError, match="network_inference has no gradient"):
        out.sum().backward()


def inference_call(network, *inputs, **kwargs) -> tuple:
    with th.no_grad(), OperatorCalls() as calls:
        network.node0_inference(*inputs, **kwargs)
    [(func, args, call_kwargs)] = calls.calls
    assert func.name() == "sb3_penguin::network_inference" and not call_kwargs
    return func, args


@pytest.mark.parametrize(("model", "head"), [("penguin", False), ("gnn", True), ("e2gn2", False)])
def test_the_inference_operator_passes_opcheck(model, head) -> None:
    th.manual_seed(0)
    network = build_network(model, 4, 1).float()
    linear = th.nn.Linear(network.hidden_dim, 1) if head else None
    func, args = inference_call(
        network, *graphs(batch=3, nodes=4, dtype=th.float32), padding(3, 4, th.float32), head=linear
    )
    # Not test_aot_dispatch_dynamic: it differentiates, and the operator has no gradient (below).
    th.library.opcheck(
        func, args, test_utils=("test_schema", "test_autograd_registration", "test_faketensor")
    )


def test_opcheck_catches_a_wrong_output_width(monkeypatch) -> None:
    """Negative control: a fake ``network_inference`` one column short fails opcheck."""
    from sb3_penguin import network_kernel

    th.manual_seed(0)
    func, args = inference_call(build_network("penguin", 4, 1).float(), *graphs(dtype=th.float32))
    th.library.opcheck(func, args, test_utils="test_faketensor")

    def one_short(*fake_args):
        out, alpha = network_kernel._network_inference_fake(*fake_args)
        return out[:, :-1], alpha

    th.library.register_fake("sb3_penguin::network_inference", one_short)
    try:
        with pytest.raises(Exception, match="[Ss]hape|size"):
            th.library.opcheck(func, args, test_utils="test_faketensor")
    finally:
        th.library.register_fake("sb3_penguin::network_inference", network_kernel._network_inference_fake)


@pytest.mark.parametrize(
    ("env_id", "policy", "kwargs"),
    [
        ("TagSafety-v0", "PenguinPolicy", {}),
        ("SpreadDecoy-v0", "E2GN2Policy", {"bounded": False}),
        ("Spread-v0", "GNNPolicy", {}),
        ("Tag-v0", "EGNNPolicy", {}),
        ("SpreadBias-v0", "BlendPolicy", {}),
        ("SpreadSafety-v0", "RPPPolicy", {}),
        ("Roundabout-v0", "PenguinPolicy", {}),
    ],
)
def test_a_rollout_step_is_sb3s_forward(env_id, policy, kwargs) -> None:
    """The policy's forward without gradients (PPO's rollout step) runs each network in one
    ``network_inference`` call and gives SB3's actions, values and log-probabilities."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.policies import ActorCriticPolicy

    import penguin_envs

    env = penguin_envs.make_vec_env(env_id, n_envs=2, seed=0)
    model = PPO(policy, env, seed=0, n_steps=8, batch_size=16, verbose=0, policy_kwargs=kwargs)
    obs, _ = model.policy.obs_to_tensor(env.reset())
    with th.no_grad():
        th.manual_seed(1)
        with OperatorCalls() as calls:
            fused = model.policy(obs)
        th.manual_seed(1)
        with OperatorCalls() as sb3_calls:
            plain = ActorCriticPolicy.forward(model.policy, obs)
    assert calls.names() == ["sb3_penguin::network_inference"] * 2
    assert "sb3_penguin::network_inference" not in sb3_calls.names()
    for got, expected in zip(fused, plain, strict=True):
        assert got.shape == expected.shape and got.dtype == expected.dtype
        th.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)
    with OperatorCalls() as training:
        model.policy(obs)  # gradients on: the networks' own forward
    assert "sb3_penguin::network_inference" not in training.names()
