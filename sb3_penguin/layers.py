"""The partially equivariant message-passing layer and the Equivariance Estimator.

One layer implements the paper's table "PEnGUiN Update Equations" for layer ``l``:

.. math::

    m_{ij} &= \\phi_m(h_i, h_j, \\|u_i - u_j\\|^2)                 \\quad \\text{(equivariant branch)} \\\\
    n_{ij} &= \\phi_n(h_i, h_j, u_i, u_j)                           \\quad \\text{(non-equivariant branch)} \\\\
    m_i &= \\alpha \\sum_{j \\ne i} m_{ij} + (1 - \\alpha) \\sum_{j \\ne i} n_{ij} \\\\
    u_{i,eq} &= u_i \\phi_e(m_i) + \\sum_{j \\ne i} (u_i - u_j) \\phi_u(m_{ij}) + \\sum_k \\phi_v(h_i)_k v_{ik} \\\\
    h_i', u_i^p &= \\phi_h(h_i, m_i) \\quad \\text{(with a skip connection on } h) \\\\
    u_i' &= \\alpha u_{i,eq} + (1 - \\alpha) u_i^p

E2GN2, EGNN and a plain GNN are configurations of this one layer (see
:data:`sb3_penguin.networks.MODEL_CONFIGS`). Branches whose weight is a constant zero are
neither built nor computed.
"""

from __future__ import annotations

from typing import Literal

import torch as th
from torch import nn

CoordinateUpdate = Literal["e2gn2", "egnn"]
COORDINATE_UPDATES: tuple[str, ...] = ("e2gn2", "egnn")


def mlp(in_dim: int, hidden_dim: int, out_dim: int, final_activation: bool = False) -> nn.Sequential:
    """The paper's 2-layer MLP: ``Linear -> SiLU -> Linear`` (optionally a final SiLU)."""
    modules: list[nn.Module] = [nn.Linear(in_dim, hidden_dim), nn.SiLU(), nn.Linear(hidden_dim, out_dim)]
    if final_activation:
        modules.append(nn.SiLU())
    return nn.Sequential(*modules)


class PairwiseLinear(nn.Module):
    """``Linear([x_i, x_j, e_ij])`` for every ordered pair, computed from per-node terms.

    The weight is stored as one ``nn.Linear(2 * node_dim + edge_dim, out_dim)``, so this is
    exactly the first layer of an edge MLP on the concatenated pair, but it costs two node-sized
    matmuls and a broadcast add instead of an edge-sized matmul.

    :param node_dim: size of the per-node input ``x``.
    :param edge_dim: size of the per-edge input ``e`` (0 for none).
    :param out_dim: output size.
    """

    def __init__(self, node_dim: int, edge_dim: int, out_dim: int) -> None:
        super().__init__()
        self.node_dim = node_dim
        self.edge_dim = edge_dim
        self.linear = nn.Linear(2 * node_dim + edge_dim, out_dim)

    def forward(self, x: th.Tensor, edge: th.Tensor | None = None) -> th.Tensor:
        """:param x: ``(B, N, node_dim)``; :param edge: ``(B, N, N, edge_dim)``; :return: ``(B, N, N, out)``."""
        d = self.node_dim
        weight = self.linear.weight
        receiver = th.nn.functional.linear(x, weight[:, :d], self.linear.bias)
        sender = th.nn.functional.linear(x, weight[:, d : 2 * d])
        out = receiver.unsqueeze(2) + sender.unsqueeze(1)
        if self.edge_dim:
            if edge is None:
                raise ValueError(f"PairwiseLinear expects an edge tensor with {self.edge_dim} channels")
            if self.edge_dim == 1:
                out = out + edge * weight[:, 2 * d]
            else:
                out = out + th.nn.functional.linear(edge, weight[:, 2 * d :])
        return out


class EquivarianceEstimator(nn.Module):
    """The Equivariance Estimator (EE): the per-node symmetry score ``alpha = phi_alpha(h_i^0, x_i^0)``.

    An MLP of each node's input features and input position, squashed into the open interval
    (0, 1). The sigmoid is scaled by ``1 - 2 eps`` and shifted by ``eps`` so that alpha stays
    strictly inside (0, 1) even where float32's sigmoid would round to 0 or 1.

    :param n_features: number of invariant input features per node.
    :param hidden_dim: width of the MLP.
    :param position_dim: dimension of the positions (2 here).
    :param eps: margin that keeps alpha away from 0 and 1.
    """

    def __init__(
        self, n_features: int, hidden_dim: int = 32, position_dim: int = 2, eps: float = 1e-6
    ) -> None:
        super().__init__()
        self.eps = eps
        self.net = mlp(n_features + position_dim, hidden_dim, 1)

    def forward(self, features: th.Tensor, positions: th.Tensor) -> th.Tensor:
        """:return: alpha of shape ``(B, N)``."""
        logits = self.net(th.cat([features, positions], dim=-1)).squeeze(-1)
        return self.eps + (1.0 - 2.0 * self.eps) * th.sigmoid(logits)


class PartiallyEquivariantLayer(nn.Module):
    """One PEnGUiN message-passing layer on dense, batched, complete graphs without self-edges.

    :param hidden_dim: size of the invariant node embedding ``h``.
    :param n_vectors: number of extra equivariant vector channels ``v`` (velocity, heading).
    :param equivariant: build the equivariant branch (``phi_m``, ``phi_u``, ``phi_e``, ``phi_v``).
        False for a constant symmetry score of 0.
    :param non_equivariant: build the non-equivariant branch (``phi_n`` and the ``u^p`` output of
        ``phi_h``). False for a constant symmetry score of 1.
    :param coordinate_update: ``"e2gn2"`` for ``u_i phi_e(m_i) + sum_j (u_i - u_j) phi_u(m_ij)``,
        or ``"egnn"`` for Satorras et al.'s ``u_i + 1/(n-1) sum_j (u_i - u_j) phi_x(m_ij)``.
    :param message_dim: size of the messages ``m_ij`` and ``n_ij`` (defaults to ``hidden_dim``).
    :param compute_coordinates: whether to compute ``u'`` at all (the value network's last layer
        only needs ``h``).
    """

    def __init__(
        self,
        hidden_dim: int = 32,
        n_vectors: int = 1,
        equivariant: bool = True,
        non_equivariant: bool = True,
        coordinate_update: CoordinateUpdate = "e2gn2",
        message_dim: int | None = None,
        compute_coordinates: bool = True,
    ) -> None:
        super().__init__()
        if not (equivariant or non_equivariant):
            raise ValueError("a layer needs at least one branch: equivariant or non_equivariant")
        if coordinate_update not in COORDINATE_UPDATES:
            raise ValueError(
                f"coordinate_update must be one of {COORDINATE_UPDATES}, got {coordinate_update!r}"
            )
        message_dim = message_dim or hidden_dim
        self.hidden_dim = hidden_dim
        self.n_vectors = n_vectors
        self.equivariant = equivariant
        self.non_equivariant = non_equivariant
        self.coordinate_update = coordinate_update
        self.compute_coordinates = compute_coordinates
        if equivariant:
            # phi_m: first Linear over [h_i, h_j, |u_i - u_j|^2], as in EGNN's edge_mlp.
            self.phi_m_in = PairwiseLinear(hidden_dim, 1, hidden_dim)
            self.phi_m_out = nn.Sequential(nn.SiLU(), nn.Linear(hidden_dim, message_dim), nn.SiLU())
            if compute_coordinates:
                self.phi_u = mlp(message_dim, hidden_dim, 1)
                # EGNN's small final init keeps early coordinate updates from exploding.
                nn.init.xavier_uniform_(self.phi_u[-1].weight, gain=0.001)
                self.phi_e = mlp(message_dim, hidden_dim, 1) if coordinate_update == "e2gn2" else None
                self.phi_v = mlp(hidden_dim, hidden_dim, n_vectors) if n_vectors else None
        if non_equivariant:
            # phi_n sees raw coordinates and vector channels: [h_i, u_i, v_i] and [h_j, u_j, v_j].
            self.phi_n_in = PairwiseLinear(hidden_dim + 2 + 2 * n_vectors, 0, hidden_dim)
            self.phi_n_out = nn.Sequential(nn.SiLU(), nn.Linear(hidden_dim, message_dim), nn.SiLU())
        # phi_h: R^{h+m} -> R^{h+n}; its final Linear is kept as two row blocks (h and u^p).
        self.phi_h_in = nn.Sequential(nn.Linear(hidden_dim + message_dim, hidden_dim), nn.SiLU())
        self.phi_h_node = nn.Linear(hidden_dim, hidden_dim)
        if non_equivariant and compute_coordinates:
            self.phi_h_coord = nn.Linear(hidden_dim, 2)

    def forward(
        self,
        h: th.Tensor,
        u: th.Tensor,
        vectors: th.Tensor,
        symmetry_score: th.Tensor | float,
        edge_mask: th.Tensor,
        n_neighbours: th.Tensor | None = None,
    ) -> tuple[th.Tensor, th.Tensor | None]:
        """Apply the layer.

        :param h: invariant node embeddings ``(B, N, H)``.
        :param u: coordinate embeddings ``(B, N, 2)``.
        :param vectors: extra vector channels ``(B, N, V, 2)``.
        :param symmetry_score: alpha, ``(B, N, 1)`` or a Python float.
        :param edge_mask: ``(B, N, N, 1)``, 1 where node j sends to node i (``j != i``, both real).
        :param n_neighbours: ``(B, N, 1)`` number of real neighbours (for EGNN's mean).
        :return: ``(h', u')``; ``u'`` is None when ``compute_coordinates`` is False.
        """
        alpha = symmetry_score
        use_eq = self.equivariant and not (isinstance(alpha, float) and alpha == 0.0)
        use_neq = self.non_equivariant and not (isinstance(alpha, float) and alpha == 1.0)

        if use_eq:
            diff = u.unsqueeze(2) - u.unsqueeze(1)
            dist2 = (diff * diff).sum(-1, keepdim=True)
            m_ij = self.phi_m_out(self.phi_m_in(h, dist2)) * edge_mask
            message_eq = m_ij.sum(2)
        if use_neq:
            z = th.cat([h, u, vectors.flatten(2)], dim=-1)
            n_ij = self.phi_n_out(self.phi_n_in(z)) * edge_mask
            message_neq = n_ij.sum(2)

        if use_eq and use_neq:
            message = alpha * message_eq + (1.0 - alpha) * message_neq
        else:
            message = message_eq if use_eq else message_neq

        hidden = self.phi_h_in(th.cat([h, message], dim=-1))
        h_new = h + self.phi_h_node(hidden)
        if not self.compute_coordinates:
            return h_new, None

        if use_eq:
            pair = (diff * (self.phi_u(m_ij) * edge_mask)).sum(2)
            if self.coordinate_update == "egnn":
                u_eq = u + pair / n_neighbours.clamp(min=1.0)
            else:
                u_eq = u * self.phi_e(message) + pair
            if self.phi_v is not None:
                u_eq = u_eq + (self.phi_v(h).unsqueeze(-1) * vectors).sum(2)
        if use_neq:
            u_p = self.phi_h_coord(hidden)
        if use_eq and use_neq:
            u_new = alpha * u_eq + (1.0 - alpha) * u_p
        else:
            u_new = u_eq if use_eq else u_p
        return h_new, u_new
