"""A whole :class:`~sb3_penguin.networks.GraphNetwork` in one native call: forward and backward.

A network on CPU float32/float64 runs its embedding and every layer in one call of the native
library (``csrc/graph_network.cpp``, built with the edge kernel of :mod:`sb3_penguin.edge_kernel`),
and with gradients on its backward in one more. A PPO minibatch in PyTorch is a few thousand
node-sized ops, and a rollout step of 24 small graphs a few hundred ops of a few microseconds
each; natively each is one call, which splits the batch over torch's intra-op threads. The
symmetry score alpha is still computed by the network in PyTorch (the estimator, a callable or a
constant) and passed in, and its gradient is passed back, so the estimator trains through autograd.

The forward keeps what the backward needs (each layer's inputs, node terms, messages and
pre-activations: a few hundred values per node) in one tensor, the *tape*; no edge-sized tensor
is stored, as in the edge kernel. Gradients reach the parameters and alpha, not the inputs: where
positions, vectors or features require a gradient (an equivariance test that differentiates
through the network, say), the network runs its PyTorch layers instead. So it does without the
native library, under ``use_backend("torch")``, and for other devices and dtypes.

The native code reads the parameters in place, so it always sees their current values. Which
parameters a call passes is worked out once per network and branch set; ``load_state_dict``
and ``Module.to`` clear that (:func:`clear_cache`), as must anything else that replaces a
layer's modules or parameter objects. ``tests/test_network_kernel.py`` holds the two paths equal
in float64, values and every gradient.
"""

from __future__ import annotations

import contextlib
import ctypes
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, Any, NamedTuple, cast

import torch as th

from sb3_penguin import edge_kernel
from sb3_penguin.edge_kernel import MAX_WIDTH

if TYPE_CHECKING:
    from sb3_penguin.layers import PartiallyEquivariantLayer
    from sb3_penguin.networks import GraphNetwork


def _layers(network: GraphNetwork) -> Sequence[PartiallyEquivariantLayer]:
    """``network.layers``, typed: a ModuleList's items read as plain Modules to the type checker."""
    return cast("Sequence[PartiallyEquivariantLayer]", network.layers)


#: Parameter slots of one layer, in the order of ``enum Slot`` in ``csrc/graph_network.cpp``:
#: (attribute path from the layer, parameter name).
SLOTS: tuple[tuple[str, str], ...] = (
    ("phi_m.first.linear", "weight"),
    ("phi_m.first.linear", "bias"),
    ("phi_m.<second>", "weight"),
    ("phi_m.<second>", "bias"),
    ("phi_u_in", "weight"),
    ("phi_u_in", "bias"),
    ("phi_u_out", "weight"),
    ("phi_n.first.linear", "weight"),
    ("phi_n.first.linear", "bias"),
    ("phi_n.<second>", "weight"),
    ("phi_n.<second>", "bias"),
    ("phi_h_in.0", "weight"),
    ("phi_h_in.0", "bias"),
    ("phi_h_node", "weight"),
    ("phi_h_node", "bias"),
    ("phi_e.0", "weight"),
    ("phi_e.0", "bias"),
    ("phi_e.2", "weight"),
    ("phi_e.2", "bias"),
    ("phi_v.0", "weight"),
    ("phi_v.0", "bias"),
    ("phi_v.2", "weight"),
    ("phi_v.2", "bias"),
    ("phi_h_coord", "weight"),
    ("phi_h_coord", "bias"),
)


#: The parts of a layer, by the first name of a slot's path.
_MESSAGE, _GATE, _SCALE, _VECTOR = {"phi_m"}, {"phi_u_in", "phi_u_out"}, {"phi_e"}, {"phi_v"}
_NON_EQUIVARIANT, _COORDINATE = {"phi_n"}, {"phi_h_coord"}


def _slot_shape(slot: str, hidden: int, width: int, n_vectors: int) -> tuple[int, ...]:
    """The shape a slot's parameter must have (``width``: phi_n's per-node input, ``[h, u, v]``)."""
    path, name = slot.rsplit(".", 1)
    rows = {"phi_e.2": 1, "phi_v.2": n_vectors, "phi_h_coord": 2, "phi_u_out": 1}.get(path, hidden)
    if name == "bias":
        return (rows,)
    columns = {
        "phi_m.first.linear": 2 * hidden + 1,
        "phi_n.first.linear": 2 * width,
        "phi_h_in.0": 2 * hidden,
    }
    return (rows, columns.get(path, hidden))


def _container(module: Any, name: str) -> dict[str, Any]:
    """The dict that holds ``module.name``: its parameters, its submodules or its plain attributes."""
    for container in (module._parameters, module._modules):
        if name in container:
            return container
    return module.__dict__


class _Plan:
    """Which parameters a call passes, and the layers' flags; the pointers are read per call.

    It also records every attribute it walked to reach them (which object each name held), so
    that :meth:`current` can tell when a module or parameter has been replaced since.
    """

    def __init__(
        self, network: GraphNetwork, branches: list[tuple[bool, bool]], n_receivers: list[int]
    ) -> None:
        self.params: list[th.nn.Parameter | None] = []
        self._links: list[tuple[dict[str, Any], str, Any]] = []
        self.usable = True
        flags: list[int] = []
        for layer, (use_eq, use_neq), receivers in zip(_layers(network), branches, n_receivers, strict=True):
            self.params += self._layer_parameters(layer, use_eq, use_neq)
            flags += [
                use_eq,
                use_neq,
                layer.compute_coordinates,
                layer.coordinate_update == "egnn",
                layer.edge_mlp == "affine",
                receivers,
            ]
        self.params += [self._walk(network, "embedding", "weight"), self._walk(network, "embedding", "bias")]
        self.flags = (ctypes.c_int64 * len(flags))(*flags)
        self.pointer_table = ctypes.c_void_p * (len(self.params) - 2)
        present = [p for p in self.params if p is not None]
        # Every parameter is read in place: each must be a contiguous CPU tensor of one dtype.
        self.usable = self.usable and all(
            p.is_contiguous() and p.dtype == present[0].dtype and p.device.type == "cpu" for p in present
        )

    def _walk(self, module: Any, path: str, name: str) -> Any:
        """``module.<path>.<name>``, recording each step; None where a step is missing."""
        for step in [*path.split("."), name]:
            if not isinstance(module, th.nn.Module):
                return None
            if step == "<second>":  # an edge MLP's second Linear: ``out`` or ``second`` by its form
                self._links.append((module.__dict__, "edge_mlp", module.edge_mlp))
                step = "out" if module.edge_mlp == "reference" else "second"
            container = _container(module, step)
            module = container.get(step)
            self._links.append((container, step, module))
        return module

    def _layer_parameters(
        self, layer: PartiallyEquivariantLayer, use_eq: bool, use_neq: bool
    ) -> list[th.nn.Parameter | None]:
        """The layer's parameters by slot (:data:`SLOTS`), None for the parts the call does not run;
        clears :attr:`usable` where a part the call needs is missing or misshapen."""
        for name in ("compute_coordinates", "coordinate_update", "hidden_dim", "n_vectors", "edge_mlp"):
            self._links.append((layer.__dict__, name, layer.__dict__.get(name)))
        coords = layer.compute_coordinates
        needed = {"phi_h_in", "phi_h_node"}
        if use_eq:
            needed |= _MESSAGE | (_GATE if coords else set())
            needed |= _SCALE if coords and layer.coordinate_update == "e2gn2" else set()
        if use_neq:
            needed |= _NON_EQUIVARIANT | (_COORDINATE if coords else set())
        optional = _VECTOR if use_eq and coords and layer.n_vectors else set()
        width = layer.hidden_dim + 2 + 2 * layer.n_vectors
        params: list[th.nn.Parameter | None] = []
        for path, name in SLOTS:
            part = path.split(".")[0]
            param = self._walk(layer, path, name) if part in needed | optional else None
            if param is None and part in needed:
                self.usable = False
            if param is not None:
                shape = _slot_shape(f"{path}.{name}", layer.hidden_dim, width, layer.n_vectors)
                self.usable = self.usable and isinstance(param, th.Tensor) and tuple(param.shape) == shape
            params.append(param)
        if optional and any(p is None for p, (path, _) in zip(params, SLOTS) if path.startswith("phi_v")):
            self.usable = False  # phi_v whole or not at all
        return params

    def current(self) -> bool:
        """Whether every module, parameter and flag the plan was built from is still in place."""
        return all(
            container.get(name) is value
            or (isinstance(value, str | bool | int) and container.get(name) == value)
            for container, name, value in self._links
        )


def clear_cache(network: GraphNetwork) -> None:
    """Forget which parameters ``network``'s native calls pass (done on ``load_state_dict`` and ``to``)."""
    network.__dict__.pop("_native_plans", None)


class _Switch:
    enabled = True


@contextlib.contextmanager
def use_network_kernel(enabled: bool) -> Iterator[None]:
    """Run graph networks with (True, the default) or without the network kernel inside the block.

    Without it they run their PyTorch layers, with the edge kernel for the edge block as set by
    :func:`~sb3_penguin.edge_kernel.use_backend`: ``with use_network_kernel(False): ...`` times or
    debugs the layer-by-layer path.
    """
    previous, _Switch.enabled = _Switch.enabled, bool(enabled)
    try:
        yield
    finally:
        _Switch.enabled = previous


def applies(network: GraphNetwork, positions: th.Tensor, vectors: th.Tensor, features: th.Tensor) -> bool:
    """Whether :func:`network_forward` can run ``network`` on these inputs now.

    It needs the native library, :func:`use_network_kernel` on and ``use_backend`` not set to
    ``"torch"``, CPU float32 or float64
    parameters and inputs of one dtype, and, with gradients on, inputs that do not require a
    gradient.
    """
    if not _Switch.enabled or edge_kernel._State.backend == "torch":
        return False
    if positions.device.type != "cpu" or positions.dtype not in (th.float32, th.float64):
        return False
    if network.hidden_dim > MAX_WIDTH or network.embedding.weight.dtype != positions.dtype:
        return False
    if network.embedding.weight.device.type != "cpu":
        return False
    if th.is_grad_enabled() and (positions.requires_grad or vectors.requires_grad or features.requires_grad):
        return False
    return edge_kernel.native_available()


class _Call(NamedTuple):
    """Everything but the parameters and alpha that one forward and its backward pass."""

    plan: _Plan
    inputs: tuple[th.Tensor, ...]  # positions, vectors, features
    constant: float
    mask: th.Tensor | None
    neighbours: th.Tensor | None
    sizes: tuple[int, ...]  # B, N, F, V, H, L
    receivers: int
    coordinates: bool
    distance_bound: float  # 0: none
    threads: int

    def common(self, params: tuple[th.Tensor | None, ...], alpha: th.Tensor | None) -> list[Any]:
        """The leading arguments of the native forward and backward."""
        ptr = edge_kernel._ptr
        pointers = [ptr(p) for p in params]
        return [
            self.plan.pointer_table(*pointers[:-2]),
            self.plan.flags,
            pointers[-2],
            pointers[-1],
            *map(ptr, self.inputs),
            ptr(alpha),
            self.constant,
            ptr(self.mask),
            ptr(self.neighbours),
        ]

    def forward(
        self, params: tuple[th.Tensor | None, ...], alpha: th.Tensor | None, tape: th.Tensor | None
    ) -> tuple[th.Tensor, th.Tensor | None]:
        positions = self.inputs[0]
        batch, hidden = self.sizes[0], self.sizes[4]
        h_out = positions.new_empty(batch, self.receivers, hidden)
        u_out = positions.new_empty(batch, self.receivers, 2) if self.coordinates else None
        ptr = edge_kernel._ptr
        edge_kernel._State.networks[positions.dtype][0](
            *self.common(params, alpha),
            ptr(tape),
            ptr(h_out),
            ptr(u_out),
            *self.sizes,
            self.distance_bound,
            self.threads,
        )
        return h_out, u_out


#: Tapes whose graph is gone, by (size, dtype), for the next forward: a fresh tensor of a few MB
#: would be fresh pages from the kernel every time (page faults and zeroing).
_FREE_TAPES: dict[tuple[int, th.dtype], list[th.Tensor]] = {}
#: Free tapes kept per size and dtype.
MAX_FREE_TAPES = 4


class _Tape:
    """A tape owned by one autograd node; back to the free list when the node is freed."""

    def __init__(self, size: int, dtype: th.dtype) -> None:
        free = _FREE_TAPES.get((size, dtype))
        self.tensor = free.pop() if free else th.empty(size, dtype=dtype)

    def __del__(self) -> None:
        free = _FREE_TAPES.setdefault((self.tensor.numel(), self.tensor.dtype), [])
        if len(free) < MAX_FREE_TAPES:
            free.append(self.tensor)


class _NativeNetwork(th.autograd.Function):
    @staticmethod
    def forward(ctx: Any, call: _Call, alpha: th.Tensor | None, *params: th.Tensor | None) -> Any:
        positions = call.inputs[0]
        batch, n_nodes, _, n_vectors, hidden, n_layers = call.sizes
        size = edge_kernel._State.networks[positions.dtype][2](
            call.plan.flags, batch, n_nodes, n_vectors, hidden, n_layers
        )
        # Held by the node itself (not saved for backward): the tape goes back to the free list
        # when autograd frees the node, after the backward or with the discarded graph.
        ctx.tape = _Tape(size, positions.dtype)
        h_out, u_out = call.forward(params, alpha, ctx.tape.tensor)
        ctx.call = call
        ctx.save_for_backward(alpha, *params)
        return (h_out, u_out) if u_out is not None else h_out

    @staticmethod
    @th.autograd.function.once_differentiable
    def backward(
        ctx: Any, grad_h: th.Tensor, grad_u: th.Tensor | None = None
    ) -> tuple[th.Tensor | None, ...]:
        call: _Call = ctx.call
        tape = ctx.tape.tensor
        alpha, *params = ctx.saved_tensors
        grad_h = grad_h.contiguous()
        grad_u = None if grad_u is None else grad_u.contiguous()
        grads = [None if p is None else th.empty_like(p) for p in params]
        grad_alpha = None if alpha is None else th.empty_like(alpha)
        ptr = edge_kernel._ptr
        grad_pointers = [ptr(g) for g in grads]
        edge_kernel._State.networks[tape.dtype][1](
            *call.common(tuple(params), alpha),
            ptr(tape),
            ptr(grad_h),
            ptr(grad_u),
            call.plan.pointer_table(*grad_pointers[:-2]),
            grad_pointers[-2],
            grad_pointers[-1],
            ptr(grad_alpha),
            *call.sizes,
            call.distance_bound,
            call.threads,
        )
        return (None, grad_alpha, *grads)


def network_forward(
    network: GraphNetwork,
    positions: th.Tensor,
    vectors: th.Tensor,
    features: th.Tensor,
    edge_mask: th.Tensor | None,
    n_neighbours: th.Tensor | float,
    score: th.Tensor | float,
    agent_only: bool,
) -> tuple[th.Tensor, th.Tensor | None] | None:
    """``(h^L, u^L)`` of ``network`` by the native kernel, or None where its parameters do not
    allow it (not contiguous, mixed dtypes). The arguments are :meth:`GraphNetwork.forward`'s
    after it has built the edge mask, the neighbour counts and alpha (``score``: a float or
    ``(B, N, 1)``). With gradients on, the result is differentiable in the parameters and alpha.

    Call only where :func:`applies` holds.
    """
    batch, n_nodes = positions.shape[:2]
    dtype = positions.dtype
    last = len(network.layers) - 1
    n_receivers = [1 if agent_only and index == last else n_nodes for index in range(last + 1)]
    constant = isinstance(score, float)
    branches = [layer.branches(score) for layer in _layers(network)]
    plans = network.__dict__.setdefault("_native_plans", {})
    key = (tuple(branches), tuple(n_receivers))
    plan = plans.get(key)
    if plan is None or not plan.current():
        plan = plans[key] = _Plan(network, branches, n_receivers)
    if not plan.usable:
        return None
    alpha = None if isinstance(score, float) else score.reshape(batch, n_nodes).to(dtype).contiguous()
    call = _Call(
        plan=plan,
        inputs=tuple(t.detach().to(dtype).contiguous() for t in (positions, vectors, features)),
        constant=float(score) if constant else 0.0,
        mask=None if edge_mask is None else edge_mask.detach().to(dtype).contiguous(),
        neighbours=None
        if isinstance(n_neighbours, float)
        else n_neighbours.detach().reshape(batch, n_nodes).to(dtype).contiguous(),
        sizes=(
            batch,
            n_nodes,
            network.n_features,
            network.n_vectors,
            network.hidden_dim,
            len(network.layers),
        ),
        receivers=n_receivers[-1],
        coordinates=_layers(network)[-1].compute_coordinates,
        distance_bound=network.distance_bound or 0.0,
        threads=edge_kernel._n_threads(batch * n_nodes * n_nodes * network.hidden_dim),
    )
    params = tuple(plan.params)
    differentiable = th.is_grad_enabled() and (
        any(p is not None and p.requires_grad for p in params) or (alpha is not None and alpha.requires_grad)
    )
    if not differentiable:
        return call.forward(params, alpha, None)
    out = _NativeNetwork.apply(call, alpha, *params)
    return (out[0], out[1]) if call.coordinates else (out, None)
