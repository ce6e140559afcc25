"""Graph networks: an embedding, a stack of :class:`PartiallyEquivariantLayer` and the symmetry score.

The network of every graph model of :mod:`sb3_penguin.registry` (the four models of the paper and two
ablations) is a row of :data:`MODEL_CONFIGS`; the policies read it through :func:`network_config`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch as th
from torch import nn

from sb3_penguin import network_kernel, registry
from sb3_penguin.bounds import check_bound
from sb3_penguin.layers import (
    COORDINATE_UPDATES,
    DEFAULT_COORDINATE_UPDATE,
    DEFAULT_EDGE_MLP,
    CoordinateUpdate,
    EdgeMLP,
    EdgeMLPForm,
    EquivarianceEstimator,
    PartiallyEquivariantLayer,
    SymmetryScore,
    SymmetryScoreFn,
    check_alpha,
    constant_symmetry_score,
)

#: The graph network of each model of :mod:`sb3_penguin.registry` that has one, as its symmetry
#: score alpha, which alone decides the branches a layer builds (1: equivariant only, 0:
#: non-equivariant only, otherwise both); ``coordinate_update`` appears only where it differs from
#: :data:`~sb3_penguin.layers.DEFAULT_COORDINATE_UPDATE`.
MODEL_CONFIGS: dict[str, dict[str, Any]] = {
    row.name: dict(row.network) for row in registry.ROWS if row.network is not None
}

DEFAULT_HIDDEN_DIM = 32
DEFAULT_N_LAYERS = 2


class GraphOutput(NamedTuple):
    """Per-node outputs of a :class:`GraphNetwork`.

    :param h: invariant embeddings ``h^L``, ``(B, N, H)``.
    :param u: coordinate embeddings ``u^L``, ``(B, N, 2)`` (None if coordinates were not computed).
    :param alpha: the symmetry score alpha per node, ``(B, N)``.
    """

    h: th.Tensor
    u: th.Tensor | None
    alpha: th.Tensor


def _shape_error(name: str, tensor: th.Tensor, expected: str) -> ValueError:
    return ValueError(f"{name} has shape {tuple(tensor.shape)}, expected {expected}")


def check_graph_inputs(
    positions: th.Tensor,
    vectors: th.Tensor,
    features: th.Tensor,
    node_mask: th.Tensor | None,
    n_features: int,
    n_vectors: int,
) -> None:
    """Raise a ValueError that names the tensor, its shape and the shape expected.

    :param positions: ``(B, N, 2)`` node positions.
    :param vectors: ``(B, N, V, 2)`` vector channels.
    :param features: ``(B, N, F)`` invariant features.
    :param node_mask: ``(B, N)`` node mask, or None.
    :param n_features: the ``F`` expected.
    :param n_vectors: the ``V`` expected.
    """
    if positions.dim() != 3 or positions.shape[-1] != 2:
        raise _shape_error("positions", positions, "(batch, nodes, 2)")
    batch, nodes = positions.shape[:2]
    expected = {
        "vectors": (vectors, (batch, nodes, n_vectors, 2), f"(batch={batch}, nodes={nodes}, {n_vectors}, 2)"),
        "features": (features, (batch, nodes, n_features), f"(batch={batch}, nodes={nodes}, {n_features})"),
    }
    if node_mask is not None:
        expected["node_mask"] = (node_mask, (batch, nodes), f"(batch={batch}, nodes={nodes})")
    for name, (tensor, shape, text) in expected.items():
        if tuple(tensor.shape) != shape:
            raise _shape_error(name, tensor, text)
    if th.compiler.is_compiling():
        return  # a data-dependent check would break the graph; eager calls make it
    for name, tensor in (("positions", positions), ("vectors", vectors), ("features", features)):
        if not th.isfinite(tensor).all():
            raise ValueError(f"{name} (shape {tuple(tensor.shape)}) contains NaN or infinite values")


def edges(positions: th.Tensor, node_mask: th.Tensor | None) -> tuple[th.Tensor | None, th.Tensor | float]:
    """The edge mask ``(B, N, N)`` and each node's neighbour count ``(B, N, 1)`` of graphs with
    these real nodes (``node_mask`` ``(B, N)``), or ``(None, N - 1)`` for complete graphs without
    padding, where the layers exclude self-edges without a mask."""
    n_nodes = positions.shape[1]
    # Compiled, a mask takes the masked path: branching on its values would break the graph.
    if node_mask is None or (not th.compiler.is_compiling() and bool((node_mask > 0).all())):
        return None, float(n_nodes - 1)
    node_mask = (node_mask > 0).to(positions.dtype)
    not_self = 1.0 - th.eye(n_nodes, dtype=positions.dtype, device=positions.device)
    edge_mask = node_mask.unsqueeze(2) * node_mask.unsqueeze(1) * not_self
    return edge_mask, edge_mask.sum(2, keepdim=True)


class GraphNetwork(nn.Module):
    """A stack of partially equivariant layers with a shared per-node symmetry score.

    ``h^0 = Linear(features)``, ``u^0 = positions``; alpha is computed once from the inputs and
    used by every layer. Every layer is built for the network's ``symmetry_score``, so a constant
    1 or 0 builds one branch per layer and anything else both.

    :param n_features: number of invariant node features ``F``.
    :param n_vectors: number of extra vector channels ``V`` (velocity, heading...).
    :param hidden_dim: width of ``h`` and of every MLP (paper: 32).
    :param n_layers: number of message-passing layers (default 2).
    :param symmetry_score: the paper's alpha. ``"learned"`` uses the Equivariance Estimator
        (PEnGUiN); a float in [0, 1] is a constant (1: E2GN2/EGNN, 0: GNN); a callable
        ``fn(positions, features) -> (B, N)`` is a hand-designed alpha.
    :param coordinate_update: ``"e2gn2"`` or ``"egnn"``, the equivariant branch's coordinate
        update (see :class:`PartiallyEquivariantLayer`).
    :param edge_mlp: ``"reference"`` (EGNN's edge MLP, ending in a SiLU; the default) or
        ``"affine"`` (faster, no final SiLU) for ``phi_m`` and ``phi_n`` (see
        :class:`~sb3_penguin.layers.EdgeMLP`).
    :param distance_bound: the edge MLPs ``phi_m`` read ``c^2 tanh(|u_i - u_j|^2 / c^2)`` for this
        ``c`` instead of the squared distance, which bounds the invariant stream (alpha aside) and
        so makes the coordinate outputs grow at most linearly with the observed geometry; None:
        the paper's squared distance.
    :param compute_final_coordinates: False when only ``h^L`` is needed (value networks).
    :param check_inputs: validate shapes and finiteness of every input.
    """

    def __init__(
        self,
        n_features: int,
        n_vectors: int = 1,
        hidden_dim: int = DEFAULT_HIDDEN_DIM,
        n_layers: int = DEFAULT_N_LAYERS,
        symmetry_score: SymmetryScore = "learned",
        coordinate_update: CoordinateUpdate = DEFAULT_COORDINATE_UPDATE,
        edge_mlp: EdgeMLPForm = DEFAULT_EDGE_MLP,
        distance_bound: float | None = None,
        compute_final_coordinates: bool = True,
        check_inputs: bool = True,
    ) -> None:
        super().__init__()
        if n_layers < 1:
            raise ValueError(f"n_layers must be >= 1, got {n_layers}")
        if coordinate_update not in COORDINATE_UPDATES:
            raise ValueError(
                f"coordinate_update must be one of {COORDINATE_UPDATES}, got {coordinate_update!r}"
            )
        self.n_features = n_features
        self.n_vectors = n_vectors
        self.hidden_dim = hidden_dim
        self._distance_bound = check_bound("distance_bound", distance_bound)
        self.check_inputs = check_inputs
        if isinstance(symmetry_score, th.Tensor):
            # A tensor alpha belongs to one batch; the network computes alpha per call.
            raise ValueError(
                "symmetry_score must be 'learned', a float in [0, 1] or a callable, got a tensor; "
                "pass a tensor alpha to forward(alpha=...) instead"
            )
        self.constant_score = constant_symmetry_score(symmetry_score)
        self.estimator: EquivarianceEstimator | None = None
        self.score_fn: SymmetryScoreFn | None = None
        if callable(symmetry_score):
            self.score_fn = symmetry_score
        elif self.constant_score is None:
            self.estimator = EquivarianceEstimator(n_features, hidden_dim)
        self.embedding = nn.Linear(n_features, hidden_dim)
        self.layers = nn.ModuleList(
            PartiallyEquivariantLayer(
                hidden_dim,
                n_vectors,
                symmetry_score=symmetry_score,
                coordinate_update=coordinate_update,
                compute_coordinates=compute_final_coordinates or index < n_layers - 1,
                edge_mlp=edge_mlp,
                distance_bound=self._distance_bound,
            )
            for index in range(n_layers)
        )

        # The native network kernel caches which parameters it passes (see sb3_penguin.network_kernel).
        self.register_load_state_dict_post_hook(lambda module, _: network_kernel.clear_cache(module))

    @property
    def distance_bound(self) -> float | None:
        """The bound ``c`` of the message MLPs' distance feature (None: the squared distance)."""
        return self._distance_bound

    @distance_bound.setter
    def distance_bound(self, bound: float | None) -> None:
        self._distance_bound = check_bound("distance_bound", bound)
        for layer in self.layers:
            assert isinstance(layer, PartiallyEquivariantLayer)
            if layer.has_equivariant_branch:
                assert isinstance(layer.phi_m, EdgeMLP)
                layer.phi_m.distance_bound = self._distance_bound

    def _apply(self, fn: Any, recurse: bool = True) -> GraphNetwork:
        network_kernel.clear_cache(self)
        return super()._apply(fn, recurse)

    def node_alpha(self, positions: th.Tensor, features: th.Tensor) -> th.Tensor:
        """The symmetry score alpha per node, ``(B, N)``, in [0, 1].

        :param positions: ``(B, N, 2)`` node positions.
        :param features: ``(B, N, F)`` invariant node features.
        """
        if self.estimator is not None:
            return self.estimator(features, positions)
        if self.score_fn is not None:
            alpha = th.as_tensor(
                self.score_fn(positions, features), dtype=positions.dtype, device=positions.device
            )
            if alpha.shape == positions.shape[:2] + (1,):
                alpha = alpha.squeeze(-1)
            if alpha.shape != positions.shape[:2]:
                raise ValueError(
                    f"symmetry_score callable returned shape {tuple(alpha.shape)}, "
                    f"expected {tuple(positions.shape[:2])} (batch, nodes)"
                )
            if not (th.isfinite(alpha).all() and (alpha >= 0).all() and (alpha <= 1).all()):
                raise ValueError(
                    f"symmetry_score callable returned values outside [0, 1] "
                    f"(min {alpha.min().item()}, max {alpha.max().item()}); alpha must lie in [0, 1]"
                )
            return alpha
        assert self.constant_score is not None  # neither learned nor a callable: a constant alpha
        return positions.new_full(positions.shape[:2], self.constant_score)

    def forward(
        self,
        positions: th.Tensor,
        vectors: th.Tensor,
        features: th.Tensor,
        node_mask: th.Tensor | None = None,
        agent_only: bool = False,
        alpha: th.Tensor | float | None = None,
    ) -> GraphOutput:
        """Run the network on a batch of dense graphs.

        :param positions: ``(B, N, 2)`` node positions (``u^0``).
        :param vectors: ``(B, N, V, 2)`` extra vector channels.
        :param features: ``(B, N, F)`` invariant node features.
        :param node_mask: ``(B, N)``, 1 for real nodes and 0 for padding (None: all real).
        :param agent_only: compute the last layer for node 0 only (the observing agent), so
            ``h`` and ``u`` have one node; alpha is still returned for every node.
        :param alpha: the symmetry score alpha to use instead of the network's own, a float or
            ``(B, N)``; None uses the network's.
        :raises ValueError: if ``alpha`` needs a branch the network lacks (a network
            built for alpha = 1 or 0 runs only at that alpha).
        """
        if self.check_inputs:
            check_graph_inputs(positions, vectors, features, node_mask, self.n_features, self.n_vectors)
        batch, n_nodes = positions.shape[:2]
        edge_mask, n_neighbours = edges(positions, node_mask)
        score: th.Tensor | float
        if alpha is None:
            per_node = self.node_alpha(positions, features)
            score = self.constant_score if self.constant_score is not None else per_node.unsqueeze(-1)
        else:
            check_alpha(alpha, self.constant_score, owner="network")
            if isinstance(alpha, th.Tensor):
                if tuple(alpha.shape) != (batch, n_nodes):
                    raise _shape_error("alpha", alpha, f"(batch={batch}, nodes={n_nodes})")
                per_node = alpha.to(positions.dtype)
                score = per_node.unsqueeze(-1)
            else:
                score = float(alpha)
                per_node = positions.new_full((batch, n_nodes), score)
        if network_kernel.applies(self, positions, vectors, features):  # the whole network in one native call
            native = network_kernel.network_forward(
                self, positions, vectors, features, edge_mask, n_neighbours, score, agent_only
            )
            if native is not None:
                return GraphOutput(native[0], native[1], per_node)
        h = self.embedding(features)
        u = positions
        last = len(self.layers) - 1
        for index, layer in enumerate(self.layers):
            n_receivers = 1 if agent_only and index == last else None
            h, u = layer(h, u, vectors, score, edge_mask, n_neighbours, n_receivers)
        return GraphOutput(h, u, per_node)

    def node0_inference(
        self,
        positions: th.Tensor,
        vectors: th.Tensor,
        features: th.Tensor,
        node_mask: th.Tensor | None = None,
        position_bound: float | None = None,
        head: nn.Linear | None = None,
        output_bound: float | None = None,
    ) -> tuple[th.Tensor, th.Tensor] | None:
        """Node 0's output and alpha for a rollout step, without gradients, in one native call
        (:func:`~sb3_penguin.network_kernel.network_inference`): alpha, the network on the
        positions radially squashed to ``position_bound``, and ``head`` on ``h^L_0``, or else
        ``u^L_0`` squashed to ``output_bound`` (``h^L_0`` without final coordinates).

        :return: ``(output, alpha)``, or None where the native call does not apply (then use
            :meth:`forward`).
        """
        if self.check_inputs:
            check_graph_inputs(positions, vectors, features, node_mask, self.n_features, self.n_vectors)
        edge_mask, n_neighbours = edges(positions, node_mask)
        return network_kernel.network_inference(
            self, positions, vectors, features, edge_mask, n_neighbours, position_bound, head, output_bound
        )


def network_config(model_name: str, **overrides: Any) -> dict[str, Any]:
    """The :class:`GraphNetwork` keyword arguments of a named model, with every default filled in.

    :param model_name: a row of :data:`MODEL_CONFIGS` (:data:`sb3_penguin.registry.NETWORK_MODELS`).
    :param overrides: keyword arguments of :class:`GraphNetwork` over the model's row; a None
        keeps the model's value.
    :return: the row with ``hidden_dim``, ``n_layers``, ``coordinate_update`` and ``edge_mlp`` filled in, and the
        overrides applied.
    """
    if model_name not in MODEL_CONFIGS:
        raise ValueError(f"unknown model {model_name!r}; valid models are {sorted(MODEL_CONFIGS)}")
    return {
        "hidden_dim": DEFAULT_HIDDEN_DIM,
        "n_layers": DEFAULT_N_LAYERS,
        "coordinate_update": DEFAULT_COORDINATE_UPDATE,
        "edge_mlp": DEFAULT_EDGE_MLP,
        **MODEL_CONFIGS[model_name],
        **{key: value for key, value in overrides.items() if value is not None},
    }


def build_network(model_name: str, n_features: int, n_vectors: int = 1, **kwargs: Any) -> GraphNetwork:
    """Build the :class:`GraphNetwork` of a named model (a row of :data:`MODEL_CONFIGS`).

    :param model_name: a row of :data:`MODEL_CONFIGS`.
    :param n_features: invariant features per node.
    :param n_vectors: extra vector channels per node.
    :param kwargs: :class:`GraphNetwork` arguments over the model's row (see :func:`network_config`).
    """
    return GraphNetwork(n_features, n_vectors, **network_config(model_name, **kwargs))
