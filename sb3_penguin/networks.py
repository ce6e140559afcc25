"""Graph networks: an embedding, a stack of :class:`PartiallyEquivariantLayer` and the symmetry score.

The four models of the paper are rows of :data:`MODEL_CONFIGS`; everything else (policies, YAML
files, the reproduction grid) reads that one table.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import torch as th
from torch import nn

from sb3_penguin.layers import (
    COORDINATE_UPDATES,
    CoordinateUpdate,
    EquivarianceEstimator,
    PartiallyEquivariantLayer,
)

#: ``fn(positions (B, N, 2), features (B, N, F)) -> alpha (B, N)`` with values in [0, 1].
SymmetryScoreFn = Callable[[th.Tensor, th.Tensor], th.Tensor]
#: ``"learned"`` (the Equivariance Estimator), a constant in [0, 1], or a :data:`SymmetryScoreFn`.
SymmetryScore = str | float | SymmetryScoreFn

#: The paper's models as settings of one layer.
MODEL_CONFIGS: dict[str, dict] = {
    "penguin": {"symmetry_score": "learned", "coordinate_update": "e2gn2"},
    "e2gn2": {"symmetry_score": 1.0, "coordinate_update": "e2gn2"},
    "egnn": {"symmetry_score": 1.0, "coordinate_update": "egnn"},
    "gnn": {"symmetry_score": 0.0, "coordinate_update": "e2gn2"},
}

DEFAULT_HIDDEN_DIM = 32
DEFAULT_N_LAYERS = 2


class GraphOutput(NamedTuple):
    """Per-node outputs of a :class:`GraphNetwork`.

    :param h: invariant embeddings ``h^L``, ``(B, N, H)``.
    :param u: coordinate embeddings ``u^L``, ``(B, N, 2)`` (None if coordinates were not computed).
    :param symmetry_score: alpha per node, ``(B, N)``.
    """

    h: th.Tensor
    u: th.Tensor | None
    symmetry_score: th.Tensor


def _shape_error(name: str, tensor: th.Tensor, expected: str) -> ValueError:
    return ValueError(f"{name} has shape {tuple(tensor.shape)}, expected {expected}")


def check_graph_inputs(
    positions: th.Tensor,
    vectors: th.Tensor,
    features: th.Tensor,
    mask: th.Tensor | None,
    n_features: int,
    n_vectors: int,
) -> None:
    """Raise a ValueError that names the tensor, its shape and the shape expected."""
    if positions.dim() != 3 or positions.shape[-1] != 2:
        raise _shape_error("positions", positions, "(batch, nodes, 2)")
    batch, nodes = positions.shape[:2]
    expected = {
        "vectors": (vectors, (batch, nodes, n_vectors, 2), f"(batch={batch}, nodes={nodes}, {n_vectors}, 2)"),
        "features": (features, (batch, nodes, n_features), f"(batch={batch}, nodes={nodes}, {n_features})"),
    }
    if mask is not None:
        expected["mask"] = (mask, (batch, nodes), f"(batch={batch}, nodes={nodes})")
    for name, (tensor, shape, text) in expected.items():
        if tuple(tensor.shape) != shape:
            raise _shape_error(name, tensor, text)
    for name, tensor in (("positions", positions), ("vectors", vectors), ("features", features)):
        if not th.isfinite(tensor).all():
            raise ValueError(f"{name} (shape {tuple(tensor.shape)}) contains NaN or infinite values")


class GraphNetwork(nn.Module):
    """A stack of partially equivariant layers with a shared per-node symmetry score.

    ``h^0 = Linear(features)``, ``u^0 = positions``; alpha is computed once from the inputs and
    used by every layer.

    :param n_features: number of invariant node features ``F``.
    :param n_vectors: number of extra vector channels ``V`` (velocity, heading...).
    :param hidden_dim: width of ``h`` and of every MLP (paper: 32).
    :param n_layers: number of message-passing layers (default 2).
    :param symmetry_score: alpha. ``"learned"`` uses the Equivariance Estimator (PEnGUiN); a
        float in [0, 1] is a constant (1: E2GN2/EGNN, 0: GNN); a callable
        ``fn(positions, features) -> (B, N)`` is a hand-designed alpha.
    :param coordinate_update: ``"e2gn2"`` or ``"egnn"`` (see :class:`PartiallyEquivariantLayer`).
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
        coordinate_update: CoordinateUpdate = "e2gn2",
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
        self.check_inputs = check_inputs
        self.estimator: EquivarianceEstimator | None = None
        self.score_fn: SymmetryScoreFn | None = None
        self.constant_score: float | None = None
        if isinstance(symmetry_score, str):
            if symmetry_score != "learned":
                raise ValueError(
                    f"symmetry_score must be 'learned', a float in [0, 1] or a callable, got {symmetry_score!r}"
                )
            self.estimator = EquivarianceEstimator(n_features, hidden_dim)
        elif callable(symmetry_score):
            self.score_fn = symmetry_score
        elif isinstance(symmetry_score, (int, float)) and not isinstance(symmetry_score, bool):
            if not 0.0 <= float(symmetry_score) <= 1.0:
                raise ValueError(f"a constant symmetry_score must lie in [0, 1], got {symmetry_score}")
            self.constant_score = float(symmetry_score)
        else:
            raise ValueError(
                f"symmetry_score must be 'learned', a float in [0, 1] or a callable, got {symmetry_score!r}"
            )
        equivariant = self.constant_score != 0.0
        non_equivariant = self.constant_score != 1.0
        self.embedding = nn.Linear(n_features, hidden_dim)
        self.layers = nn.ModuleList(
            PartiallyEquivariantLayer(
                hidden_dim,
                n_vectors,
                equivariant=equivariant,
                non_equivariant=non_equivariant,
                coordinate_update=coordinate_update,
                compute_coordinates=compute_final_coordinates or index < n_layers - 1,
            )
            for index in range(n_layers)
        )

    def symmetry_scores(self, positions: th.Tensor, features: th.Tensor) -> th.Tensor:
        """The symmetry score alpha per node, ``(B, N)``, in [0, 1]."""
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
        return positions.new_full(positions.shape[:2], self.constant_score)

    def forward(
        self,
        positions: th.Tensor,
        vectors: th.Tensor,
        features: th.Tensor,
        mask: th.Tensor | None = None,
        agent_only: bool = False,
    ) -> GraphOutput:
        """Run the network on a batch of dense graphs.

        :param positions: ``(B, N, 2)`` node positions (``u^0``).
        :param vectors: ``(B, N, V, 2)`` extra vector channels.
        :param features: ``(B, N, F)`` invariant node features.
        :param mask: ``(B, N)``, 1 for real nodes and 0 for padding (None: all real).
        :param agent_only: compute the last layer for node 0 only (the observing agent), so
            ``h`` and ``u`` have one node; alpha is still returned for every node.
        """
        if self.check_inputs:
            check_graph_inputs(positions, vectors, features, mask, self.n_features, self.n_vectors)
        batch, n_nodes = positions.shape[:2]
        if mask is None or bool((mask > 0).all()):
            # Complete graph without padding: the layers exclude self-edges without a mask.
            edge_weights = None
            n_senders: th.Tensor | float = float(n_nodes - 1)
        else:
            mask = (mask > 0).to(positions.dtype)
            not_self = 1.0 - th.eye(n_nodes, dtype=positions.dtype, device=positions.device)
            edge_weights = mask.unsqueeze(2) * mask.unsqueeze(1) * not_self
            n_senders = edge_weights.sum(2, keepdim=True)

        alpha = self.symmetry_scores(positions, features)
        score = self.constant_score if self.constant_score is not None else alpha.unsqueeze(-1)
        h = self.embedding(features)
        u = positions
        last = len(self.layers) - 1
        for index, layer in enumerate(self.layers):
            n_receivers = 1 if agent_only and index == last else None
            h, u = layer(h, u, vectors, score, edge_weights, n_senders, n_receivers)
        return GraphOutput(h, u, alpha)


def build_network(model: str, n_features: int, n_vectors: int = 1, **kwargs) -> GraphNetwork:
    """Build the :class:`GraphNetwork` of a named model (``penguin``, ``e2gn2``, ``egnn``, ``gnn``).

    Keyword arguments override the model's row of :data:`MODEL_CONFIGS`.
    """
    if model not in MODEL_CONFIGS:
        raise ValueError(f"unknown model {model!r}; valid models are {sorted(MODEL_CONFIGS)}")
    return GraphNetwork(n_features, n_vectors, **{**MODEL_CONFIGS[model], **kwargs})


def safety_region_score(positions: th.Tensor, features: th.Tensor) -> th.Tensor:
    """The paper's hand-designed alpha: 0 inside the safety region ``x > 0, y > 0``, 1 elsewhere."""
    return 1.0 - ((positions[..., 0] > 0) & (positions[..., 1] > 0)).to(positions.dtype)
