"""The native inference path of :class:`~sb3_penguin.networks.GraphNetwork`: a whole forward in one call.

While gradients are off (``th.no_grad()`` or ``th.inference_mode()``: SB3's rollouts, ``predict``
and evaluation), a network on CPU float32/float64 runs its embedding and every layer in one call
of the native library (``csrc/graph_network.cpp``, built with the edge kernel, see
:mod:`sb3_penguin.edge_kernel`). A rollout step of 24 small graphs is a few hundred PyTorch ops
of a few microseconds each; natively it is one call. The symmetry score alpha is still computed
by the network in PyTorch (the estimator, a callable or a constant) and passed in.

The native code reads the parameters in place, so it always sees their current values. Which
parameters a call passes is worked out once per network and branch set; ``load_state_dict``
and ``Module.to`` clear that (:func:`clear_cache`), as must anything else that replaces a
layer's modules or parameter objects. Training, and any call with gradients on, runs the
PyTorch layers; so does everything under ``use_backend("torch")`` or without the native library.
``tests/test_inference.py`` holds the two paths equal in float64.
"""

from __future__ import annotations

import ctypes
from typing import TYPE_CHECKING, Any

import torch as th

from sb3_penguin import edge_kernel
from sb3_penguin.edge_kernel import MAX_WIDTH

if TYPE_CHECKING:
    from sb3_penguin.layers import PartiallyEquivariantLayer
    from sb3_penguin.networks import GraphNetwork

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


def _find(layer: PartiallyEquivariantLayer, path: str) -> th.nn.Module | None:
    module: Any = layer
    for name in path.split("."):
        if name == "<second>":  # the edge MLP's second Linear: ``out`` or ``second`` by its form
            name = "out" if module.edge_mlp == "reference" else "second"
        module = getattr(module, name, None)
        if module is None:
            return None
    return module


def layer_parameters(
    layer: PartiallyEquivariantLayer, use_eq: bool, use_neq: bool
) -> list[th.nn.Parameter | None]:
    """A layer's parameters by slot (:data:`SLOTS`), None for the parts the call does not run.

    :param layer: the layer.
    :param use_eq: run the equivariant branch.
    :param use_neq: run the non-equivariant branch.
    """
    coords = layer.compute_coordinates
    skip = set()
    if not use_eq:
        skip |= {"phi_m", "phi_u_in", "phi_u_out", "phi_e", "phi_v"}
    if not use_neq:
        skip |= {"phi_n", "phi_h_coord"}
    if not coords:
        skip |= {"phi_u_in", "phi_u_out", "phi_e", "phi_v", "phi_h_coord"}
    params: list[th.nn.Parameter | None] = []
    for path, name in SLOTS:
        module = None if path.split(".")[0] in skip else _find(layer, path)
        params.append(None if module is None else getattr(module, name))
    return params


class _Plan:
    """Which parameters a call passes, and the layers' flags; the pointers are read per call."""

    def __init__(
        self, network: GraphNetwork, branches: list[tuple[bool, bool]], n_receivers: list[int]
    ) -> None:
        self.params: list[th.nn.Parameter | None] = []
        flags: list[int] = []
        for layer, (use_eq, use_neq), receivers in zip(network.layers, branches, n_receivers, strict=True):
            self.params += layer_parameters(layer, use_eq, use_neq)
            flags += [
                use_eq,
                use_neq,
                layer.compute_coordinates,
                layer.coordinate_update == "egnn",
                layer.edge_mlp == "affine",
                receivers,
            ]
        self.params += [network.embedding.weight, network.embedding.bias]
        self.flags = (ctypes.c_int64 * len(flags))(*flags)
        self.pointer_table = ctypes.c_void_p * (len(self.params) - 2)
        present = [p for p in self.params if p is not None]
        #: every parameter is read in place, so each must be contiguous, of one dtype, on the CPU
        self.usable = all(
            p.is_contiguous() and p.dtype == present[0].dtype and p.device.type == "cpu" for p in present
        )


def clear_cache(network: GraphNetwork) -> None:
    """Forget which parameters ``network``'s native calls pass (done on ``load_state_dict`` and ``to``)."""
    network.__dict__.pop("_native_plans", None)


def applies(network: GraphNetwork, positions: th.Tensor) -> bool:
    """Whether :func:`network_forward` can run ``network`` on inputs like ``positions`` now.

    It needs gradients off, the native library, ``use_backend`` not set to ``"torch"``, CPU
    float32 or float64 parameters and inputs of one dtype, and square message MLPs.
    """
    if th.is_grad_enabled() or edge_kernel._State.backend == "torch":
        return False
    if positions.device.type != "cpu" or positions.dtype not in (th.float32, th.float64):
        return False
    if network.hidden_dim > MAX_WIDTH or network.embedding.weight.dtype != positions.dtype:
        return False
    if network.embedding.weight.device.type != "cpu":
        return False
    return edge_kernel.native_available()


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
    """``(h^L, u^L)`` of ``network`` by the native forward, or None where its parameters do not
    allow it (not contiguous, mixed dtypes); the arguments the arguments are :meth:`GraphNetwork.forward`'s
    after it has built the edge mask, the neighbour counts and alpha (``score``: a float or ``(B, N, 1)``).

    Call only where :func:`applies` holds.
    """
    batch, n_nodes = positions.shape[:2]
    dtype = positions.dtype
    last = len(network.layers) - 1
    n_receivers = [1 if agent_only and index == last else n_nodes for index in range(last + 1)]
    constant = isinstance(score, float)
    branches = [
        (
            layer.has_equivariant_branch and not (constant and score == 0.0),
            layer.has_non_equivariant_branch and not (constant and score == 1.0),
        )
        for layer in network.layers
    ]
    plans = network.__dict__.setdefault("_native_plans", {})
    key = (tuple(branches), tuple(n_receivers))
    plan = plans.get(key)
    if plan is None:
        plan = plans[key] = _Plan(network, branches, n_receivers)
    if not plan.usable:
        return None
    pointers = [None if p is None else p.data_ptr() for p in plan.params]
    inputs = [t.to(dtype).contiguous() for t in (positions, vectors, features)]
    alpha = None if constant else score.reshape(batch, n_nodes).to(dtype).contiguous()
    mask = None if edge_mask is None else edge_mask.to(dtype).contiguous()
    neighbours = (
        None if isinstance(n_neighbours, float) else n_neighbours.reshape(batch, n_nodes).contiguous()
    )
    receivers = n_receivers[-1]
    h_out = positions.new_empty(batch, receivers, network.hidden_dim)
    u_out = positions.new_empty(batch, receivers, 2) if network.layers[-1].compute_coordinates else None
    ptr = edge_kernel._ptr
    edge_kernel._State.networks[dtype](
        plan.pointer_table(*pointers[:-2]),
        plan.flags,
        pointers[-2],
        pointers[-1],
        *map(ptr, inputs),
        ptr(alpha),
        float(score) if constant else 0.0,
        ptr(mask),
        ptr(neighbours),
        ptr(h_out),
        ptr(u_out),
        batch,
        n_nodes,
        network.n_features,
        network.n_vectors,
        network.hidden_dim,
        len(network.layers),
        edge_kernel._n_threads(batch * n_nodes * n_nodes * network.hidden_dim),
    )
    return h_out, u_out
