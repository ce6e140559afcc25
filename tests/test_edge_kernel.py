"""The native edge kernel matches the PyTorch reference, values and gradients, on every code path."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest
import torch as th

from sb3_penguin import edge_kernel
from sb3_penguin.edge_kernel import (
    GateWeights,
    distance_feature,
    edge_messages,
    edge_messages_reference,
    use_kernel,
)
from sb3_penguin.networks import MODEL_CONFIGS, build_network

HAS_COMPILER = shutil.which(os.environ.get("CXX", "c++")) is not None


def test_native_kernel_builds_where_a_compiler_exists() -> None:
    if not HAS_COMPILER:
        pytest.skip("no C++ compiler: graph layers use the PyTorch edge block")
    assert edge_kernel.native_available(), edge_kernel.native_error()


needs_native = pytest.mark.skipif(not HAS_COMPILER, reason="no C++ compiler to build the native kernel")


#: The edge MLP's forms: ``c_ij = a_ij`` (affine), ``c_ij = SiLU(W_m a_ij + b_m)`` (reference).
FORMS = ("affine", "reference")


def make_inputs(
    dtype: th.dtype,
    batch: int = 7,
    n_receivers: int = 5,
    n_senders: int = 5,
    width: int = 32,
    gate_width: int = 32,
    positions: bool = True,
    masked: bool = False,
    gate: bool = True,
    scale: float = 1.0,
    seed: int = 0,
    form: str = "affine",
):
    """Random inputs; ``form="reference"`` adds the per-edge second layer (``message_weight``, ``message_bias``)."""
    generator = th.Generator().manual_seed(seed)

    def randn(*shape):
        return (scale * th.randn(*shape, generator=generator, dtype=dtype)).requires_grad_()

    edge_mask = None
    if masked:
        edge_mask = (th.rand(batch, n_receivers, n_senders, generator=generator) > 0.3).to(dtype)
        edge_mask = edge_mask * (1.0 - th.eye(n_receivers, n_senders, dtype=dtype))
    gate_weights = None
    if gate:
        gate_weights = GateWeights(
            (0.2 * th.randn(gate_width, width, generator=generator, dtype=dtype)).requires_grad_(),
            randn(gate_width),
            randn(gate_width),
        )
    inputs = dict(
        receivers=randn(batch, n_receivers, width),
        senders=randn(batch, n_senders, width),
        positions=randn(batch, n_senders, 2) if positions else None,
        distance_weight=randn(width) if positions else None,
        edge_mask=edge_mask,
        gate=gate_weights,
    )
    assert form in FORMS
    reference = form == "reference"  # drawn last, so the other inputs do not depend on the form
    inputs["message_weight"] = (
        (0.3 * th.randn(width, width, generator=generator, dtype=dtype)).requires_grad_()
        if reference
        else None
    )
    inputs["message_bias"] = randn(width) if reference else None
    return inputs


def leaves(inputs: dict) -> list[th.Tensor]:
    tensors = [inputs[k] for k in ("receivers", "senders", "positions", "distance_weight")]
    tensors += list(inputs["gate"] or ())
    tensors += [inputs["message_weight"], inputs["message_bias"]]
    return [t for t in tensors if t is not None]


def outputs_and_grads(inputs: dict, kernel: str):
    summed, pair = edge_messages(**inputs, kernel=kernel)
    # Uneven output weights, so that every output element's gradient path is checked.
    loss = (summed * th.linspace(-1.0, 2.0, summed.numel(), dtype=summed.dtype).view_as(summed)).sum()
    if pair is not None:
        loss = loss + (pair * th.linspace(2.0, -1.0, pair.numel(), dtype=pair.dtype).view_as(pair)).sum()
    return summed, pair, th.autograd.grad(loss, leaves(inputs))


@needs_native
@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("dtype", [th.float64, th.float32])
@pytest.mark.parametrize(("positions", "gate"), [(True, True), (True, False), (False, False)])
@pytest.mark.parametrize("masked", [False, True])
@pytest.mark.parametrize("n_receivers", [5, 1])
# vector fast path, generic path, and H = 32 with a gate width the fast path does not take
@pytest.mark.parametrize(("width", "gate_width"), [(32, 32), (8, 16), (32, 16)])
def test_native_matches_reference(
    form, dtype, positions, gate, masked, n_receivers, width, gate_width
) -> None:
    inputs = make_inputs(
        dtype,
        n_receivers=n_receivers,
        width=width,
        gate_width=gate_width,
        positions=positions,
        masked=masked,
        gate=gate,
        form=form,
    )
    reference = outputs_and_grads(inputs, "torch")
    native = outputs_and_grads(inputs, "native")
    tolerance = {"rtol": 1e-10, "atol": 1e-10} if dtype == th.float64 else {"rtol": 1e-4, "atol": 1e-4}
    th.testing.assert_close(native[0], reference[0], **tolerance)
    assert (native[1] is None) == (not gate)
    if gate:
        th.testing.assert_close(native[1], reference[1], **tolerance)
    assert len(native[2]) == len(reference[2]) == len(leaves(inputs)) > 0
    for got, expected in zip(native[2], reference[2]):
        th.testing.assert_close(got, expected, **tolerance)


@needs_native
@pytest.mark.parametrize(
    ("form", "width", "gate_width"), [("affine", 32, 32), ("reference", 32, 32), ("reference", 8, 16)]
)
def test_native_gradients_pass_gradcheck(form, width, gate_width) -> None:
    inputs = make_inputs(
        th.float64,
        batch=2,
        n_receivers=3,
        n_senders=4,
        width=width,
        gate_width=gate_width,
        masked=True,
        form=form,
    )
    names = ["receivers", "senders", "positions", "distance_weight"]
    second = ["message_weight", "message_bias"] if form == "reference" else []

    def function(receivers, senders, positions, distance_weight, weight, bias, out, *message):
        summed, pair = edge_messages(
            receivers,
            senders,
            positions,
            distance_weight,
            inputs["edge_mask"],
            GateWeights(weight, bias, out),
            "native",
            **dict(zip(second, message)),
        )
        return summed, pair

    tensors = [inputs[n] for n in names] + list(inputs["gate"]) + [inputs[n] for n in second]
    assert th.autograd.gradcheck(function, tensors)


def recording_backend(operators: list[str]):
    """A ``torch.compile`` backend (AOT autograd, graphs run eagerly) that records the sb3_penguin
    operators of the forward and backward graphs it is given."""
    from functorch.compile import make_boxed_func
    from torch._dynamo.backends.common import aot_autograd

    def record(graph, example_inputs):
        operators.extend(str(n.target) for n in graph.graph.nodes if "sb3_penguin" in str(n.target))
        return make_boxed_func(graph.forward)

    return aot_autograd(fw_compiler=record, bw_compiler=record)


def operator_arguments(inputs: dict, distance_bound: float = 0.0, threads: int = 1) -> tuple:
    """``torch.ops.sb3_penguin.edge_forward``'s arguments for :func:`make_inputs`' inputs (and the
    operators loaded)."""
    assert edge_kernel.native_available(), edge_kernel.native_error()
    tensors = [inputs[k] for k in ("receivers", "senders", "positions", "distance_weight", "edge_mask")]
    tensors += list(inputs["gate"] or (None,) * 3) + [inputs["message_weight"], inputs["message_bias"]]
    return (*tensors, distance_bound, threads)


@needs_native
@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize(("positions", "gate"), [(True, True), (True, False), (False, False)])
# vector fast path without a bound, generic path with one
@pytest.mark.parametrize(("width", "gate_width", "bound"), [(32, 32, 0.0), (8, 16, 0.8)])
def test_edge_operators_pass_opcheck(form, positions, gate, width, gate_width, bound) -> None:
    """``torch.library.opcheck`` of both operators: the schema (no input mutated, no output aliasing
    an input), the autograd registration, the fake implementation against the real outputs'
    shapes, dtypes and strides, and AOT autograd with dynamic shapes (which runs the forward's
    autograd formula, hence ``edge_backward``, against eager)."""
    inputs = make_inputs(
        th.float64,
        batch=2,
        n_receivers=3,
        n_senders=4,
        width=width,
        gate_width=gate_width,
        positions=positions,
        masked=True,
        gate=gate,
        form=form,
    )
    args = operator_arguments(inputs, bound)
    th.library.opcheck(th.ops.sb3_penguin.edge_forward.default, args)
    summed, pair = th.ops.sb3_penguin.edge_forward(*args)
    assert pair.shape == (2, 3, 2 if gate else 0)
    generator = th.Generator().manual_seed(1)
    grads = [th.randn(t.shape, generator=generator, dtype=t.dtype) for t in (summed, pair)]
    detached = [t.detach() if isinstance(t, th.Tensor) else t for t in args[:-2]]
    backward_args = (grads[0], grads[1] if gate else None, *detached, bound, positions, 1)
    th.library.opcheck(th.ops.sb3_penguin.edge_backward.default, backward_args)


@needs_native
def test_opcheck_catches_a_wrong_fake_implementation() -> None:
    """Negative control: a fake ``edge_forward`` one channel short fails opcheck."""
    args = operator_arguments(make_inputs(th.float64, batch=2, width=8, gate_width=16))

    def one_short(*fake_args):
        summed, pair = edge_kernel._edge_forward_fake(*fake_args)
        return summed[..., :-1], pair

    th.library.register_fake("sb3_penguin::edge_forward", one_short)
    try:
        with pytest.raises(Exception, match="mismatched tensor metadata"):
            th.library.opcheck(th.ops.sb3_penguin.edge_forward.default, args, test_utils="test_faketensor")
    finally:
        th.library.register_fake("sb3_penguin::edge_forward", edge_kernel._edge_forward_fake)
    th.library.opcheck(th.ops.sb3_penguin.edge_forward.default, args, test_utils="test_faketensor")


@needs_native
@pytest.mark.parametrize("operator", ["edge", "network"])
def test_a_second_derivative_raises(operator) -> None:
    """The kernels are differentiable once; differentiating their backward raises instead of
    treating it as a constant."""
    if operator == "edge":
        inputs = make_inputs(th.float64, width=8, gate_width=16, form="reference")
        summed, pair = edge_messages(**inputs, kernel="native")
        loss, leaf = summed.square().sum() + pair.square().sum(), inputs["receivers"]
    else:
        network = build_network("penguin", 4, 1, hidden_dim=8).double()
        out = network(
            th.randn(2, 4, 2, dtype=th.float64),
            th.zeros(2, 4, 1, 2, dtype=th.float64),
            th.randn(2, 4, 4, dtype=th.float64),
        )
        loss, leaf = out.h.square().sum(), network.embedding.weight
    (grad,) = th.autograd.grad(loss, leaf, create_graph=True)
    with pytest.raises(RuntimeError, match="differentiable once"):
        th.autograd.grad(grad.sum(), leaf)


@needs_native
@pytest.mark.parametrize("form", FORMS)
def test_compiled_edge_block_matches_eager_in_one_graph(form) -> None:
    """``torch.compile(fullgraph=True)`` traces the operators (no graph break) and its values and
    gradients equal eager's; the graph holds both operators, forward and backward."""
    inputs = make_inputs(th.float64, width=8, gate_width=16, masked=True, form=form)
    tensors = leaves(inputs)

    def loss(*_):
        summed, pair = edge_messages(**inputs, kernel="native", distance_bound=1.5)
        return summed.square().sum() + (pair * th.tensor([0.7, -1.3], dtype=pair.dtype)).sum()

    operators: list[str] = []
    compiled = th.compile(loss, fullgraph=True, backend=recording_backend(operators))
    got = compiled()
    expected = loss()
    th.testing.assert_close(got, expected, rtol=1e-12, atol=1e-12)
    for a, b in zip(th.autograd.grad(got, tensors), th.autograd.grad(expected, tensors), strict=True):
        th.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)
    assert operators == ["sb3_penguin.edge_forward.default", "sb3_penguin.edge_backward.default"]


def test_distance_feature_is_the_squared_distance_near_zero_and_bounded_far_away() -> None:
    squared = th.tensor([0.0, 1e-4, 1.0, 4.0, 1e2, 1e8], dtype=th.float64)
    bounded = distance_feature(squared, 2.0)
    assert distance_feature(squared, None) is squared
    assert (bounded <= 4.0).all() and (bounded <= squared).all()
    th.testing.assert_close(bounded[:2], squared[:2], rtol=1e-8, atol=0.0)
    assert bounded[-1] == pytest.approx(4.0) and bounded[2] < 1.0


@needs_native
@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("dtype", [th.float64, th.float32])
@pytest.mark.parametrize("masked", [False, True])
@pytest.mark.parametrize(("width", "gate_width"), [(32, 32), (8, 16)])
def test_native_matches_reference_with_a_distance_bound(form, dtype, masked, width, gate_width) -> None:
    """The bounded edge feature ``c^2 tanh(|d|^2 / c^2)``, values and gradients (the positions'
    included), on the vector and the generic path."""
    inputs = make_inputs(dtype, width=width, gate_width=gate_width, masked=masked, form=form, scale=1.5)
    bounded = {**inputs, "distance_bound": 1.0}
    reference = outputs_and_grads(bounded, "torch")
    native = outputs_and_grads(bounded, "native")
    tolerance = {"rtol": 1e-10, "atol": 1e-10} if dtype == th.float64 else {"rtol": 1e-4, "atol": 1e-4}
    for got, expected in zip([*native[:2], *native[2]], [*reference[:2], *reference[2]], strict=True):
        th.testing.assert_close(got, expected, **tolerance)
    # Negative control: the bound acts at these distances, so ignoring it would be seen.
    unbounded = outputs_and_grads(inputs, "native")
    assert (unbounded[0] - native[0]).abs().max() > 1e-2
    assert (unbounded[2][2] - native[2][2]).abs().max() > 1e-2  # the positions' gradient


@needs_native
def test_native_gradients_pass_gradcheck_with_a_distance_bound() -> None:
    inputs = make_inputs(th.float64, batch=2, n_receivers=3, n_senders=4, width=8, gate_width=16, masked=True)

    def function(receivers, senders, positions, distance_weight, weight, bias, out):
        gate = GateWeights(weight, bias, out)
        return edge_messages(
            receivers,
            senders,
            positions,
            distance_weight,
            inputs["edge_mask"],
            gate,
            "native",
            distance_bound=0.8,
        )

    tensors = [inputs[n] for n in ("receivers", "senders", "positions", "distance_weight")] + list(
        inputs["gate"]
    )
    assert th.autograd.gradcheck(function, tensors)


@needs_native
@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("dtype", [th.float32, th.float64])
@pytest.mark.parametrize("scale", [30.0, 1e3, 1e6])
def test_native_is_finite_and_matches_on_large_inputs(form, dtype, scale) -> None:
    inputs = make_inputs(dtype, scale=scale, gate=False, form=form)
    native, reference = outputs_and_grads(inputs, "native"), outputs_and_grads(inputs, "torch")
    assert th.isfinite(native[0]).all() and all(th.isfinite(g).all() for g in native[2])
    # Sums of terms of size ~scale cancel, so the rounding error scales with the inputs.
    precision = 1e-6 if dtype == th.float32 else 1e-14
    th.testing.assert_close(native[0], reference[0], rtol=10 * precision, atol=10 * precision * scale)


@needs_native
def test_loading_the_kernel_keeps_denormals() -> None:
    """A library built with -ffast-math would set flush-to-zero for the whole process."""
    edge_kernel.native_available()
    tiny = th.tensor([1e-40], dtype=th.float32)
    assert (tiny * 1.0).item() != 0.0


@needs_native
@pytest.mark.parametrize("threads", ["1", "2"])
@pytest.mark.parametrize("form", FORMS)
def test_native_flushes_subnormals_and_restores_the_callers_mode(monkeypatch, threads, form) -> None:
    """Subnormal inputs read as zero inside the kernel (no slow subnormal arithmetic), on every
    thread; the PyTorch reference keeps them, which shows that the test can fail."""
    monkeypatch.setenv("SB3_PENGUIN_KERNEL_THREADS", threads)
    inputs = make_inputs(th.float32, batch=64, positions=False, gate=False, scale=1e-39, form=form)
    if form == "reference":  # b_m = 0, so that c_ij = silu(W_m a_ij) is subnormal too
        inputs["message_bias"] = th.zeros_like(inputs["message_bias"])
    with th.no_grad():
        native, _ = edge_messages(**inputs, kernel="native")
        reference, _ = edge_messages(**inputs, kernel="torch")
    assert reference.abs().max() > 0.0
    assert th.equal(native, th.zeros_like(native))
    assert (th.tensor([1e-40], dtype=th.float32) * 1.0).item() != 0.0


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"senders": th.zeros(7, 5, 16)}, "senders has shape"),
        ({"positions": th.zeros(7, 4, 2)}, "positions has shape"),
        ({"positions": th.zeros(7, 5, 3)}, "positions has shape"),
        ({"edge_mask": th.zeros(7, 4, 5)}, "edge_mask has shape"),
        ({"distance_weight": None}, "given together"),
        ({"positions": None, "distance_weight": None}, "a gate needs positions"),
        (
            {"message_weight": th.zeros(32, 16), "message_bias": th.zeros(32)},
            r"message_weight has shape \(32, 16\), expected \(32, 32\)",
        ),
        (
            {"message_weight": th.zeros(16, 32), "message_bias": th.zeros(32)},
            r"message_weight has shape \(16, 32\), expected \(32, 32\)",
        ),
        (
            {"message_weight": th.zeros(32, 32), "message_bias": th.zeros(16)},
            r"message_bias has shape \(16,\), expected \(32,\)",
        ),
        ({"message_weight": th.zeros(32, 32)}, "message_weight and message_bias must be given together"),
        ({"message_bias": th.zeros(32)}, "message_weight and message_bias must be given together"),
    ],
)
@pytest.mark.parametrize("kernel", ["auto", "torch"])
def test_bad_shapes_name_the_tensor(change, message, kernel) -> None:
    inputs = {**make_inputs(th.float32), **change}
    with pytest.raises(ValueError, match=message):
        edge_messages(**inputs, kernel=kernel)


@pytest.mark.parametrize("missing", ["message_weight", "message_bias"])
def test_reference_needs_both_tensors_of_the_second_layer(missing) -> None:
    inputs = make_inputs(th.float64, form="reference")
    inputs[missing] = None
    with pytest.raises(ValueError, match="message_weight and message_bias must be given together"):
        edge_messages_reference(**inputs)


def naive_edge_messages(inputs: dict) -> tuple[th.Tensor, th.Tensor | None]:
    """The edge block edge by edge, in Python loops: an independent check of the PyTorch reference."""
    silu = th.nn.functional.silu
    receivers, senders, positions = inputs["receivers"], inputs["senders"], inputs["positions"]
    gate, edge_mask = inputs["gate"], inputs["edge_mask"]
    batch, n_receivers, _ = receivers.shape
    summed = th.zeros_like(receivers)
    pair = None if gate is None else receivers.new_zeros(batch, n_receivers, 2)
    for b in range(batch):
        for i in range(n_receivers):
            for j in range(senders.shape[1]):
                mask = float(i != j) if edge_mask is None else edge_mask[b, i, j]
                pre = receivers[b, i] + senders[b, j]
                if positions is not None:
                    diff = positions[b, i] - positions[b, j]
                    pre = pre + diff.square().sum() * inputs["distance_weight"]
                message = silu(pre)
                if inputs["message_weight"] is not None:
                    message = silu(inputs["message_weight"] @ message + inputs["message_bias"])
                summed[b, i] += mask * message
                if gate is not None:
                    pair[b, i] += mask * (gate.out @ silu(gate.weight @ message + gate.bias)) * diff
    return summed, pair


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize(("positions", "gate"), [(True, True), (False, False)])
@pytest.mark.parametrize("masked", [False, True])
def test_reference_matches_the_edge_by_edge_definition(form, positions, gate, masked) -> None:
    inputs = make_inputs(
        th.float64,
        batch=2,
        n_receivers=2,
        n_senders=4,
        width=8,
        gate_width=4,
        positions=positions,
        masked=masked,
        gate=gate,
        form=form,
    )
    summed, pair = edge_messages_reference(**inputs)
    expected_summed, expected_pair = naive_edge_messages(inputs)
    th.testing.assert_close(summed, expected_summed, rtol=1e-12, atol=1e-12)
    if gate:
        th.testing.assert_close(pair, expected_pair, rtol=1e-12, atol=1e-12)
    else:
        assert pair is None and expected_pair is None


def test_unknown_kernel_is_rejected() -> None:
    with pytest.raises(ValueError, match="kernel must be one of"):
        edge_messages(**make_inputs(th.float32), kernel="cuda")
    with pytest.raises(ValueError, match="kernel must be one of"), use_kernel("fast"):
        pass


def test_native_refuses_what_it_cannot_run() -> None:
    inputs = make_inputs(th.float32, gate=False)
    inputs = {k: v.detach().half() if isinstance(v, th.Tensor) else v for k, v in inputs.items()}
    with pytest.raises(ValueError, match="use kernel='torch'"):
        edge_messages(**inputs, kernel="native")


def run_python(code: str, **env: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter (the kernel's load state is per process)."""
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env={**os.environ, **env}
    )
    assert result.returncode == 0, result.stderr
    return result


def test_disabled_by_environment_falls_back_without_warning(tmp_path) -> None:
    code = (
        "import warnings, torch as th\n"
        "from sb3_penguin import edge_kernel\n"
        # after the imports: a third-party import-time deprecation is not the kernel's warning
        "warnings.simplefilter('error')\n"
        "r = th.randn(2, 3, 32); y, _ = edge_kernel.edge_messages(r, r)\n"
        "assert not edge_kernel.native_available()\n"
        "print(edge_kernel.native_error())\n"
    )
    result = run_python(code, SB3_PENGUIN_NATIVE="0", SB3_PENGUIN_CACHE=str(tmp_path))
    assert "SB3_PENGUIN_NATIVE=0" in result.stdout


def test_a_broken_compiler_warns_once_and_falls_back(tmp_path) -> None:
    code = (
        "import warnings, torch as th\n"
        "from sb3_penguin import edge_kernel\n"
        "r = th.randn(2, 3, 32)\n"
        "second = {'message_weight': th.randn(32, 32), 'message_bias': th.randn(32)}\n"
        "with warnings.catch_warnings(record=True) as caught:\n"
        "    warnings.simplefilter('always')\n"
        "    y, _ = edge_kernel.edge_messages(r, r)\n"
        "    y2, _ = edge_kernel.edge_messages(r, r)\n"
        "    y3, _ = edge_kernel.edge_messages(r, r, **second)\n"
        "assert len(caught) == 1, caught\n"
        "assert 'could not build its native edge kernel' in str(caught[0].message)\n"
        "ref, _ = edge_kernel.edge_messages_reference(r, r)\n"
        "assert th.equal(y, ref)\n"
        "assert th.equal(y3, edge_kernel.edge_messages_reference(r, r, **second)[0])\n"
    )
    run_python(code, CXX="/nonexistent/c++", SB3_PENGUIN_CACHE=str(tmp_path))


@needs_native
@pytest.mark.parametrize("model", sorted(MODEL_CONFIGS))
@pytest.mark.parametrize("padded", [False, True])
def test_whole_networks_match_on_both_kernels(model, padded) -> None:
    """A graph network's outputs and every parameter gradient agree between the two edge blocks."""
    th.manual_seed(0)
    batch, nodes = 6, 5
    positions, vectors = (
        th.randn(batch, nodes, 2, dtype=th.float64),
        th.randn(batch, nodes, 1, 2, dtype=th.float64),
    )
    features = th.randn(batch, nodes, 4, dtype=th.float64)
    node_mask = None
    if padded:
        node_mask = th.ones(batch, nodes, dtype=th.float64)
        node_mask[::2, -2:] = 0.0
    network = build_network(model, 4, 1).double()
    results = []
    for kernel in ("torch", "native"):
        with use_kernel(kernel):
            out = network(positions, vectors, features, node_mask, agent_only=True)
        network.zero_grad()
        (out.u.square().sum() + out.h.sum()).backward()
        results.append((out.h, out.u, [p.grad.clone() for p in network.parameters() if p.grad is not None]))
    (h_ref, u_ref, g_ref), (h_nat, u_nat, g_nat) = results
    th.testing.assert_close(h_nat, h_ref, rtol=1e-10, atol=1e-10)
    th.testing.assert_close(u_nat, u_ref, rtol=1e-10, atol=1e-10)
    assert len(g_nat) == len(g_ref) > 0
    for got, expected in zip(g_nat, g_ref):
        th.testing.assert_close(got, expected, rtol=1e-10, atol=1e-10)


@needs_native
@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("threads", ["1", "2", "3"])
@pytest.mark.parametrize(
    ("batch", "n_receivers", "width", "gate_width"), [(61, 6, 32, 32), (181, 2, 32, 32), (91, 6, 24, 8)]
)
def test_threaded_kernel_matches_reference(
    monkeypatch, form, threads, batch, n_receivers, width, gate_width
) -> None:
    """Batches big enough to be split over threads (per-thread gradient sums, then reduced)."""
    monkeypatch.setenv("SB3_PENGUIN_KERNEL_THREADS", threads)
    inputs = make_inputs(
        th.float64,
        batch=batch,
        n_receivers=n_receivers,
        n_senders=6,
        width=width,
        gate_width=gate_width,
        form=form,
    )
    assert batch * n_receivers * 6 * width >= edge_kernel.PARALLEL_THRESHOLD
    reference, native = outputs_and_grads(inputs, "torch"), outputs_and_grads(inputs, "native")
    th.testing.assert_close(native[0], reference[0], rtol=1e-10, atol=1e-10)
    th.testing.assert_close(native[1], reference[1], rtol=1e-10, atol=1e-10)
    assert len(native[2]) == len(reference[2]) == len(leaves(inputs))
    for got, expected in zip(native[2], reference[2]):
        th.testing.assert_close(got, expected, rtol=1e-10, atol=1e-10)


@needs_native
@pytest.mark.parametrize("form", FORMS)
def test_native_backward_reads_non_contiguous_output_grads(form) -> None:
    """Output gradients that are strided views (as from slicing ``y``) are copied and kept alive."""
    inputs = make_inputs(th.float64, masked=True, form=form)
    generator = th.Generator().manual_seed(1)
    grad_summed = th.randn(7, 5, 64, generator=generator, dtype=th.float64)[..., ::2]
    grad_pair = th.randn(7, 5, 4, generator=generator, dtype=th.float64)[..., 1::2]
    assert not grad_summed.is_contiguous() and not grad_pair.is_contiguous()
    grads = {}
    for kernel in ("torch", "native"):
        outputs = edge_messages(**inputs, kernel=kernel)
        grads[kernel] = th.autograd.grad(outputs, leaves(inputs), (grad_summed, grad_pair))
    for got, expected in zip(grads["native"], grads["torch"]):
        th.testing.assert_close(got, expected, rtol=1e-10, atol=1e-10)


@needs_native
@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize(("positions", "gate"), [(True, True), (True, False), (False, False)])
@pytest.mark.parametrize(("width", "gate_width"), [(32, 32), (8, 16)])
def test_inference_path_matches_reference(form, positions, gate, width, gate_width) -> None:
    """Under no_grad the kernel runs without an autograd node; the values are the same."""
    inputs = make_inputs(
        th.float64, gate=gate, positions=positions, masked=True, width=width, gate_width=gate_width, form=form
    )
    with th.no_grad():
        native = edge_messages(**inputs, kernel="native")
        reference = edge_messages(**inputs, kernel="torch")
    assert native[0].grad_fn is None
    th.testing.assert_close(native[0], reference[0], rtol=1e-10, atol=1e-10)
    if gate:
        th.testing.assert_close(native[1], reference[1], rtol=1e-10, atol=1e-10)
    else:
        assert native[1] is None and reference[1] is None


@needs_native
def test_bad_thread_count_is_named(monkeypatch) -> None:
    monkeypatch.setenv("SB3_PENGUIN_KERNEL_THREADS", "two")
    with pytest.raises(ValueError, match="SB3_PENGUIN_KERNEL_THREADS must be a positive integer"):
        edge_messages(**make_inputs(th.float32, batch=61, n_receivers=6, n_senders=6), kernel="native")
