"""A whole :class:`~sb3_penguin.networks.GraphNetwork` in one native call: forward and backward.

A network on CPU float32/float64 runs its embedding and every layer in one call of the operator
``torch.ops.sb3_penguin.network_forward`` (``csrc/graph_network.cpp``, in the library of
:mod:`sb3_penguin.edge_kernel`, with its edge kernel), and with gradients on its backward in one
call of ``network_backward``, through the autograd formula this module registers. A PPO
minibatch in PyTorch is a few thousand node-sized ops, and a rollout step of 24 small graphs a
few hundred ops of a few microseconds each; natively each is one call, which splits the batch
over torch's intra-op threads. The symmetry score alpha is computed by the network in PyTorch
(the estimator, a callable or a constant) and passed in, and its gradient is passed back, so the
estimator trains through autograd. A rollout step goes one call further: ``network_inference``
(:func:`network_inference`) also computes alpha with the Equivariance Estimator and applies the
bounds and the head, without gradients. The fake implementations registered here give the operators'
output shapes, so ``torch.compile`` traces a network with the operators inside its graph.

The forward keeps what the backward needs (each layer's inputs, node terms, messages and
pre-activations: a few hundred values per node) in one tensor, the *tape*, which the operator
returns and the autograd node saves; no edge-sized tensor is stored, as in the edge kernel.
Tapes are reused from call to call (the native library keeps a few freed ones of each size), and
the parts that a layer does not write (those of a branch it does not run, say) are zeroed, so
that the operator's outputs depend on its inputs alone.
Gradients reach the parameters and alpha, not the inputs: where positions, vectors or features
require a gradient (an equivariance test that differentiates through the network, say), the
network runs its PyTorch layers instead. So it does without the native library, under
``use_kernel("torch")``, and for other devices and dtypes.

The native code reads the parameters in place, so it always sees their current values. Which
parameters a call passes is worked out once per network and branch set, by the parameter slots
and layer flags that the native library names (:func:`slots`); ``load_state_dict`` and
``Module.to`` clear that (:func:`clear_cache`), as must anything else that replaces a layer's
modules or parameter objects. ``tests/test_network_kernel.py`` holds the two paths equal in
float64, values and every gradient, and checks the operators with :func:`torch.library.opcheck`.
"""

from __future__ import annotations

import contextlib
import operator
import os
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, cast

import torch as th

from sb3_penguin import edge_kernel
from sb3_penguin.bounds import NORM_EPS
from sb3_penguin.edge_kernel import MAX_WIDTH

if TYPE_CHECKING:
    from sb3_penguin.layers import PartiallyEquivariantLayer
    from sb3_penguin.networks import GraphNetwork


def _layers(network: GraphNetwork) -> Sequence[PartiallyEquivariantLayer]:
    """``network.layers``, typed: a ModuleList's items read as plain Modules to the type checker."""
    return cast("Sequence[PartiallyEquivariantLayer]", network.layers)


class _Layout:
    """The native library's parameter slots and layer flags, read from it when it loads."""

    slots: tuple[tuple[str, str], ...] = ()
    flags: tuple[str, ...] = ()


def slots() -> tuple[tuple[str, str], ...]:
    """The parameter slots of one layer, in the order of ``enum Slot`` in ``csrc/graph_network.cpp``,
    as the native library names them: (attribute path from the layer, parameter name). Empty
    where the library is unavailable."""
    edge_kernel.native_available()
    return _Layout.slots


def flags() -> tuple[str, ...]:
    """The names of a layer's flags, in the order of ``enum Flag`` (empty without the library)."""
    edge_kernel.native_available()
    return _Layout.flags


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
    """Which parameters a call passes, by slot, and the layers' flags.

    It also records every attribute it walked to reach them (which object each name held), so
    that :meth:`current` can tell when a module or parameter has been replaced since.
    """

    def __init__(
        self, network: GraphNetwork, branches: list[tuple[bool, bool]], n_receivers: list[int]
    ) -> None:
        #: The parameters the call passes and their slots (``layer * len(slots()) + slot``).
        self.weights: list[th.Tensor] = []
        self.slots: list[int] = []
        self.flags: list[int] = []
        self._links: list[tuple[dict[str, Any], str, Any]] = []
        self.usable = True
        layers = zip(_layers(network), branches, n_receivers, strict=True)
        for index, (layer, (use_eq, use_neq), receivers) in enumerate(layers):
            for slot, param in enumerate(self._layer_parameters(layer, use_eq, use_neq)):
                if param is not None:
                    self.weights.append(param)
                    self.slots.append(index * len(_Layout.slots) + slot)
            values = {
                "use_eq": use_eq,
                "use_neq": use_neq,
                "coordinates": layer.compute_coordinates,
                "egnn": layer.coordinate_update == "egnn",
                "affine": layer.edge_mlp == "affine",
                "receivers": receivers,
            }
            self.flags += [int(values[name]) for name in _Layout.flags]
        self.embedding = (
            self._walk(network, "embedding", "weight"),
            self._walk(network, "embedding", "bias"),
        )
        # current() runs on every call: each (container, name) once, identities apart from values.
        unique = {(id(container), name): (container, name, value) for container, name, value in self._links}
        by_value = [link for link in unique.values() if isinstance(link[2], str | bool | int)]
        by_identity = [link for link in unique.values() if not isinstance(link[2], str | bool | int)]
        self._identity_keys = [(container, name) for container, name, _ in by_identity]
        self._identities = [value for _, _, value in by_identity]
        self._values = by_value
        present = [*self.weights, *self.embedding]
        # Every parameter is read in place: each must be a contiguous CPU tensor of one dtype.
        self.usable = self.usable and all(
            isinstance(p, th.Tensor)
            and p.is_contiguous()
            and p.dtype == present[0].dtype
            and p.device.type == "cpu"
            for p in present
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
        """The layer's parameters by slot (:func:`slots`), None for the parts the call does not run;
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
        for path, name in _Layout.slots:
            part = path.split(".")[0]
            param = self._walk(layer, path, name) if part in needed | optional else None
            if param is None and part in needed:
                self.usable = False
            if param is not None:
                shape = _slot_shape(f"{path}.{name}", layer.hidden_dim, width, layer.n_vectors)
                self.usable = self.usable and isinstance(param, th.Tensor) and tuple(param.shape) == shape
            params.append(param)
        if optional and any(
            p is None for p, (path, _) in zip(params, _Layout.slots) if path.startswith("phi_v")
        ):
            self.usable = False  # phi_v whole or not at all
        return params

    def current(self) -> bool:
        """Whether every module, parameter and flag the plan was built from is still in place."""
        found = [container.get(name) for container, name in self._identity_keys]
        return all(map(operator.is_, found, self._identities)) and all(
            container.get(name) == value for container, name, value in self._values
        )


def clear_cache(network: GraphNetwork) -> None:
    """Forget which parameters ``network``'s native calls pass (done on ``load_state_dict`` and ``to``)."""
    network.__dict__.pop("_native_plans", None)


#: ``$SB3_PENGUIN_NETWORK_KERNEL``: ``auto`` (the default: the path chosen for this machine),
#: ``1`` (always the network kernel) or ``0`` (always the layers, with the edge kernel).
NETWORK_KERNEL_SETTINGS = ("auto", "1", "0")


#: The two native paths: the whole network in one call, or its PyTorch layers with the edge kernel.
PATHS = ("network kernel", "layers with the edge kernel")


class _Switch:
    #: Whether the network kernel runs; None until it is first needed, then chosen.
    enabled: bool | None = None
    #: Chooses for this machine (:func:`sb3_penguin.path_choice.prefers_network_kernel`, set by
    #: that module, which builds networks: this module cannot import them).
    chooser: Callable[[], bool] | None = None


def network_kernel_on() -> bool:
    """Whether graph networks run on the network kernel in this process.

    Unless :func:`use_network_kernel` or ``$SB3_PENGUIN_NETWORK_KERNEL`` says, the path is the
    faster of the network kernel and the layers on this machine, timed once and cached
    (:mod:`sb3_penguin.path_choice`).
    """
    if _Switch.enabled is None:
        _Switch.enabled = _chosen()
    return bool(_Switch.enabled)


# Tracing (torch.compile) takes the choice as a constant instead of tracing the timing.
@th.compiler.assume_constant_result
def _chosen() -> bool:
    """The path that the environment or this machine's timing chooses (:func:`network_kernel_on`)."""
    setting = os.environ.get("SB3_PENGUIN_NETWORK_KERNEL", "auto")
    if setting not in NETWORK_KERNEL_SETTINGS:
        raise ValueError(
            f"SB3_PENGUIN_NETWORK_KERNEL must be one of {NETWORK_KERNEL_SETTINGS}, got {setting!r}"
        )
    if setting != "auto":
        return setting == "1"
    chooser = _Switch.chooser
    if chooser is None or not edge_kernel.native_available():
        return True  # nothing to choose between (applies() then says no)
    _Switch.chooser = None  # its own timing must not choose again
    try:
        return chooser()
    finally:
        _Switch.chooser = chooser


@contextlib.contextmanager
def use_network_kernel(enabled: bool) -> Iterator[None]:
    """Run graph networks with (True) or without the network kernel inside the block, whatever
    path :func:`network_kernel_on` chose for the process.

    Without it they run their PyTorch layers, with the edge kernel for the edge block as set by
    :func:`~sb3_penguin.edge_kernel.use_kernel`: ``with use_network_kernel(False): ...`` times or
    debugs the layer-by-layer path.
    """
    previous, _Switch.enabled = _Switch.enabled, bool(enabled)
    try:
        yield
    finally:
        _Switch.enabled = previous


def compute_path() -> str:
    """How graph networks run in this process, as a run records it: ``"network kernel (<isa>)"``,
    ``"layers with the edge kernel (<isa>)"`` or ``"pytorch"`` (for CPU float32/float64 networks;
    see :func:`applies`). The paths give the same function with different rounding, so a run
    repeats bit for bit only on the same path and instruction set."""
    if edge_kernel._State.kernel == "torch" or not edge_kernel.native_available():
        return "pytorch"
    where = PATHS[0] if network_kernel_on() else PATHS[1]
    return f"{where} ({edge_kernel.native_isa()})"


def applies(network: GraphNetwork, positions: th.Tensor, vectors: th.Tensor, features: th.Tensor) -> bool:
    """Whether :func:`network_forward` can run ``network`` on these inputs now.

    It needs the native library, :func:`use_network_kernel` on and ``use_kernel`` not set to
    ``"torch"``, CPU float32 or float64 parameters and inputs of one dtype, and, with gradients
    on, inputs that do not require a gradient.
    """
    if edge_kernel._State.kernel == "torch" or not network_kernel_on():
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


def _tape_size(flags: Sequence[int], batch: int, n_nodes: int, n_vectors: int, hidden: int) -> int:
    """The tape's length: ``B * Network::tape_per_graph()`` of ``csrc/graph_network.cpp``, whose
    ``LayerTape::per_graph`` gives each layer's share (the fake ``network_forward`` needs it;
    ``opcheck`` compares it with the native tape)."""
    receivers = _Layout.flags.index("receivers")
    per_layer = len(_Layout.flags)
    total = 0
    for start in range(0, len(flags), per_layer):
        n_receivers = flags[start + receivers]
        total += 3 * n_nodes * hidden + 2 * n_nodes + 11 * n_receivers * hidden
        total += n_receivers * (2 + 1 + n_vectors + 4)
    return batch * total


def _last_layer(flags: Sequence[int]) -> tuple[int, bool]:
    """The last layer's receivers and whether it computes coordinates."""
    last = dict(zip(_Layout.flags, flags[-len(_Layout.flags) :], strict=True))
    return last["receivers"], bool(last["coordinates"])


# --- the operators' fake implementations and autograd formula --------------------------------
# network_forward's arguments: weights, slots, flags, embedding, embedding_bias, positions,
# vectors, features, alpha, alpha_constant, mask, neighbours, distance_bound, with_tape, threads.


def _network_forward_fake(
    weights: list[th.Tensor],
    slots: list[int],
    flags: list[int],
    embedding: th.Tensor,
    embedding_bias: th.Tensor,
    positions: th.Tensor,
    vectors: th.Tensor,
    *args: Any,
) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """``network_forward``'s outputs: ``h`` ``(B, R, H)``, ``u`` ``(B, R, 2)`` (``(B, R, 0)``
    without final coordinates) and the tape (empty without ``with_tape``)."""
    batch, n_nodes = positions.shape[:2]
    hidden, with_tape = embedding.shape[0], args[-2]
    receivers, coordinates = _last_layer(flags)
    tape = _tape_size(flags, batch, n_nodes, vectors.shape[2], hidden) if with_tape else 0
    return (
        positions.new_empty(batch, receivers, hidden),
        positions.new_empty(batch, receivers, 2 if coordinates else 0),
        positions.new_empty(tape),
    )


def _network_backward_fake(
    grad_h: th.Tensor,
    grad_u: th.Tensor | None,
    tape: th.Tensor,
    weights: list[th.Tensor],
    slots: list[int],
    flags: list[int],
    embedding: th.Tensor,
    embedding_bias: th.Tensor,
    positions: th.Tensor,
    vectors: th.Tensor,
    features: th.Tensor,
    alpha: th.Tensor | None,
    *args: Any,
) -> tuple[list[th.Tensor], th.Tensor, th.Tensor, th.Tensor]:
    """``network_backward``'s outputs: the weights', the embedding's and alpha's gradients
    (alpha's empty without alpha)."""
    return (
        [w.new_empty(w.shape) for w in weights],
        embedding.new_empty(embedding.shape),
        embedding_bias.new_empty(embedding_bias.shape),
        positions.new_empty(0) if alpha is None else alpha.new_empty(alpha.shape),
    )


def _network_inference_fake(
    weights: list[th.Tensor], slots: list[int], flags: list[int], embedding: th.Tensor, *args: Any
) -> tuple[th.Tensor, th.Tensor]:
    """``network_inference``'s outputs: node 0's ``(B, D)`` and alpha ``(B, N)`` (empty without
    the estimator)."""
    positions, estimator, head_weight = args[1], args[4], args[11]
    batch, n_nodes = positions.shape[:2]
    _, coordinates = _last_layer(flags)
    width = head_weight.shape[0] if head_weight is not None else 2 if coordinates else embedding.shape[0]
    alpha = positions.new_empty(batch, n_nodes) if estimator else positions.new_empty(0)
    return positions.new_empty(batch, width), alpha


def _network_setup_context(ctx: Any, inputs: tuple[Any, ...], output: tuple[th.Tensor, ...]) -> None:
    weights, slots, flags, embedding, embedding_bias, positions, vectors, features, alpha = inputs[:9]
    alpha_constant, mask, neighbours, distance_bound, _, threads = inputs[9:]
    ctx.save_for_backward(
        output[2], embedding, embedding_bias, positions, vectors, features, alpha, mask, neighbours, *weights
    )
    ctx.slots, ctx.flags, ctx.alpha_constant = slots, flags, alpha_constant
    ctx.distance_bound, ctx.threads = distance_bound, threads
    # No zeros for the tape's gradient (it has none): materialised, they filled a tape-sized
    # tensor on every backward (fresh pages: most of a PPO update's page faults). An unused h gets
    # its zeros in the backward.
    ctx.mark_non_differentiable(output[2])
    ctx.set_materialize_grads(False)
    ctx.h_shape = output[0].shape


def _network_backward(
    ctx: Any, grad_h: th.Tensor | None, grad_u: th.Tensor | None, grad_tape: th.Tensor | None
) -> tuple[Any, ...]:
    tape, embedding, embedding_bias, positions, vectors, features, alpha, mask, neighbours, *weights = (
        ctx.saved_tensors
    )
    if grad_h is None:
        grad_h = tape.new_zeros(ctx.h_shape)
    grads, grad_embedding, grad_embedding_bias, grad_alpha = th.ops.sb3_penguin.network_backward(
        grad_h,
        grad_u,
        tape,
        weights,
        ctx.slots,
        ctx.flags,
        embedding,
        embedding_bias,
        positions,
        vectors,
        features,
        alpha,
        ctx.alpha_constant,
        mask,
        neighbours,
        ctx.distance_bound,
        ctx.threads,
    )
    # one gradient per input; only the parameters and alpha have one
    return (
        list(grads),
        None,
        None,
        grad_embedding,
        grad_embedding_bias,
        None,
        None,
        None,
        None if alpha is None else grad_alpha,
        *(None,) * 6,
    )


def _without_gradients(ctx: Any, *grads: Any) -> Any:
    """``network_inference``'s autograd formula: it has none (rollout steps run without
    gradients; training runs ``network_forward``). Without one, autograd would silently take its
    outputs as constants."""
    raise RuntimeError(
        "network_inference has no gradient: train through network_forward (GraphNetwork.forward)"
    )


def _register() -> None:
    """Read the slots and flags, and register the network operators' fake implementations and
    autograd formulas (once, when :mod:`sb3_penguin.edge_kernel` loads the library:
    :func:`~sb3_penguin.edge_kernel.on_load`)."""
    names = th.ops.sb3_penguin.slot_names()
    _Layout.slots = tuple((path, name) for path, _, name in (slot.rpartition(".") for slot in names))
    _Layout.flags = tuple(th.ops.sb3_penguin.flag_names())
    th.library.register_fake("sb3_penguin::network_forward", _network_forward_fake)
    th.library.register_fake("sb3_penguin::network_backward", _network_backward_fake)
    th.library.register_fake("sb3_penguin::network_inference", _network_inference_fake)
    th.library.register_autograd("sb3_penguin::network_inference", _without_gradients)
    th.library.register_autograd(
        "sb3_penguin::network_forward", _network_backward, setup_context=_network_setup_context
    )
    th.library.register_autograd("sb3_penguin::network_backward", edge_kernel._differentiable_once)


edge_kernel.on_load(_register)


def _plan(network: GraphNetwork, score: th.Tensor | float, n_nodes: int, agent_only: bool) -> _Plan:
    """The current plan of ``network`` for this alpha (a tensor or a constant) and receivers."""
    last = len(network.layers) - 1
    n_receivers = [1 if agent_only and index == last else n_nodes for index in range(last + 1)]
    branches = [layer.branches(score) for layer in _layers(network)]
    plans = network.__dict__.setdefault("_native_plans", {})
    key = (tuple(branches), tuple(n_receivers))
    plan = plans.get(key)
    if plan is None or not plan.current():
        plan = plans[key] = _Plan(network, branches, n_receivers)
    return plan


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
    plan = _plan(network, score, n_nodes, agent_only)
    if not plan.usable:
        return None
    alpha = None if isinstance(score, float) else score.reshape(batch, n_nodes).to(dtype)
    neighbours = (
        None if isinstance(n_neighbours, float) else n_neighbours.detach().reshape(batch, n_nodes).to(dtype)
    )
    differentiable = th.is_grad_enabled() and (
        any(p.requires_grad for p in (*plan.weights, *plan.embedding))
        or (alpha is not None and alpha.requires_grad)
    )
    h_out, u_out, _ = th.ops.sb3_penguin.network_forward(
        plan.weights,
        plan.slots,
        plan.flags,
        *plan.embedding,
        *(t.detach().to(dtype) for t in (positions, vectors, features)),
        alpha,
        float(score) if isinstance(score, float) else 0.0,
        None if edge_mask is None else edge_mask.detach().to(dtype),
        neighbours,
        network.distance_bound or 0.0,
        differentiable,
        edge_kernel._n_threads(batch * n_nodes * n_nodes * network.hidden_dim),
    )
    return h_out, u_out if _layers(network)[-1].compute_coordinates else None


def network_inference(
    network: GraphNetwork,
    positions: th.Tensor,
    vectors: th.Tensor,
    features: th.Tensor,
    edge_mask: th.Tensor | None,
    n_neighbours: th.Tensor | float,
    position_bound: float | None,
    head: th.nn.Linear | None,
    output_bound: float | None,
) -> tuple[th.Tensor, th.Tensor] | None:
    """Node 0's output and alpha of ``network`` for a rollout step, in one native call
    (``network_inference``): the positions radially squashed to ``position_bound``, alpha from
    the network's Equivariance Estimator (or its constant), the network, and then ``head`` on
    ``h^L_0``, or else ``u^L_0`` squashed to ``output_bound`` (``h^L_0`` without coordinates).

    :return: ``(output (B, D), alpha (B, N))``, or None where the call does not apply: gradients
        on, a callable alpha, or parameters or inputs that :func:`network_forward` cannot take.
    """
    if (
        th.is_grad_enabled()
        or network.score_fn is not None
        or not applies(network, positions, vectors, features)
    ):
        return None
    batch, n_nodes = positions.shape[:2]
    dtype = positions.dtype
    estimator = network.estimator
    constant = float(network.constant_score or 0.0)
    # A tensor alpha runs both branches; a constant runs those that it weights.
    plan = _plan(network, positions if estimator is not None else constant, n_nodes, agent_only=True)
    estimator_weights: list[th.Tensor] = []
    if estimator is not None:
        first, second = cast(th.nn.Linear, estimator.net[0]), cast(th.nn.Linear, estimator.net[2])
        estimator_weights = [first.weight, first.bias, second.weight, second.bias]
    head_weight, head_bias = (None, None) if head is None else (head.weight, head.bias)
    extra = [*estimator_weights, *(w for w in (head_weight, head_bias) if w is not None)]
    if not plan.usable or not all(w.dtype == dtype and w.device.type == "cpu" for w in extra):
        return None
    out, alpha = th.ops.sb3_penguin.network_inference(
        plan.weights,
        plan.slots,
        plan.flags,
        *plan.embedding,
        positions.to(dtype),
        vectors.to(dtype),
        features.to(dtype),
        estimator_weights,
        estimator.eps if estimator is not None else 0.0,
        constant,
        None if edge_mask is None else edge_mask.to(dtype),
        None if isinstance(n_neighbours, float) else n_neighbours.reshape(batch, n_nodes).to(dtype),
        network.distance_bound or 0.0,
        position_bound or 0.0,
        head_weight,
        head_bias,
        output_bound or 0.0,
        NORM_EPS,
        edge_kernel._n_threads(batch * n_nodes * n_nodes * network.hidden_dim),
    )
    if estimator is None:
        alpha = positions.new_full((batch, n_nodes), constant)
    return out, alpha
