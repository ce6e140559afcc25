"""The native inference path (:mod:`sb3_penguin.inference`) against the PyTorch layers."""

from __future__ import annotations

import pytest
import torch as th

from sb3_penguin import edge_kernel, inference
from sb3_penguin.edge_kernel import use_backend
from sb3_penguin.networks import MODEL_CONFIGS, build_network

needs_native = pytest.mark.skipif(not edge_kernel.native_available(), reason="no native library")


def graphs(
    batch: int = 4, nodes: int = 5, n_features: int = 4, n_vectors: int = 1, dtype=th.float64, seed: int = 0
):
    generator = th.Generator().manual_seed(seed)
    return (
        th.randn(batch, nodes, 2, generator=generator, dtype=dtype),
        th.randn(batch, nodes, n_vectors, 2, generator=generator, dtype=dtype),
        th.randn(batch, nodes, n_features, generator=generator, dtype=dtype),
    )


def padding(batch: int, nodes: int, dtype=th.float64) -> th.Tensor:
    mask = th.ones(batch, nodes, dtype=dtype)
    mask[0, -1] = 0.0
    mask[1 % batch, -2:] = 0.0
    return mask


def both_paths(network, *inputs, **kwargs):
    """``(native, pytorch)`` outputs: gradients off take the native path, on the PyTorch one."""
    with th.no_grad():
        native = network(*inputs, **kwargs)
    pytorch = network(*inputs, **kwargs)
    return native, pytorch


def assert_same(native, pytorch, tol: float) -> None:
    """Equal to ``tol`` relative to each value's size (and absolute below 1)."""
    assert (native.u is None) == (pytorch.u is None)
    for got, expected in ((native.h, pytorch.h), (native.u, pytorch.u)):
        if got is not None:
            assert got.shape == expected.shape
            assert ((got - expected).abs() / (1.0 + expected.abs())).max() <= tol
    assert th.equal(native.symmetry_score, pytorch.symmetry_score.detach())


@needs_native
@pytest.mark.parametrize("model", sorted(MODEL_CONFIGS))
@pytest.mark.parametrize("edge_mlp", ["reference", "affine"])
@pytest.mark.parametrize("agent_only", [False, True])
@pytest.mark.parametrize("padded", [False, True])
@pytest.mark.parametrize("final_coordinates", [True, False])
def test_native_forward_matches_pytorch_in_float64(
    model, edge_mlp, agent_only, padded, final_coordinates
) -> None:
    th.manual_seed(0)
    network = build_network(
        model, 4, 1, edge_mlp=edge_mlp, compute_final_coordinates=final_coordinates
    ).double()
    positions, vectors, features = graphs()
    mask = padding(4, 5) if padded else None
    native, pytorch = both_paths(network, positions, vectors, features, mask, agent_only=agent_only)
    assert_same(native, pytorch, 1e-12)


@needs_native
@pytest.mark.parametrize("model", ["penguin", "gnn"])
def test_native_forward_matches_pytorch_in_float32(model) -> None:
    th.manual_seed(0)
    network = build_network(model, 4, 1)
    native, pytorch = both_paths(network, *graphs(batch=50, dtype=th.float32), agent_only=True)
    assert_same(native, pytorch, 1e-5)


@needs_native
@pytest.mark.parametrize(
    ("hidden_dim", "n_vectors", "n_features", "n_layers"),
    [(16, 0, 3, 1), (48, 2, 5, 3), (20, 1, 4, 2), (64, 1, 4, 2)],
)
def test_native_forward_matches_other_widths_and_channels(
    hidden_dim, n_vectors, n_features, n_layers
) -> None:
    """The SIMD widths (16, 48, 64: whole vectors), a scalar one (20), no and two vector channels."""
    th.manual_seed(0)
    for model in ("penguin", "egnn"):
        network = build_network(
            model, n_features, n_vectors, hidden_dim=hidden_dim, n_layers=n_layers
        ).double()
        inputs = graphs(n_features=n_features, n_vectors=n_vectors)
        native, pytorch = both_paths(network, *inputs, padding(4, 5), agent_only=True)
        assert_same(native, pytorch, 1e-12)


@needs_native
@pytest.mark.parametrize("threads", ["1", "2"])
def test_native_forward_matches_on_a_batch_split_over_threads(monkeypatch, threads) -> None:
    monkeypatch.setenv("SB3_PENGUIN_KERNEL_THREADS", threads)
    network = build_network("penguin", 4, 1).double()
    native, pytorch = both_paths(network, *graphs(batch=300, nodes=6), agent_only=True)
    assert 300 * 6 * 6 * 32 >= edge_kernel.PARALLEL_THRESHOLD
    assert_same(native, pytorch, 1e-12)


@needs_native
def test_given_and_hand_designed_scores_take_the_native_path() -> None:
    th.manual_seed(0)
    positions, vectors, features = graphs()
    network = build_network("penguin", 4, 1).double()
    alpha = th.rand(4, 5, dtype=th.float64)
    for score in (alpha, 0.3):
        native, pytorch = both_paths(network, positions, vectors, features, symmetry_score=score)
        assert_same(native, pytorch, 1e-12)
    hand = build_network("penguin", 4, 1, symmetry_score=lambda p, f: th.sigmoid(p[..., 0])).double()
    assert_same(*both_paths(hand, positions, vectors, features, agent_only=True), 1e-12)


@needs_native
def test_the_native_path_is_taken_only_with_gradients_off(monkeypatch) -> None:
    calls = []
    original = inference.network_forward
    monkeypatch.setattr(inference, "network_forward", lambda *a, **k: calls.append(1) or original(*a, **k))
    network = build_network("penguin", 4, 1)
    inputs = graphs(dtype=th.float32)
    network(*inputs)
    assert calls == []
    with th.no_grad():
        network(*inputs)
    with th.inference_mode():
        network(*inputs)
    assert calls == [1, 1]
    with th.no_grad(), use_backend("torch"):
        network(*inputs)
    assert calls == [1, 1]


@needs_native
def test_the_comparison_catches_a_miswired_parameter(monkeypatch) -> None:
    """Negative control: the native forward given phi_h's output Linear for phi_e's first Linear."""
    network = build_network("e2gn2", 4, 1).double()
    inputs = graphs()
    original = inference.layer_parameters

    def swapped(layer, use_eq, use_neq):
        params = original(layer, use_eq, use_neq)
        names = [f"{path}.{name}" for path, name in inference.SLOTS]
        params[names.index("phi_e.0.weight")] = params[names.index("phi_h_node.weight")]
        return params

    monkeypatch.setattr(inference, "layer_parameters", swapped)
    native, pytorch = both_paths(network, *inputs)
    assert (native.u - pytorch.u).abs().max() > 1e-6


@needs_native
def test_native_forward_follows_parameter_changes() -> None:
    """Optimizer steps, writes through ``.data``, load_state_dict (also with assign) and ``to``."""
    th.manual_seed(0)
    network = build_network("penguin", 4, 1).double()
    inputs = graphs()
    optimizer = th.optim.Adam(network.parameters(), lr=0.1)
    for change in ("step", "data", "load", "assign", "float"):
        with th.no_grad():
            before = network(*inputs).u.clone()
        tol = 1e-12
        if change == "step":
            network(*inputs).u.sum().backward()
            optimizer.step()
        elif change == "data":
            network.layers[0].phi_h_node.weight.data.mul_(2.0)
        elif change in ("load", "assign"):
            other = build_network("penguin", 4, 1).double()
            network.load_state_dict(other.state_dict(), assign=change == "assign")
        else:
            network.float()
            inputs, before, tol = tuple(t.float() for t in inputs), before.float(), 1e-4
        native, pytorch = both_paths(network, *inputs)
        if change == "float":  # the same values, now computed in float32
            assert native.u.dtype == th.float32 and th.allclose(native.u, before, atol=1e-4)
        else:
            assert not th.allclose(native.u, before)
        assert_same(native, pytorch, tol)


@needs_native
@pytest.mark.parametrize("policy", ["PenguinPolicy", "EGNNPolicy", "GNNPolicy"])
def test_policy_predictions_are_the_same_on_both_paths(policy, monkeypatch) -> None:
    from stable_baselines3 import PPO

    import penguin_envs

    env = penguin_envs.make_vec_env("TagSafety-v0", n_envs=2, seed=0)
    model = PPO(policy, env, seed=0, n_steps=8, batch_size=16, verbose=0)
    obs = env.reset()
    native, _ = model.predict(obs, deterministic=True)
    monkeypatch.setattr(inference, "applies", lambda *_: False)
    pytorch, _ = model.predict(obs, deterministic=True)
    assert abs(native - pytorch).max() <= 1e-5
