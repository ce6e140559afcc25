"""The native network kernel (:mod:`sb3_penguin.network_kernel`) against the PyTorch layers."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch as th
from test_edge_kernel import recording_backend
from torch.utils._python_dispatch import TorchDispatchMode

from sb3_penguin import edge_kernel, network_kernel
from sb3_penguin.edge_kernel import use_kernel
from sb3_penguin.networks import MODEL_CONFIGS, build_network

needs_native = pytest.mark.skipif(not edge_kernel.native_available(), reason="no native library")


def on_network_kernel(tensor: th.Tensor) -> bool:
    """Whether ``tensor`` comes from the autograd node of the network operator."""
    return "sb3_penguin_network_forward" in type(tensor.grad_fn).__name__


class OperatorCalls(TorchDispatchMode):
    """Records every sb3_penguin operator called inside it, with its arguments; ``replace``
    maps an operator to a function of its output, to tamper with it (negative controls)."""

    def __init__(self, replace: dict | None = None) -> None:
        super().__init__()
        self.calls: list[tuple] = []
        self.replace = replace or {}

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        out = func(*args, **kwargs)
        if func.namespace == "sb3_penguin":
            self.calls.append((func, args, kwargs))
            out = self.replace.get(func, lambda x: x)(out)
        return out

    def names(self) -> list[str]:
        return [func.name() for func, _, _ in self.calls]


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
    """``(native, pytorch)`` outputs with gradients off: the network kernel, and the PyTorch layers
    with the PyTorch edge block (``use_kernel("torch")``), which share no native code with it."""
    with th.no_grad():
        native = network(*inputs, **kwargs)
        with use_kernel("torch"):
            pytorch = network(*inputs, **kwargs)
    return native, pytorch


def loss_of(out) -> th.Tensor:
    """A loss that weights every output channel differently (so that swapped channels show)."""
    weights = th.linspace(-1.0, 1.0, out.h.shape[-1], dtype=out.h.dtype)
    loss = (out.h * weights).sum() + out.h.square().sum()
    return loss if out.u is None else loss + (out.u * th.tensor([0.7, -1.3], dtype=out.u.dtype)).sum()


def gradients(network, kernel: str, *inputs, **kwargs) -> tuple:
    """The outputs and every parameter's gradient of :func:`loss_of` on one kernel."""
    network.zero_grad(set_to_none=True)
    with use_kernel(kernel):
        out = network(*inputs, **kwargs)
    loss_of(out).backward()
    grads = {name: p.grad.clone() for name, p in network.named_parameters() if p.grad is not None}
    return out, grads


def assert_same(native, pytorch, tol: float) -> None:
    """Equal to ``tol`` relative to each value's size (and absolute below 1)."""
    assert (native.u is None) == (pytorch.u is None)
    for got, expected in ((native.h, pytorch.h), (native.u, pytorch.u)):
        if got is not None:
            assert got.shape == expected.shape
            assert ((got - expected).abs() / (1.0 + expected.abs())).max() <= tol
    assert th.equal(native.alpha, pytorch.alpha.detach())


@needs_native
@pytest.mark.parametrize("model", ["penguin", "gnn"])
def test_native_forward_matches_pytorch_in_float32(model) -> None:
    th.manual_seed(0)
    network = build_network(model, 4, 1)
    native, pytorch = both_paths(network, *graphs(batch=50, dtype=th.float32), agent_only=True)
    assert_same(native, pytorch, 1e-5)


@needs_native
@pytest.mark.parametrize("model", ["penguin", "gnn"])
def test_network_kernel_reads_subnormal_weights_as_zero(model) -> None:
    """Weights that weight decay has pulled into the subnormals (the RPP ablation) would make the
    arithmetic slow; the kernel reads them as zero. The PyTorch layers keep them, so this can fail."""
    network = build_network(model, 4, 1).float()
    with th.no_grad():
        for parameter in network.parameters():
            parameter.fill_(1e-39)
    native, pytorch = both_paths(network, *graphs(batch=50, dtype=th.float32), agent_only=True)
    assert pytorch.h.abs().max() > 0.0
    assert th.equal(native.h, th.zeros_like(native.h))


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
        native, pytorch = both_paths(network, positions, vectors, features, alpha=score)
        assert_same(native, pytorch, 1e-12)
    hand = build_network("penguin", 4, 1, symmetry_score=lambda p, f: th.sigmoid(p[..., 0])).double()
    assert_same(*both_paths(hand, positions, vectors, features, agent_only=True), 1e-12)


@needs_native
@pytest.mark.parametrize("model", sorted(MODEL_CONFIGS))
@pytest.mark.parametrize("edge_mlp", ["reference", "affine"])
@pytest.mark.parametrize("agent_only", [False, True])
@pytest.mark.parametrize("padded", [False, True])
@pytest.mark.parametrize("final_coordinates", [True, False])
def test_native_matches_pytorch_in_float64(model, edge_mlp, agent_only, padded, final_coordinates) -> None:
    """The forward with gradients off, and with them on every parameter's gradient (the
    estimator's through alpha too), against the PyTorch layers."""
    th.manual_seed(0)
    network = build_network(
        model, 4, 1, edge_mlp=edge_mlp, compute_final_coordinates=final_coordinates
    ).double()
    inputs = (*graphs(), padding(4, 5) if padded else None)
    assert_same(*both_paths(network, *inputs, agent_only=agent_only), 1e-12)
    native, native_grads = gradients(network, "auto", *inputs, agent_only=agent_only)
    assert on_network_kernel(native.h)
    pytorch, pytorch_grads = gradients(network, "torch", *inputs, agent_only=agent_only)
    assert_same(native, pytorch, 1e-12)
    assert (
        set(native_grads)
        == set(pytorch_grads)
        == {n for n, p in network.named_parameters()} - unused(network, agent_only, final_coordinates)
    )
    for name, grad in pytorch_grads.items():
        assert (native_grads[name] - grad).abs().max() <= 1e-10 * (1.0 + grad.abs().max()), name


@needs_native
@pytest.mark.parametrize("model", sorted(MODEL_CONFIGS))
@pytest.mark.parametrize("padded", [False, True])
def test_native_matches_pytorch_with_a_distance_bound(model, padded) -> None:
    """``distance_bound``: the bounded edge feature in the network kernel, forward and every
    parameter's gradient, against the PyTorch layers."""
    th.manual_seed(0)
    network = build_network(model, 4, 1, distance_bound=1.0).double()
    positions, *rest = graphs()
    inputs = (2.0 * positions, *rest, padding(4, 5) if padded else None)
    native, pytorch = both_paths(network, *inputs)
    assert_same(native, pytorch, 1e-12)
    native, native_grads = gradients(network, "auto", *inputs)
    assert on_network_kernel(native.h)
    pytorch, pytorch_grads = gradients(network, "torch", *inputs)
    assert set(native_grads) == set(pytorch_grads)
    for name, grad in pytorch_grads.items():
        assert (native_grads[name] - grad).abs().max() <= 1e-10 * (1.0 + grad.abs().max()), name
    if network.constant_score != 0.0:  # negative control: the bound changes what phi_m reads
        plain = build_network(model, 4, 1).double()
        plain.load_state_dict(network.state_dict())
        with th.no_grad():
            unbounded = plain(*inputs)
        assert (unbounded.h - native.h).abs().max() > 1e-3


def unused(network, agent_only: bool, final_coordinates: bool) -> set[str]:
    """Parameters no output depends on: the last layer's coordinate MLPs without final coordinates."""
    if final_coordinates:
        return set()
    last = f"layers.{len(network.layers) - 1}."
    return {n for n, _ in network.named_parameters() if n.startswith(last) and "phi_u" in n}


@needs_native
@pytest.mark.parametrize("edge_mlp", ["reference", "affine"])
def test_native_gradients_pass_gradcheck(edge_mlp) -> None:
    """Finite differences of a small PEnGUiN network in every weight of one layer and in alpha."""
    th.manual_seed(0)
    network = build_network("penguin", 3, 1, hidden_dim=8, edge_mlp=edge_mlp).double()
    positions, vectors, features = graphs(batch=2, nodes=4, n_features=3)
    mask = padding(2, 4)
    names = [n for n, _ in network.named_parameters() if n.startswith("layers.0.")]
    alpha = th.rand(2, 4, dtype=th.float64, requires_grad=True)

    def outputs(score, *weights):
        params = dict(zip(names, weights, strict=True))
        out = th.func.functional_call(network, params, (positions, vectors, features, mask), {"alpha": score})
        return out.h, out.u

    weights = [dict(network.named_parameters())[n].detach().clone().requires_grad_() for n in names]
    assert th.autograd.gradcheck(outputs, (alpha, *weights), eps=1e-6, atol=1e-7)
    out = outputs(alpha, *weights)
    assert on_network_kernel(out[0])


@needs_native
@pytest.mark.parametrize("dtype", [th.float32, th.float64])
@pytest.mark.parametrize("hidden_dim", [16, 20, 64, 128])
def test_native_gradients_match_at_every_width(dtype, hidden_dim) -> None:
    """Weight gradients of up to 4 whole SIMD vectors of inputs, with a partial one (20), and of
    more than 4 (64 and 128 at every vector width in float64, 128 in float32), which the blocks do
    not hold."""
    th.manual_seed(0)
    network = build_network("penguin", 4, 1, hidden_dim=hidden_dim).to(dtype)
    inputs = (*graphs(dtype=dtype), padding(4, 5, dtype=dtype))
    native, native_grads = gradients(network, "auto", *inputs, agent_only=True)
    pytorch, pytorch_grads = gradients(network, "torch", *inputs, agent_only=True)
    tol = 1e-12 if dtype == th.float64 else 1e-4
    assert_same(native, pytorch, tol)
    for name, grad in pytorch_grads.items():
        assert (native_grads[name] - grad).abs().max() <= tol * (1.0 + grad.abs().max()), name


@needs_native
@pytest.mark.parametrize("threads", ["1", "2", "3"])
def test_native_gradients_match_on_a_batch_split_over_threads(monkeypatch, threads) -> None:
    monkeypatch.setenv("SB3_PENGUIN_KERNEL_THREADS", threads)
    network = build_network("penguin", 4, 1).double()
    inputs = (*graphs(batch=301, nodes=6), padding(301, 6))
    native, native_grads = gradients(network, "auto", *inputs, agent_only=True)
    pytorch, pytorch_grads = gradients(network, "torch", *inputs, agent_only=True)
    assert_same(native, pytorch, 1e-12)
    for name, grad in pytorch_grads.items():
        assert (native_grads[name] - grad).abs().max() <= 1e-10 * (1.0 + grad.abs().max()), name


@needs_native
def test_which_calls_take_the_network_kernel(monkeypatch) -> None:
    calls = []
    original = network_kernel.network_forward
    monkeypatch.setattr(
        network_kernel, "network_forward", lambda *a, **k: calls.append(1) or original(*a, **k)
    )
    network = build_network("penguin", 4, 1)
    positions, vectors, features = graphs(dtype=th.float32)
    network(positions, vectors, features)
    with th.no_grad():
        network(positions, vectors, features)
    with th.inference_mode():
        network(positions, vectors, features)
    assert calls == [1, 1, 1]
    with use_kernel("torch"):
        network(positions, vectors, features)
    with network_kernel.use_network_kernel(False):
        out = network(positions, vectors, features)
    assert not on_network_kernel(out.h)
    # A gradient in the inputs (an equivariance test differentiating through the network) needs
    # the PyTorch layers: the kernel returns none.
    leaf = positions.clone().requires_grad_()
    out = network(leaf, vectors, features)
    assert calls == [1, 1, 1]
    (grad,) = th.autograd.grad(out.u.sum(), leaf)
    assert grad.abs().sum() > 0


@needs_native
def test_the_comparison_catches_a_miswired_parameter(monkeypatch) -> None:
    """Negative control: the native forward given phi_h's output Linear for phi_e's first Linear."""
    network = build_network("e2gn2", 4, 1).double()
    inputs = graphs()
    original = network_kernel._Plan._layer_parameters

    def swapped(plan, layer, use_eq, use_neq):
        params = original(plan, layer, use_eq, use_neq)
        names = [f"{path}.{name}" for path, name in network_kernel.slots()]
        params[names.index("phi_e.0.weight")] = params[names.index("phi_h_node.weight")]
        return params

    monkeypatch.setattr(network_kernel._Plan, "_layer_parameters", swapped)
    native, pytorch = both_paths(network, *inputs)
    assert (native.u - pytorch.u).abs().max() > 1e-6


@needs_native
def test_native_forward_follows_parameter_changes() -> None:
    """Optimizer steps, writes through ``.data``, load_state_dict (also with assign), replaced
    modules and parameters, and ``to``."""
    th.manual_seed(0)
    network = build_network("penguin", 4, 1).double()
    inputs = graphs()
    optimizer = th.optim.Adam(network.parameters(), lr=0.1)
    for change in ("step", "data", "load", "assign", "module", "parameter", "float"):
        with th.no_grad():
            before = network(*inputs).u.clone()
        tol = 1e-12
        if change == "step":
            network(*inputs).u.sum().backward()
            optimizer.step()
        elif change == "data":
            network.layers[0].phi_h_node.weight.data.mul_(2.0)
        elif change == "module":  # a new module object in place of phi_h's output Linear
            network.layers[0].phi_h_node = th.nn.Linear(32, 32).double()
        elif change == "parameter":
            network.layers[-1].phi_m.out.weight = th.nn.Parameter(th.randn(32, 32, dtype=th.float64))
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
    monkeypatch.setattr(network_kernel, "applies", lambda *_: False)
    pytorch, _ = model.predict(obs, deterministic=True)
    assert abs(native - pytorch).max() <= 1e-5


@needs_native
def test_the_gradient_comparison_catches_a_lost_alpha_gradient() -> None:
    """Negative control: a backward that drops alpha's gradient leaves the estimator's wrong."""
    network = build_network("penguin", 4, 1).double()
    inputs = graphs()
    backward = th.ops.sb3_penguin.network_backward.default

    def without_alpha(grads):
        return (*grads[:3], th.zeros_like(grads[3]))

    with OperatorCalls({backward: without_alpha}) as calls:
        _, native_grads = gradients(network, "auto", *inputs)
    assert backward in [func for func, _, _ in calls.calls]
    _, pytorch_grads = gradients(network, "torch", *inputs)
    estimator = [n for n in pytorch_grads if n.startswith("estimator.")]
    assert estimator and all((native_grads[n] - pytorch_grads[n]).abs().max() > 1e-6 for n in estimator)
    others = [n for n in pytorch_grads if not n.startswith("estimator.")]
    assert all((native_grads[n] - pytorch_grads[n]).abs().max() < 1e-10 for n in others)


@needs_native
def test_a_layer_missing_a_part_runs_on_pytorch() -> None:
    """A layer whose phi_e is no longer a module cannot run natively; it falls back, not crashes."""
    network = build_network("e2gn2", 4, 1).double()
    inputs = graphs()
    network(*inputs)
    del network.layers[0].phi_e
    network.layers[0].phi_e = lambda message: th.ones_like(message[..., :1])
    with OperatorCalls() as calls:
        out = network(*inputs)
    assert "sb3_penguin::network_forward" not in calls.names() and not on_network_kernel(out.h)


@needs_native
@pytest.mark.parametrize(
    "run",
    [
        "quick/TagSafety-v0/penguin/0",
        "quick/SpreadBias-v0/egnn/0",
        "edge-mlp-check/TagSafety-v0/penguin/0",
    ],
)
def test_committed_models_act_as_before_on_the_network_kernel(run: str) -> None:
    """Committed models (of the affine and the reference edge MLP form) give the same deterministic
    actions and values on the network kernel as on the PyTorch layers, to float32 round-off."""
    import numpy as np
    from conftest import committed_model
    from stable_baselines3 import PPO

    path = committed_model(run)
    if not path.exists():
        pytest.fail(f"committed model {path} is missing (python tests/data/committed_models.py writes it)")
    model = PPO.load(path, device="cpu")
    model.observation_space.seed(0)
    samples = [model.observation_space.sample() for _ in range(16)]
    obs = {key: np.stack([s[key] for s in samples]) for key in samples[0]}
    obs["mask"] = np.ones_like(obs["mask"])
    obs_tensor, _ = model.policy.obs_to_tensor(obs)
    outputs = {}
    for name, switch in (("kernel", True), ("layers", False)):
        with network_kernel.use_network_kernel(switch), th.no_grad():
            actions, _ = model.predict(obs, deterministic=True)
            values = model.policy.predict_values(obs_tensor)
        outputs[name] = (actions, values.numpy())
    np.testing.assert_allclose(outputs["kernel"][0], outputs["layers"][0], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(outputs["kernel"][1], outputs["layers"][1], rtol=1e-5, atol=1e-5)


@needs_native
@pytest.mark.parametrize("edge_mlp", ["reference", "affine"])
def test_the_slots_name_every_parameter_of_a_layer(edge_mlp) -> None:
    """The native library's slots (``enum Slot``) are a layer's parameters, each once."""
    layer = build_network("penguin", 4, 1, edge_mlp=edge_mlp).layers[0]
    second = "out" if edge_mlp == "reference" else "second"
    named = [f"{path.replace('<second>', second)}.{name}" for path, name in network_kernel.slots()]
    assert len(named) == len(set(named)) and set(named) == {n for n, _ in layer.named_parameters()}
    assert network_kernel.flags() == ("use_eq", "use_neq", "coordinates", "egnn", "affine", "receivers")


def operator_calls(network, *inputs, **kwargs) -> list[tuple]:
    """The sb3_penguin operator calls of a forward and backward of ``network``: (operator,
    arguments), the backward's arguments detached (the backward has no derivative to check)."""
    with OperatorCalls() as calls:
        loss_of(network(*inputs, **kwargs)).backward()
    detach = th.utils._pytree.tree_map_only(th.Tensor, th.Tensor.detach, [args for _, args, _ in calls.calls])
    return [(calls.calls[0][0], calls.calls[0][1]), (calls.calls[1][0], tuple(detach[1]))]


@needs_native
@pytest.mark.parametrize(
    ("model", "edge_mlp", "agent_only", "padded", "bound", "final_coordinates"),
    [
        ("penguin", "reference", True, True, None, True),
        ("egnn", "affine", False, False, 1.0, True),
        ("e2gn2", "reference", False, True, None, False),
        ("gnn", "affine", True, False, None, True),
    ],
)
def test_network_operators_pass_opcheck(
    model, edge_mlp, agent_only, padded, bound, final_coordinates
) -> None:
    """``torch.library.opcheck`` of ``network_forward`` and ``network_backward`` on the arguments a
    network passes them: schema, autograd registration, the fake implementations (the tape's
    length included) against the real outputs, and AOT autograd with dynamic shapes."""
    th.manual_seed(0)
    network = build_network(
        model,
        3,
        1,
        hidden_dim=8,
        edge_mlp=edge_mlp,
        distance_bound=bound,
        compute_final_coordinates=final_coordinates,
    ).double()
    inputs = (*graphs(batch=2, nodes=4, n_features=3), padding(2, 4) if padded else None)
    (forward, args), (backward, backward_args) = operator_calls(network, *inputs, agent_only=agent_only)
    assert (
        forward.name() == "sb3_penguin::network_forward"
        and backward.name() == "sb3_penguin::network_backward"
    )
    assert any(w.requires_grad for w in args[0])  # so that the autograd checks differentiate
    th.library.opcheck(forward, args)
    th.library.opcheck(backward, backward_args)


@needs_native
def test_opcheck_catches_a_wrong_tape_length(monkeypatch) -> None:
    """Negative control: the fake tape one value longer than the native one fails opcheck."""
    network = build_network("penguin", 3, 1, hidden_dim=8).double()
    (forward, args), _ = operator_calls(network, *graphs(batch=2, nodes=4, n_features=3))
    th.library.opcheck(forward, args, test_utils="test_faketensor")
    original = network_kernel._tape_size
    monkeypatch.setattr(network_kernel, "_tape_size", lambda *a: original(*a) + 1)
    with pytest.raises(Exception, match="mismatched tensor metadata"):
        th.library.opcheck(forward, args, test_utils="test_faketensor")


def compiled_and_eager(network, inputs, backend, **kwargs):
    """The loss and every parameter's gradient, compiled with ``fullgraph=True`` and eagerly."""
    parameters = list(network.parameters())

    def loss(*graph_inputs):
        return loss_of(network(*graph_inputs, **kwargs))

    results = []
    for function in (th.compile(loss, fullgraph=True, backend=backend), loss):
        value = function(*inputs)
        results.append((value, th.autograd.grad(value, parameters, allow_unused=True)))
    return results


@needs_native
@pytest.mark.parametrize("network_kernel_on", [True, False])
def test_compiled_network_matches_eager_in_one_graph(network_kernel_on) -> None:
    """A GraphNetwork compiles with ``fullgraph=True`` (no graph break) on the network operator, or
    on the edge operator in its PyTorch layers; loss and gradients equal eager's."""
    th.manual_seed(0)
    network = build_network("penguin", 4, 1, check_inputs=False).double()
    operators: list[str] = []
    with network_kernel.use_network_kernel(network_kernel_on):
        (got, got_grads), (expected, grads) = compiled_and_eager(
            network, graphs(), recording_backend(operators), agent_only=True
        )
    th.testing.assert_close(got, expected, rtol=1e-12, atol=1e-12)
    for a, b in zip(got_grads, grads, strict=True):
        assert (a is None) == (b is None)
        if a is not None:
            th.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)
    name = "network" if network_kernel_on else "edge"
    assert set(operators) == {f"sb3_penguin.{name}_forward.default", f"sb3_penguin.{name}_backward.default"}


@needs_native
@pytest.mark.expensive
def test_inductor_compiled_network_matches_eager() -> None:
    """The same with inductor, which calls the operators from its generated code (about a minute
    and a half of compiling on two cores)."""
    th.manual_seed(0)
    network = build_network("penguin", 4, 1, check_inputs=False).double()
    (got, got_grads), (expected, grads) = compiled_and_eager(network, graphs(), "inductor", agent_only=True)
    th.testing.assert_close(got, expected, rtol=1e-12, atol=1e-12)
    for a, b in zip(got_grads, grads, strict=True):
        if a is not None:
            th.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


@needs_native
def test_a_compiled_policy_is_one_graph_with_both_networks_operators() -> None:
    """``torch.compile`` of a PenguinPolicy's PPO loss terms: one graph, no break, holding the
    network operator of the policy and the value network, and equal to eager."""
    from stable_baselines3 import PPO

    import penguin_envs

    env = penguin_envs.make_vec_env("TagSafety-v0", n_envs=2, seed=0)
    model = PPO("PenguinPolicy", env, seed=0, n_steps=8, batch_size=16, verbose=0)
    obs, _ = model.policy.obs_to_tensor(env.reset())
    actions = th.zeros(env.num_envs, *env.action_space.shape)

    def terms(observations):
        values, log_prob, entropy = model.policy.evaluate_actions(observations, actions)
        return values.sum() + log_prob.sum()

    explanation = th._dynamo.explain(terms)(obs)
    assert (explanation.graph_count, explanation.graph_break_count) == (1, 0), explanation.break_reasons
    operators = [
        str(n.target) for g in explanation.graphs for n in g.graph.nodes if "sb3_penguin" in str(n.target)
    ]
    assert operators.count("sb3_penguin.network_forward") == 2  # policy and value networks
    th.testing.assert_close(th.compile(terms, fullgraph=True, backend="aot_eager")(obs), terms(obs))


def test_the_compute_path_names_the_path_and_the_instruction_set() -> None:
    if not edge_kernel.native_available():  # no compiler or no ninja: everything runs in PyTorch
        assert network_kernel.compute_path() == "pytorch" and edge_kernel.native_isa() is None
        return
    isa = edge_kernel.native_isa()
    flags = next(line for line in open("/proc/cpuinfo") if line.startswith("flags")).split()
    # -march=native: the library is built for this machine's widest vectors, AVX-512 left out
    # under SB3_PENGUIN_ISA=avx2.
    avx512 = "avx512f" in flags and os.environ.get("SB3_PENGUIN_ISA", "native") != "avx2"
    assert isa == ("avx512f" if avx512 else "avx2+fma" if {"avx2", "fma"} <= set(flags) else isa)
    with network_kernel.use_network_kernel(True):
        assert network_kernel.compute_path() == f"network kernel ({isa})"
    with network_kernel.use_network_kernel(False):
        assert network_kernel.compute_path() == f"layers with the edge kernel ({isa})"
    with use_kernel("torch"):
        assert network_kernel.compute_path() == "pytorch"


#: The tests that a build for another instruction set must pass too: every network and the edge
#: block against PyTorch in float64 (values and gradients, bounded and not), and the path it names.
OTHER_ISA_TESTS = (
    "test_network_kernel.py::test_native_matches_pytorch_in_float64",
    "test_network_kernel.py::test_native_matches_pytorch_with_a_distance_bound",
    "test_network_kernel.py::test_native_gradients_match_at_every_width",
    "test_network_kernel.py::test_the_compute_path_names_the_path_and_the_instruction_set",
    "test_edge_kernel.py::test_native_matches_reference",
    "test_edge_kernel.py::test_native_matches_reference_with_a_distance_bound",
)


@pytest.mark.expensive
def test_the_avx2_build_matches_pytorch() -> None:
    """SB3_PENGUIN_ISA=avx2 builds the 16-register AVX2 + FMA blocks (on an AVX-512 machine too),
    which a CPU without AVX-512 runs: they pass the float64 comparisons in a fresh process."""
    tests = [
        str(Path(__file__).with_name(name.split("::")[0])) + "::" + name.split("::")[1]
        for name in OTHER_ISA_TESTS
    ]
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *tests],
        capture_output=True,
        text=True,
        env={**os.environ, "SB3_PENGUIN_ISA": "avx2"},  # its own build key: cached apart
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    assert " passed" in result.stdout and "skipped" not in result.stdout, result.stdout[-2000:]


def test_a_bad_instruction_set_cap_names_the_choices(monkeypatch) -> None:
    monkeypatch.setenv("SB3_PENGUIN_ISA", "avx1024")
    with pytest.raises(
        ValueError, match=r"SB3_PENGUIN_ISA must be one of \['avx2', 'native'\], got 'avx1024'"
    ):
        edge_kernel._builds()
