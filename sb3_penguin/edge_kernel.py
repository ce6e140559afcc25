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

The native library (``csrc/ops.cpp``) registers the kernels as PyTorch operators with
``torch.library``: ``torch.ops.sb3_penguin.edge_forward`` and ``edge_backward`` (this block) and
``network_forward`` and ``network_backward`` (the whole network, :mod:`sb3_penguin.network_kernel`).
Each module registers its operators' fake implementations (their output shapes, for
``torch.compile`` and other tracing) and the forward's autograd formula; a second derivative
raises, as the backward operators have none. So a compiled network holds the kernels inside its
graph, without a graph break. The library is built on first use by
:mod:`torch.utils.cpp_extension` (with the ``ninja`` package) and the system C++ compiler
(``$CXX``, default ``c++``, ``-O3 -march=native -fopenmp``; ``$SB3_PENGUIN_ISA=avx2`` builds the
AVX2 path on an AVX-512 machine, :data:`ISA_CAPS`) in a fresh directory, and moved whole
into ``~/.cache/sb3_penguin/kernels`` (or ``$SB3_PENGUIN_CACHE``), keyed by the sources, the
compiler, the CPU and the torch version, so that parallel workers never load a half-built
library. The kernels split the batch over torch's intra-op threads (``torch.set_num_threads``;
``$SB3_PENGUIN_KERNEL_THREADS`` overrides; a compiled graph keeps the count it was traced with)
in torch's own OpenMP runtime. Inside the kernels, on every thread, subnormal floats are flushed
to zero and read as zero (x86 FTZ/DAZ, restored on return): weights that weight decay pulls
towards zero (the RPP ablation) otherwise make slow subnormal arithmetic, and the results differ
only below the smallest normal float. Where it cannot be built, for tensors that are not CPU float32/float64, or with
``SB3_PENGUIN_NATIVE=0``, :func:`edge_messages` runs the PyTorch reference
:func:`edge_messages_reference` instead; the two are tested against each other in float64,
values and gradients, and the operators with :func:`torch.library.opcheck`
(``tests/test_edge_kernel.py``).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import platform
import subprocess
import tempfile
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Literal, NamedTuple

import torch as th

Kernel = Literal["auto", "native", "torch"]
KERNELS = ("auto", "native", "torch")

#: The file compiled: ``ops.cpp`` (the operators) includes ``graph_network.cpp`` (the whole
#: network, :mod:`sb3_penguin.network_kernel`), which includes ``edge_messages.cpp`` (the edge block).
SOURCE = Path(__file__).with_name("csrc") / "ops.cpp"
#: Every source file of the library; all of them key the cache.
SOURCES = (SOURCE.with_name("edge_messages.cpp"), SOURCE.with_name("graph_network.cpp"), SOURCE)
#: (compile flags, link flags), tried in order: the first builds for this machine's vector width
#: with OpenMP, which joins torch's OpenMP runtime (both load libgomp.so.1) and its thread count.
BUILDS: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...] = (
    (("-O3", "-march=native", "-fopenmp"), ("-fopenmp",)),
    (("-O3", "-march=native"), ("-lpthread",)),
    (("-O3",), ("-lpthread",)),
)
#: ``$SB3_PENGUIN_ISA``: the widest instruction set the kernels are built for. ``native`` (the
#: default) is this machine's; ``avx2`` leaves AVX-512 out (``-mno-avx512f``), so that an AVX-512
#: machine builds, runs and tests the AVX2 + FMA path that a CPU without AVX-512 would take.
ISA_CAPS: dict[str, tuple[str, ...]] = {"native": (), "avx2": ("-mno-avx512f",)}
#: Widest ``H`` and ``G`` the kernel's stack buffers hold (``kMaxWidth`` in the source).
MAX_WIDTH = 512
#: Below this many edge channels a call runs on one thread (waking threads costs more).
PARALLEL_THRESHOLD = 32_768


class GateWeights(NamedTuple):
    """The per-edge gate ``w_o . SiLU(W_g a + b_g)``: ``weight`` ``(G, H)``, ``bias`` ``(G,)``, ``out`` ``(G,)``."""

    weight: th.Tensor
    bias: th.Tensor
    out: th.Tensor


class _State:
    loaded = False
    error: str | None = None
    warned = False
    kernel: Kernel = "auto"
    #: What runs once the library is loaded (:func:`on_load`).
    load_hooks: list[Callable[[], None]] = []
    #: The loaded library's file (its name is the build's key).
    library: Path | None = None


def on_load(hook: Callable[[], None]) -> None:
    """Run ``hook`` once the native library is loaded (at once if it is): a module that uses
    operators of the library registers their Python parts so, without this module importing it."""
    if _State.loaded:
        hook()
    else:
        _State.load_hooks.append(hook)


@contextlib.contextmanager
def use_kernel(kernel: Kernel) -> Iterator[None]:
    """Run every :func:`edge_messages` call that does not name a kernel on ``kernel``.

    ``with use_kernel("torch"): ...`` runs graph networks on the PyTorch reference, e.g. to
    compare it with the native kernel.
    """
    if kernel not in KERNELS:
        raise ValueError(f"kernel must be one of {KERNELS}, got {kernel!r}")
    previous, _State.kernel = _State.kernel, kernel
    try:
        yield
    finally:
        _State.kernel = previous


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


@contextlib.contextmanager
def _ninja_on_path() -> Iterator[None]:
    """cpp_extension runs ``ninja`` from ``$PATH``, which lacks a virtual environment's ``bin``
    unless it is activated: put the ``ninja`` package's there for the build."""
    try:
        import ninja
    except ImportError:  # cpp_extension says that ninja is missing
        yield
        return
    previous = os.environ.get("PATH", "")
    os.environ["PATH"] = os.pathsep.join([ninja.BIN_DIR, previous])
    try:
        yield
    finally:
        os.environ["PATH"] = previous


def _builds() -> tuple[tuple[tuple[str, ...], tuple[str, ...]], ...]:
    """:data:`BUILDS` with ``$SB3_PENGUIN_ISA``'s flags added to those that build for this machine."""
    cap = os.environ.get("SB3_PENGUIN_ISA", "native")
    if cap not in ISA_CAPS:
        raise ValueError(f"SB3_PENGUIN_ISA must be one of {sorted(ISA_CAPS)}, got {cap!r}")
    extra = ISA_CAPS[cap]
    return tuple(
        (flags + extra if "-march=native" in flags else flags, link_flags) for flags, link_flags in BUILDS
    )


def _build(output: Path, builds: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...]) -> None:
    """Build and load the library, trying ``builds`` (:func:`_builds`) in order, and move it to ``output``.

    Each try builds in a directory of its own, and the library is moved into place whole, so
    parallel workers never read a half-built one (a cpp_extension build directory is locked by a
    file that a killed build leaves behind, which makes every later build wait forever).
    """
    from torch.utils import cpp_extension

    errors = []
    output.parent.mkdir(parents=True, exist_ok=True)
    # cpp_extension's warnings (about the compiler, say) belong with the build's error, if any.
    with (
        _ninja_on_path(),
        tempfile.TemporaryDirectory(dir=output.parent) as tmp,
        warnings.catch_warnings(record=True) as caught,
    ):
        warnings.simplefilter("always")
        for index, (flags, link_flags) in enumerate(builds):
            directory = Path(tmp) / str(index)
            directory.mkdir()
            try:
                library = cpp_extension.load(
                    name="sb3_penguin_ops",
                    sources=[str(SOURCE)],
                    extra_cflags=list(flags),
                    extra_ldflags=list(link_flags),
                    build_directory=str(directory),
                    is_python_module=False,
                )
            except (OSError, RuntimeError, subprocess.SubprocessError) as error:
                errors.append(f"with {' '.join(flags)}: {str(error).strip()[-2000:]}")
                continue
            os.replace(library, output)  # atomic: parallel workers may build at once
            return
    errors += [f"{warning.category.__name__}: {warning.message}" for warning in caught]
    raise RuntimeError("\n".join(errors))


def _load() -> bool:
    if _State.loaded or _State.error is not None:
        return _State.loaded
    if os.environ.get("SB3_PENGUIN_NATIVE", "1") == "0":
        _State.error = "disabled by SB3_PENGUIN_NATIVE=0"
        return False
    compiler = os.environ.get("CXX", "c++")
    builds = _builds()  # a bad $SB3_PENGUIN_ISA raises here: it is the user's error, not the build's
    try:
        version = subprocess.run([compiler, "--version"], capture_output=True, text=True, timeout=60).stdout
        key = hashlib.sha256(
            b"".join(source.read_bytes() for source in SOURCES)
            + repr((builds, version, _cpu_signature(), th.__version__, th.version.git_version)).encode()
        ).hexdigest()[:16]
        path = _cache_dir() / f"sb3_penguin-{key}.so"
        _State.library = path
        if path.exists():
            th.ops.load_library(str(path))
        else:
            _build(path, builds)
    except (OSError, RuntimeError, subprocess.SubprocessError) as error:
        _State.error = f"{type(error).__name__}: {error}"
        return False
    _register()
    _State.loaded = True
    for hook in _State.load_hooks:
        hook()
    return True


# Tracing (torch.compile) takes the answer as a constant instead of tracing the build.
@th.compiler.assume_constant_result
def native_available() -> bool:
    """Whether the native kernel is built and loaded (building it on the first call)."""
    return _load()


def native_isa() -> str | None:
    """The instruction set the native kernels were compiled for (``"avx512f"``, ``"avx2+fma"``,
    ``"neon"`` or ``"generic"``), None where they are unavailable."""
    return str(th.ops.sb3_penguin.isa()) if _load() else None


def native_library() -> Path | None:
    """The loaded native library's file, None where it is unavailable: its name keys what is
    cached for this build (:mod:`sb3_penguin.path_choice`)."""
    return _State.library if _load() else None


def native_error() -> str | None:
    """Why the native kernel is unavailable (None if it loaded)."""
    _load()
    return _State.error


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


# --- the operators' fake implementations and autograd formula --------------------------------
# The operators' arguments: receivers, senders, then positions, distance_weight, edge_mask, the
# gate's three and the second layer's two (each None when absent), distance_bound and threads.


def _edge_forward_fake(receivers: th.Tensor, senders: th.Tensor, *args: Any) -> tuple[th.Tensor, th.Tensor]:
    """``edge_forward``'s outputs: ``summed`` ``(B, R, H)`` and ``pair`` ``(B, R, 2)``, ``(B, R, 0)`` without a gate."""
    batch, n_receivers, hidden = receivers.shape
    gated = args[3] is not None
    return receivers.new_empty(batch, n_receivers, hidden), receivers.new_empty(batch, n_receivers, 2 * gated)


def _edge_gradients_present(tensors: tuple[th.Tensor | None, ...], positions_grad: bool) -> list[bool]:
    """Which of ``edge_backward``'s nine gradients are real (the others are empty tensors)."""
    _, _, positions, distance_weight, _, *parameters = tensors
    return [True, True, positions is not None and positions_grad, distance_weight is not None] + [
        p is not None for p in parameters
    ]


def _edge_backward_fake(
    grad_summed: th.Tensor, grad_pair: th.Tensor | None, *args: Any
) -> tuple[th.Tensor, ...]:
    """``edge_backward``'s outputs: each gradient shaped as its input, an empty tensor where absent."""
    tensors, positions_grad = args[:10], args[11]
    receivers, senders, positions, distance_weight, _, *parameters = tensors
    present = _edge_gradients_present(tensors, positions_grad)
    inputs = [receivers, senders, positions, distance_weight, *parameters]
    return tuple(
        t.new_empty(t.shape) if is_present else receivers.new_empty(0)
        for t, is_present in zip(inputs, present, strict=True)
    )


def _edge_setup_context(ctx: Any, inputs: tuple[Any, ...], output: Any) -> None:
    *tensors, distance_bound, threads = inputs
    ctx.save_for_backward(*tensors)
    ctx.distance_bound, ctx.threads = distance_bound, threads


def _edge_backward(
    ctx: Any, grad_summed: th.Tensor, grad_pair: th.Tensor | None
) -> tuple[th.Tensor | None, ...]:
    tensors = ctx.saved_tensors
    gated = tensors[5] is not None
    positions_grad = bool(ctx.needs_input_grad[2])
    grads = th.ops.sb3_penguin.edge_backward(
        grad_summed,
        grad_pair if gated else None,
        *tensors,
        ctx.distance_bound,
        positions_grad,
        ctx.threads,
    )
    present = _edge_gradients_present(tensors, positions_grad)
    receivers, senders, positions, distance_weight, *parameters = (
        grad if is_present else None for grad, is_present in zip(grads, present, strict=True)
    )
    # edge_mask, distance_bound and threads have no gradient
    return receivers, senders, positions, distance_weight, None, *parameters, None, None


def _differentiable_once(ctx: Any, *grads: Any) -> Any:
    """The backward operators' autograd formula: a second derivative raises. Without one, autograd
    would silently take the backward operators' outputs as constants."""
    raise RuntimeError("the native kernels are differentiable once: their backward has no derivative")


def _register() -> None:
    """The fake implementations and the autograd formulas of the edge operators (once, after loading)."""
    th.library.register_fake("sb3_penguin::edge_forward", _edge_forward_fake)
    th.library.register_fake("sb3_penguin::edge_backward", _edge_backward_fake)
    th.library.register_autograd(
        "sb3_penguin::edge_forward", _edge_backward, setup_context=_edge_setup_context
    )
    th.library.register_autograd("sb3_penguin::edge_backward", _differentiable_once)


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
    kernel: Kernel | None = None,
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
    :param kernel: ``"native"``, ``"torch"``, or ``"auto"`` (native where it applies); None
        uses the one set by :func:`use_kernel` (``"auto"`` by default).
    :param message_weight: ``(H, H)`` weight ``W_m`` of the per-edge second layer
        ``c_ij = SiLU(W_m a_ij + b_m)`` (``nn.Linear`` layout), or None for the affine form
        ``c_ij = a_ij``.
    :param message_bias: ``(H,)`` its bias ``b_m``; given exactly when ``message_weight`` is.
    :param distance_bound: the bound ``c`` of the edge feature, ``e_ij = c^2 tanh(|d_ij|^2 / c^2)``
        (:func:`distance_feature`); None: ``e_ij = |d_ij|^2``.
    :return: ``y`` ``(B, R, H)`` and ``p`` ``(B, R, 2)`` (None without a gate).
    """
    kernel = _State.kernel if kernel is None else kernel
    if kernel not in KERNELS:
        raise ValueError(f"kernel must be one of {KERNELS}, got {kernel!r}")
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
    use_native = kernel == "native" or (kernel == "auto" and fits and native_available())
    if not use_native:
        if kernel == "auto" and fits:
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
            f"{receivers.shape[-1]}; use kernel='torch'"
        )
    if not native_available():
        raise RuntimeError(f"the native edge kernel is unavailable: {_State.error}")
    batch, n_receivers, hidden = receivers.shape
    threads = _n_threads(batch * n_receivers * senders.shape[1] * hidden)
    bound = 0.0 if distance_bound is None else float(distance_bound)
    summed, pair = th.ops.sb3_penguin.edge_forward(*tensors, bound, threads)
    return summed, None if gate is None else pair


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
    """Raise a ValueError naming the tensor whose shape does not fit."""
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
