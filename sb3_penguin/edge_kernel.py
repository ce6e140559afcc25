"""The edge block of :class:`~sb3_penguin.layers.PartiallyEquivariantLayer`, fused into one native kernel.

For every edge ``(i, j)`` with edge mask ``w_ij`` (1 for a real edge ``j != i``, else 0) and
``d_ij = u_i - u_j`` it computes the edge's hidden state ``a_ij``, its message ``c_ij`` in one of
two forms, and their sums

.. math::

    a_{ij} &= \\mathrm{SiLU}(r_i + s_j + e_{ij} w_e), \\quad
        e_{ij} = \\|d_{ij}\\|^2 \\ \\text{or, with a distance bound } c, \\ c^2 \\tanh(\\|d_{ij}\\|^2 / c^2) \\\\
    c_{ij} &= a_{ij} \\quad \\text{(affine form)} \\qquad
        c_{ij} = \\mathrm{SiLU}(W_m a_{ij} + b_m) \\quad \\text{(reference form)} \\\\
    y_i &= \\sum_j w_{ij} c_{ij} \\\\
    p_i &= \\sum_j w_{ij}\\, w_o^\\top \\mathrm{SiLU}(W_g c_{ij} + b_g)\\, d_{ij} \\quad \\text{(optional)}

where ``r`` and ``s`` are the receiver and sender terms of an edge MLP's first Linear, ``u`` the
node coordinates, and ``p`` the coordinate update's pair term ``sum_j (u_i - u_j) phi_u(m_ij)``.
In the affine form the edge MLP ``phi(x_ij) = W_2 SiLU(W_1 x_ij + b_1) + b_2`` ends in a Linear,
which is applied once per node to ``y`` (and folded into the gate's ``W_g``). The reference form
is the edge MLP of EGNN (``Linear -> SiLU -> Linear -> SiLU``), whose second layer ``W_m, b_m``
(``message_weight``, ``message_bias``) runs on every edge, and ``W_g`` acts on ``c`` directly.
On CPU the block is memory-bound in PyTorch, which writes and rereads about twenty
``(B, R, N, H)`` tensors per layer. The native kernel (``csrc/edge_messages.cpp``) keeps each
edge in registers and recomputes it in the backward pass, so no edge-sized tensor is stored; for
the paper's width (``H = G = 32``, either form) it uses explicit SIMD vectors, an inline
polynomial ``exp`` and register-blocked products over a few edges at a time.

The kernel is compiled on first use with the system C++ compiler (``$CXX``, default ``c++``,
``-O3 -march=native -fopenmp``) into ``~/.cache/sb3_penguin`` (or ``$SB3_PENGUIN_CACHE``), keyed
by its source, the compiler and the CPU. It splits the batch over torch's intra-op threads
(``torch.set_num_threads``; ``$SB3_PENGUIN_KERNEL_THREADS`` overrides) in torch's own OpenMP
runtime. Inside the kernels, on every thread, subnormal floats are flushed to zero and read as
zero (x86 FTZ/DAZ, restored on return): weights that weight decay pulls towards zero (the RPP
ablation) otherwise make slow subnormal arithmetic, and the results differ only below the
smallest normal float. Where it cannot be built, for tensors that are not CPU float32/float64, or with
``SB3_PENGUIN_NATIVE=0``, :func:`edge_messages` runs the PyTorch reference
:func:`edge_messages_reference` instead; the two are tested against each other in float64,
values and gradients (``tests/test_edge_kernel.py``).
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import os
import platform
import subprocess
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal, NamedTuple, cast

import torch as th

Backend = Literal["auto", "native", "torch"]
BACKENDS = ("auto", "native", "torch")

SOURCE = Path(__file__).with_name("csrc") / "graph_network.cpp"
#: Every source file of the library: ``graph_network.cpp`` (the whole network,
#: :mod:`sb3_penguin.network_kernel`) includes ``edge_messages.cpp`` (the edge block) and is the one
#: compiled; both key the cache.
SOURCES = (SOURCE.with_name("edge_messages.cpp"), SOURCE)
#: (compile flags, link flags), tried in order: the first builds for this machine's vector width
#: with OpenMP, which joins torch's OpenMP runtime (both load libgomp.so.1) and its thread count.
BUILDS: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...] = (
    (("-O3", "-march=native", "-fopenmp", "-fPIC"), ("-fopenmp",)),
    (("-O3", "-march=native", "-fPIC"), ("-lpthread",)),
    (("-O3", "-fPIC"), ("-lpthread",)),
)
#: Widest ``H`` and ``G`` the kernel's stack buffers hold (``kMaxWidth`` in the source).
MAX_WIDTH = 512
#: Seconds one compiler call may take before the build counts as failed.
COMPILE_TIMEOUT_S = 300
#: Below this many edge channels a call runs on one thread (waking threads costs more).
PARALLEL_THRESHOLD = 32_768


class GateWeights(NamedTuple):
    """The per-edge gate ``w_o . SiLU(W_g a + b_g)``: ``weight`` ``(G, H)``, ``bias`` ``(G,)``, ``out`` ``(G,)``."""

    weight: th.Tensor
    bias: th.Tensor
    out: th.Tensor


class _State:
    library: ctypes.CDLL | None = None
    #: dtype -> (forward, backward) kernel entry points
    kernels: dict[th.dtype, tuple[Any, Any]] = {}
    #: dtype -> the whole-network forward, backward and tape size (:mod:`sb3_penguin.network_kernel`)
    networks: dict[th.dtype, tuple[Any, Any, Any]] = {}
    error: str | None = None
    warned = False
    backend: Backend = "auto"


@contextlib.contextmanager
def use_backend(backend: Backend) -> Iterator[None]:
    """Run every :func:`edge_messages` call that does not name a backend on ``backend``.

    ``with use_backend("torch"): ...`` runs graph networks on the PyTorch reference, e.g. to
    compare it with the native kernel.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    previous, _State.backend = _State.backend, backend
    try:
        yield
    finally:
        _State.backend = previous


def _cache_dir() -> Path:
    root = os.environ.get("SB3_PENGUIN_CACHE") or Path.home() / ".cache" / "sb3_penguin"
    return Path(root) / "kernels"


def _cpu_signature() -> str:
    """The CPU's feature flags: ``-march=native`` binaries must not be shared across CPU models."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return line
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _compile(compiler: str, output: Path) -> None:
    errors = []
    with tempfile.TemporaryDirectory(dir=output.parent) as tmp:
        obj = Path(tmp) / "graph_network.o"
        library = Path(tmp) / output.name
        for flags, link_flags in BUILDS:
            steps = (
                [compiler, *flags, "-c", str(SOURCE), "-o", str(obj)],
                [compiler, "-shared", str(obj), "-o", str(library), *link_flags],
            )
            for step in steps:
                result = subprocess.run(step, capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S)
                if result.returncode:
                    errors.append(f"$ {' '.join(step)}\n{result.stderr.strip()[-2000:]}")
                    break
            else:
                os.replace(library, output)  # atomic: parallel workers may build at once
                return
    raise RuntimeError("\n".join(errors))


def _load() -> ctypes.CDLL | None:
    if _State.library is not None or _State.error is not None:
        return _State.library
    if os.environ.get("SB3_PENGUIN_NATIVE", "1") == "0":
        _State.error = "disabled by SB3_PENGUIN_NATIVE=0"
        return None
    compiler = os.environ.get("CXX", "c++")
    try:
        version = subprocess.run([compiler, "--version"], capture_output=True, text=True, timeout=60).stdout
        key = hashlib.sha256(
            b"".join(source.read_bytes() for source in SOURCES)
            + repr((BUILDS, version, _cpu_signature())).encode()
        ).hexdigest()[:16]
        path = _cache_dir() / f"sb3_penguin-{key}.so"
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            _compile(compiler, path)
        library = ctypes.CDLL(str(path))
    except (OSError, RuntimeError, subprocess.SubprocessError) as error:
        _State.error = f"{type(error).__name__}: {error}"
        return None
    pointer, i64 = ctypes.c_void_p, ctypes.c_int64
    for dtype, suffix in ((th.float32, "f32"), (th.float64, "f64")):
        forward, backward = (
            getattr(library, f"edge_forward_{suffix}"),
            getattr(library, f"edge_backward_{suffix}"),
        )
        forward.argtypes = [pointer] * 12 + [i64] * 5 + [ctypes.c_double, ctypes.c_int]
        backward.argtypes = [pointer] * 23 + [i64] * 5 + [ctypes.c_double, ctypes.c_int]
        network_forward = getattr(library, f"network_forward_{suffix}")
        network_forward.argtypes = (
            [pointer] * 8 + [ctypes.c_double] + [pointer] * 5 + [i64] * 6 + [ctypes.c_double, ctypes.c_int]
        )
        network_backward = getattr(library, f"network_backward_{suffix}")
        network_backward.argtypes = (
            [pointer] * 8 + [ctypes.c_double] + [pointer] * 9 + [i64] * 6 + [ctypes.c_double, ctypes.c_int]
        )
        tape_size = getattr(library, f"network_tape_size_{suffix}")
        tape_size.argtypes, tape_size.restype = [pointer] + [i64] * 5, i64
        _State.kernels[dtype] = (forward, backward)
        _State.networks[dtype] = (network_forward, network_backward, tape_size)
    _State.library = library
    return library


def native_available() -> bool:
    """Whether the native kernel is built and loaded (building it on the first call)."""
    return _load() is not None


def native_error() -> str | None:
    """Why the native kernel is unavailable (None if it loaded)."""
    _load()
    return _State.error


def _ptr(tensor: th.Tensor | None) -> int | None:
    return None if tensor is None else tensor.data_ptr()


def _n_threads(work: int) -> int:
    """torch's intra-op thread count (or ``$SB3_PENGUIN_KERNEL_THREADS``), 1 for small calls."""
    if work < PARALLEL_THRESHOLD:
        return 1
    value = os.environ.get("SB3_PENGUIN_KERNEL_THREADS")
    if value is None:
        return th.get_num_threads()
    if not value.isdigit() or int(value) < 1:
        raise ValueError(f"SB3_PENGUIN_KERNEL_THREADS must be a positive integer, got {value!r}")
    return int(value)


_MaybeTensor = th.Tensor | None
#: _native_forward's tensor arguments: receivers, senders, then positions, distance_weight, edge_mask,
#: the gate's three and the second layer's two, each None when absent.
_NativeTensors = tuple[
    th.Tensor,
    th.Tensor,
    _MaybeTensor,
    _MaybeTensor,
    _MaybeTensor,
    _MaybeTensor,
    _MaybeTensor,
    _MaybeTensor,
    _MaybeTensor,
    _MaybeTensor,
]


def _native_forward(
    receivers: th.Tensor,
    senders: th.Tensor,
    positions: th.Tensor | None,
    distance_weight: th.Tensor | None,
    edge_mask: th.Tensor | None,
    gate_weight: th.Tensor | None,
    gate_bias: th.Tensor | None,
    gate_out: th.Tensor | None,
    message_weight: th.Tensor | None,
    message_bias: th.Tensor | None,
    distance_bound: float,
) -> tuple[th.Tensor, th.Tensor | None, th.Tensor | None, th.Tensor | None]:
    """Run the forward kernel: ``(summed, pair, gate_weight transposed, message_weight transposed)``."""
    batch, n_receivers, hidden = receivers.shape
    gate_weight_t = None if gate_weight is None else gate_weight.t().contiguous()
    message_weight_t = None if message_weight is None else message_weight.t().contiguous()
    summed = receivers.new_empty(batch, n_receivers, hidden)
    pair = None if gate_weight is None else receivers.new_empty(batch, n_receivers, 2)
    inputs = (receivers, senders, positions, distance_weight, edge_mask, gate_weight_t, gate_bias, gate_out)
    _State.kernels[receivers.dtype][0](
        *map(_ptr, inputs),
        _ptr(message_weight_t),
        _ptr(message_bias),
        _ptr(summed),
        _ptr(pair),
        *_sizes(receivers, senders, gate_weight, distance_bound),
    )
    return summed, pair, gate_weight_t, message_weight_t


def _sizes(
    receivers: th.Tensor, senders: th.Tensor, gate_weight: th.Tensor | None, distance_bound: float
) -> tuple[int | float, ...]:
    """The kernels' trailing arguments: ``B, R, N, H, G``, the distance bound (0: none) and the thread count."""
    batch, n_receivers, hidden = receivers.shape
    n_senders = senders.shape[1]
    gate_width = 0 if gate_weight is None else gate_weight.shape[0]
    return (
        batch,
        n_receivers,
        n_senders,
        hidden,
        gate_width,
        distance_bound,
        _n_threads(batch * n_receivers * n_senders * hidden),
    )


class _NativeEdgeMessages(th.autograd.Function):
    @staticmethod
    def forward(
        ctx: Any,
        receivers: th.Tensor,
        senders: th.Tensor,
        positions: th.Tensor | None,
        distance_weight: th.Tensor | None,
        edge_mask: th.Tensor | None,
        gate_weight: th.Tensor | None,
        gate_bias: th.Tensor | None,
        gate_out: th.Tensor | None,
        message_weight: th.Tensor | None,
        message_bias: th.Tensor | None,
        distance_bound: float,
    ) -> th.Tensor | tuple[th.Tensor, th.Tensor]:
        summed, pair, gate_weight_t, message_weight_t = _native_forward(
            receivers,
            senders,
            positions,
            distance_weight,
            edge_mask,
            gate_weight,
            gate_bias,
            gate_out,
            message_weight,
            message_bias,
            distance_bound,
        )
        ctx.distance_bound = distance_bound
        ctx.save_for_backward(
            receivers,
            senders,
            positions,
            distance_weight,
            edge_mask,
            gate_weight,
            gate_weight_t,
            gate_bias,
            gate_out,
            message_weight,
            message_weight_t,
            message_bias,
        )
        if pair is None:
            return summed
        return summed, pair

    @staticmethod
    @th.autograd.function.once_differentiable
    def backward(
        ctx: Any, grad_summed: th.Tensor, grad_pair: th.Tensor | None = None
    ) -> tuple[th.Tensor | None, ...]:
        saved = ctx.saved_tensors
        receivers, senders, positions, distance_weight, _, gate_weight, _, gate_bias, gate_out = saved[:9]
        message_weight, _, message_bias = saved[9:]
        gated, second = gate_weight is not None, message_weight is not None
        # Named, so that the contiguous copies outlive the kernel call that reads them.
        grad_summed = grad_summed.contiguous()
        grad_pair = None if grad_pair is None else grad_pair.contiguous()
        grads = {
            "receivers": th.empty_like(receivers),
            "senders": th.empty_like(senders),
            "positions": th.empty_like(positions)
            if positions is not None and ctx.needs_input_grad[2]
            else None,
            "distance_weight": th.empty_like(distance_weight) if distance_weight is not None else None,
            "gate_weight": th.empty_like(gate_weight) if gated else None,
            "gate_bias": th.empty_like(gate_bias) if gated else None,
            "gate_out": th.empty_like(gate_out) if gated else None,
            "message_weight": th.empty_like(message_weight) if second else None,
            "message_bias": th.empty_like(message_bias) if second else None,
        }
        _State.kernels[receivers.dtype][1](
            *map(_ptr, saved),
            _ptr(grad_summed),
            _ptr(grad_pair),
            *map(_ptr, grads.values()),
            *_sizes(receivers, senders, gate_weight, ctx.distance_bound),
        )
        return (
            grads["receivers"],
            grads["senders"],
            grads["positions"],
            grads["distance_weight"],
            None,
            grads["gate_weight"],
            grads["gate_bias"],
            grads["gate_out"],
            grads["message_weight"],
            grads["message_bias"],
            None,
        )


def distance_feature(squared: th.Tensor, bound: float | None) -> th.Tensor:
    """The edge MLPs' distance input: ``|d|^2``, or ``c^2 tanh(|d|^2 / c^2)`` with a bound ``c``.

    The bounded feature equals ``|d|^2`` to first order near 0 and stays below ``c^2``, so that
    the invariant messages cannot grow with the observed distances; it is a function of the
    distance alone, so every rotation and reflection leaves it unchanged.

    :param squared: squared distances ``|d|^2``.
    :param bound: ``c > 0``, or None for no bound.
    """
    if bound is None:
        return squared
    bound2 = float(bound) ** 2
    return bound2 * th.tanh(squared / bound2)


def _not_self(n_receivers: int, n_senders: int, like: th.Tensor) -> th.Tensor:
    return 1.0 - th.eye(n_receivers, n_senders, dtype=like.dtype, device=like.device)


def _second_layer(hidden: th.Tensor, weight: th.Tensor, bias: th.Tensor | None) -> th.Tensor:
    return th.nn.functional.silu(th.nn.functional.linear(hidden, weight, bias))


def edge_messages_reference(
    receivers: th.Tensor,
    senders: th.Tensor,
    positions: th.Tensor | None = None,
    distance_weight: th.Tensor | None = None,
    edge_mask: th.Tensor | None = None,
    gate: GateWeights | None = None,
    *,
    message_weight: th.Tensor | None = None,
    message_bias: th.Tensor | None = None,
    distance_bound: float | None = None,
) -> tuple[th.Tensor, th.Tensor | None]:
    """The PyTorch implementation of :func:`edge_messages` (same arguments and results)."""
    _check_second_layer(message_weight, message_bias)
    n_receivers = receivers.shape[1]
    pre = receivers.unsqueeze(2) + senders.unsqueeze(1)
    if positions is not None:
        assert distance_weight is not None  # they come together (_check_shapes)
        diff = positions[:, :n_receivers].unsqueeze(2) - positions.unsqueeze(1)
        pre = th.addcmul(
            pre, distance_feature((diff * diff).sum(-1, keepdim=True), distance_bound), distance_weight
        )
    hidden = th.nn.functional.silu(pre)
    if message_weight is not None:  # the reference form: c_ij = SiLU(W_m a_ij + b_m)
        hidden = _second_layer(hidden, message_weight, message_bias)
    if edge_mask is None:
        # Sum over every j, then take the self-edge (where d_ii = 0) out per node: an edge-sized
        # mask would cost as much as the sum itself.
        self_edge = th.nn.functional.silu(receivers + senders[:, :n_receivers])
        if message_weight is not None:
            self_edge = _second_layer(self_edge, message_weight, message_bias)
        summed = hidden.sum(2) - self_edge
        weights = _not_self(n_receivers, senders.shape[1], receivers)
    else:
        summed = (hidden * edge_mask.unsqueeze(-1)).sum(2)
        weights = edge_mask
    if gate is None:
        return summed, None
    inner = th.nn.functional.silu(th.nn.functional.linear(hidden, gate.weight, gate.bias))
    gates = th.nn.functional.linear(inner, gate.out.unsqueeze(0)) * weights.unsqueeze(-1)
    return summed, (diff * gates).sum(2)


def edge_messages(
    receivers: th.Tensor,
    senders: th.Tensor,
    positions: th.Tensor | None = None,
    distance_weight: th.Tensor | None = None,
    edge_mask: th.Tensor | None = None,
    gate: GateWeights | None = None,
    backend: Backend | None = None,
    *,
    message_weight: th.Tensor | None = None,
    message_bias: th.Tensor | None = None,
    distance_bound: float | None = None,
) -> tuple[th.Tensor, th.Tensor | None]:
    """Summed edge messages ``y`` and (optionally) the gated pair sum ``p``; see the module docstring.

    :param receivers: ``(B, R, H)`` receiver terms ``r_i`` (include the first Linear's bias here).
    :param senders: ``(B, N, H)`` sender terms ``s_j``; receivers are the first ``R`` nodes.
    :param positions: ``(B, N, 2)`` node coordinates ``u``, or None for no distance input.
    :param distance_weight: ``(H,)`` weight ``w_e`` of ``|u_i - u_j|^2`` (needed with ``positions``).
    :param edge_mask: ``(B, R, N)`` edge mask ``w_ij``, 1 where sender j sends to receiver i, or
        None for a complete graph without self-edges (``w_ij = [i != j]``).
    :param gate: the gate MLP's weights, or None for no pair sum (a gate needs ``positions``). Its
        ``weight`` acts on the message ``c_ij``: ``a_ij`` in the affine form, the second layer's
        output in the reference form.
    :param backend: ``"native"``, ``"torch"``, or ``"auto"`` (native where it applies); None
        uses the one set by :func:`use_backend` (``"auto"`` by default).
    :param message_weight: ``(H, H)`` weight ``W_m`` of the per-edge second layer
        ``c_ij = SiLU(W_m a_ij + b_m)`` (``nn.Linear`` layout), or None for the affine form
        ``c_ij = a_ij``.
    :param message_bias: ``(H,)`` its bias ``b_m``; given exactly when ``message_weight`` is.
    :param distance_bound: the bound ``c`` of the edge feature, ``e_ij = c^2 tanh(|d_ij|^2 / c^2)``
        (:func:`distance_feature`); None: ``e_ij = |d_ij|^2``.
    :return: ``y`` ``(B, R, H)`` and ``p`` ``(B, R, 2)`` (None without a gate).
    """
    backend = _State.backend if backend is None else backend
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    _check_shapes(
        receivers, senders, positions, distance_weight, edge_mask, gate, message_weight, message_bias
    )
    tensors = [receivers, senders, positions, distance_weight, edge_mask, *(gate or (None,) * 3)]
    tensors += [message_weight, message_bias]
    fits = receivers.device.type == "cpu" and receivers.dtype in (th.float32, th.float64)
    fits = fits and receivers.shape[-1] <= MAX_WIDTH and (gate is None or gate.weight.shape[0] <= MAX_WIDTH)
    fits = fits and all(
        t is None or (t.dtype == receivers.dtype and t.device == receivers.device) for t in tensors
    )
    use_native = backend == "native" or (backend == "auto" and fits and native_available())
    if not use_native:
        if backend == "auto" and fits:
            _warn_unavailable()
        return edge_messages_reference(
            receivers,
            senders,
            positions,
            distance_weight,
            edge_mask,
            gate,
            message_weight=message_weight,
            message_bias=message_bias,
            distance_bound=distance_bound,
        )
    if not fits:
        raise ValueError(
            f"the native edge kernel needs CPU float32/float64 tensors of one dtype and widths "
            f"up to {MAX_WIDTH}, got {receivers.dtype} on {receivers.device} with width "
            f"{receivers.shape[-1]}; use backend='torch'"
        )
    if not native_available():
        raise RuntimeError(f"the native edge kernel is unavailable: {_State.error}")
    # ten items in _native_forward's order, receivers and senders first (never None)
    args = cast(_NativeTensors, tuple(None if t is None else t.contiguous() for t in tensors))
    bound = 0.0 if distance_bound is None else float(distance_bound)
    if not (th.is_grad_enabled() and any(t is not None and t.requires_grad for t in args)):
        summed, pair, _, _ = _native_forward(*args, bound)  # inference: no autograd node to build
        return summed, pair
    if gate is None:
        return _NativeEdgeMessages.apply(*args, bound), None
    summed, pair = _NativeEdgeMessages.apply(*args, bound)
    return summed, pair


def _warn_unavailable() -> None:
    if _State.warned or _State.error is None or "SB3_PENGUIN_NATIVE=0" in _State.error:
        return
    _State.warned = True
    warnings.warn(
        "sb3_penguin could not build its native edge kernel, so graph layers run the slower PyTorch "
        f"version (set SB3_PENGUIN_NATIVE=0 to choose that silently):\n{_State.error}",
        stacklevel=3,
    )


def _check_shapes(
    receivers: th.Tensor,
    senders: th.Tensor,
    positions: th.Tensor | None,
    distance_weight: th.Tensor | None,
    edge_mask: th.Tensor | None,
    gate: GateWeights | None,
    message_weight: th.Tensor | None = None,
    message_bias: th.Tensor | None = None,
) -> None:
    """Raise a ValueError naming the tensor whose shape does not fit (the kernel reads raw memory)."""
    _check_second_layer(message_weight, message_bias)
    if receivers.dim() != 3 or senders.dim() != 3:
        raise ValueError(
            f"receivers and senders must be (batch, nodes, width), got {tuple(receivers.shape)} "
            f"and {tuple(senders.shape)}"
        )
    (batch, n_receivers, width), n_senders = receivers.shape, senders.shape[1]
    if senders.shape[0] != batch or senders.shape[2] != width or n_receivers > n_senders:
        raise ValueError(
            f"senders has shape {tuple(senders.shape)}, expected ({batch}, N >= {n_receivers}, {width})"
        )
    if (positions is None) != (distance_weight is None):
        raise ValueError("positions and distance_weight must be given together")
    if gate is not None and positions is None:
        raise ValueError("a gate needs positions: it weights the pair sum of u_i - u_j")
    expected = {
        "positions": (positions, (batch, n_senders, 2)),
        "distance_weight": (distance_weight, (width,)),
        "edge_mask": (edge_mask, (batch, n_receivers, n_senders)),
        "message_weight": (message_weight, (width, width)),
        "message_bias": (message_bias, (width,)),
    }
    if gate is not None:
        gate_width = gate.weight.shape[0]
        expected["gate.weight"] = (gate.weight, (gate_width, width))
        expected["gate.bias"] = (gate.bias, (gate_width,))
        expected["gate.out"] = (gate.out, (gate_width,))
    for name, (tensor, shape) in expected.items():
        if tensor is not None and tuple(tensor.shape) != shape:
            raise ValueError(f"{name} has shape {tuple(tensor.shape)}, expected {shape}")


def _check_second_layer(message_weight: th.Tensor | None, message_bias: th.Tensor | None) -> None:
    """The reference form needs both of the second layer's tensors, the affine form neither."""
    if (message_weight is None) != (message_bias is None):
        raise ValueError("message_weight and message_bias must be given together (or neither)")
