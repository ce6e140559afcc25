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
:data:`sb3_penguin.networks.MODEL_CONFIGS`). The symmetry score alpha the layer is built for
decides which branches exist: a constant 1 builds only the equivariant branch, a constant 0 only
the non-equivariant (GNN) branch, and anything else (a constant strictly between 0 and 1,
``"learned"``, a callable, a tensor) both.

Every MLP is the paper's 2-layer, width-32 ``Linear -> SiLU -> Linear``, except the message MLPs
``phi_m`` and ``phi_n``, which follow the code the models were built on: EGNN's edge MLP
(vgsatorras/egnn, ``E_GCL``) ends in a SiLU, ``Linear -> SiLU -> Linear -> SiLU``. The option
``edge_mlp="affine"`` drops that final SiLU, so that the second Linear can run once per node
instead of once per edge (see :class:`EdgeMLP`). Everything edge-sized (the first Linear's
per-edge sum, its SiLU, the reference form's second Linear and SiLU, the sum over senders and
the gate ``phi_u(m_ij)``) runs in one fused kernel, :func:`sb3_penguin.edge_kernel.edge_messages`,
since on CPU it is memory-bound in PyTorch.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Literal

import torch as th
from torch import nn

from sb3_penguin.edge_kernel import GateWeights, edge_messages

CoordinateUpdate = Literal["e2gn2", "egnn"]
#: The message MLP's form: EGNN's reference edge MLP, or the faster affine message.
EdgeMLPForm = Literal["reference", "affine"]
EDGE_MLPS: tuple[str, ...] = ("reference", "affine")
DEFAULT_EDGE_MLP: EdgeMLPForm = "reference"
COORDINATE_UPDATES: tuple[str, ...] = ("e2gn2", "egnn")
DEFAULT_COORDINATE_UPDATE: CoordinateUpdate = "e2gn2"

#: ``fn(positions (B, N, 2), features (B, N, F)) -> alpha (B, N)`` with values in [0, 1].
SymmetryScoreFn = Callable[[th.Tensor, th.Tensor], th.Tensor]
#: ``"learned"`` (the Equivariance Estimator), a constant in [0, 1], or a :data:`SymmetryScoreFn`.
SymmetryScore = str | float | SymmetryScoreFn

_SCORE_KINDS = "'learned', a float in [0, 1] or a callable"


def constant_symmetry_score(symmetry_score: SymmetryScore | th.Tensor) -> float | None:
    """The constant alpha a symmetry score stands for, or None where alpha varies.

    :param symmetry_score: ``"learned"``, a number in [0, 1], a callable or a tensor (the last
        three vary from node to node, so they give None).
    :return: alpha as a float, or None.
    :raises ValueError: for another string, a number outside [0, 1] or a value of another type.
    """
    if isinstance(symmetry_score, th.Tensor) or callable(symmetry_score):
        return None
    if isinstance(symmetry_score, str):
        if symmetry_score == "learned":
            return None
    elif isinstance(symmetry_score, (int, float)) and not isinstance(symmetry_score, bool):
        if not 0.0 <= float(symmetry_score) <= 1.0:
            raise ValueError(f"a constant symmetry_score must lie in [0, 1], got {symmetry_score}")
        return float(symmetry_score)
    raise ValueError(f"symmetry_score must be {_SCORE_KINDS}, got {symmetry_score!r}")


def check_alpha(alpha: th.Tensor | float, built_for: float | None, owner: str = "layer") -> None:
    """Raise a ValueError where alpha needs a branch that a module built for ``built_for`` lacks.

    A module built for the constant alpha 1 has only the equivariant branch and one built for 0
    only the non-equivariant one, so each runs only at that alpha; any other module has both.

    :param alpha: the symmetry score alpha given at forward time, a float or a tensor.
    :param built_for: the constant alpha the module was built for, None where it varies.
    :param owner: what the message calls the module (``"layer"``, ``"network"``).
    """
    if isinstance(alpha, th.Tensor):
        if built_for not in (0.0, 1.0) or alpha.numel() == 0:
            return
        if bool((alpha == built_for).all()):
            return
        low, high = float(alpha.min()), float(alpha.max())
        given = f"a tensor alpha with values in [{low:g}, {high:g}]"
    else:
        value = float(alpha)
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"alpha must lie in [0, 1], got alpha = {value:g}")
        if built_for not in (0.0, 1.0) or value == built_for:
            return
        given = f"alpha = {value:g}"
    branch = "equivariant" if built_for == 1.0 else "non-equivariant (GNN)"
    constant = 1 if built_for == 1.0 else 0
    raise ValueError(
        f"this {owner} has only the {branch} branch (it was built for symmetry_score={constant}), "
        f"so alpha must be {constant} (the float {float(constant)} or a tensor of {constant}s), "
        f"got {given}; for any other alpha build it with symmetry_score='learned', a callable "
        f"or a float strictly between 0 and 1, which builds both branches"
    )


def mlp(in_dim: int, hidden_dim: int, out_dim: int, final_activation: bool = False) -> nn.Sequential:
    """The paper's 2-layer MLP: ``Linear -> SiLU -> Linear`` (optionally a final SiLU).

    :param in_dim: input size.
    :param hidden_dim: width of the hidden layer.
    :param out_dim: output size.
    :param final_activation: end with a SiLU.
    """
    modules: list[nn.Module] = [nn.Linear(in_dim, hidden_dim), nn.SiLU(), nn.Linear(hidden_dim, out_dim)]
    if final_activation:
        modules.append(nn.SiLU())
    return nn.Sequential(*modules)


class PairwiseLinear(nn.Module):
    """``Linear([x_i, x_j, e_ij])`` for every ordered pair, as per-node terms ``r_i + s_j + e_ij w_e``.

    The weight is stored as one ``nn.Linear(2 * node_dim + edge_dim, out_dim)``, so this is
    exactly the first layer of an edge MLP on the concatenated pair, but it costs two node-sized
    matmuls instead of an edge-sized one; :func:`~sb3_penguin.edge_kernel.edge_messages` adds the
    terms per edge.

    :param node_dim: size of the per-node input ``x``.
    :param edge_dim: size of the per-edge input ``e`` (0 for none, 1 for ``|u_i - u_j|^2``).
    :param out_dim: output size.
    """

    def __init__(self, node_dim: int, edge_dim: int, out_dim: int) -> None:
        super().__init__()
        if edge_dim not in (0, 1):
            raise ValueError(f"PairwiseLinear supports edge_dim 0 or 1, got {edge_dim}")
        self.node_dim = node_dim
        self.edge_dim = edge_dim
        self.linear = nn.Linear(2 * node_dim + edge_dim, out_dim)

    def node_terms(self, receivers: th.Tensor, senders: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """``(r, s)``: ``r_i = W_a x_i + b`` for the receivers, ``s_j = W_b x_j`` for the senders.

        :param receivers: ``(B, R, node_dim)`` receiver inputs ``x_i``.
        :param senders: ``(B, N, node_dim)`` sender inputs ``x_j``.
        """
        d = self.node_dim
        weight = self.linear.weight
        receiver = th.nn.functional.linear(receivers, weight[:, :d], self.linear.bias)
        return receiver, th.nn.functional.linear(senders, weight[:, d : 2 * d])

    @property
    def distance_weight(self) -> th.Tensor | None:
        """``w_e``, the weight column of the edge input ``|u_i - u_j|^2`` (None without one)."""
        return self.linear.weight[:, 2 * self.node_dim] if self.edge_dim else None


class EdgeMLP(nn.Module):
    """The message MLP on every edge, ``phi(x_i, x_j, e_ij)``, summed over senders.

    Two forms (``edge_mlp``):

    - ``"reference"`` (the default): EGNN's edge MLP (vgsatorras/egnn, ``E_GCL.edge_mlp``),
      ``SiLU(W_2 SiLU(W_1 [x_i, x_j, e_ij] + b_1) + b_2)``, its second Linear and final SiLU
      applied per edge (by the kernel, without storing edge-sized tensors);
    - ``"affine"``: ``W_2 SiLU(W_1 [x_i, x_j, e_ij] + b_1) + b_2`` without the final SiLU. Because
      aggregation is a sum and the message is then affine in the hidden layer, ``sum_j phi(x_ij)``
      is computed exactly as ``W_2 sum_j SiLU(W_1 x_ij + b_1) + n_i b_2``: the second Linear runs
      per node, which is faster but a shallower function class.

    The second Linear is ``out`` in the reference form and ``second`` in the affine form, so a
    state dict tells which form it was saved with (:func:`edge_mlp_of_state_dict`).

    :param node_dim: per-node input size.
    :param edge_dim: per-edge input size (0 or 1).
    :param hidden_dim: width of the hidden layer.
    :param out_dim: output (message) size.
    :param edge_mlp: ``"reference"`` or ``"affine"``.
    :param distance_bound: the bound ``c`` of the edge input, which becomes
        ``c^2 tanh(|u_i - u_j|^2 / c^2)`` (:func:`~sb3_penguin.edge_kernel.distance_feature`);
        None: ``|u_i - u_j|^2``.
    """

    def __init__(
        self,
        node_dim: int,
        edge_dim: int,
        hidden_dim: int,
        out_dim: int,
        edge_mlp: EdgeMLPForm = "reference",
        distance_bound: float | None = None,
    ) -> None:
        super().__init__()
        if edge_mlp not in EDGE_MLPS:
            raise ValueError(f"edge_mlp must be one of {EDGE_MLPS}, got {edge_mlp!r}")
        self.edge_mlp = edge_mlp
        self.distance_bound = distance_bound
        self.first = PairwiseLinear(node_dim, edge_dim, hidden_dim)
        if edge_mlp == "reference":
            self.out = nn.Linear(hidden_dim, out_dim)
        else:
            self.second = nn.Linear(hidden_dim, out_dim)

    def summed_messages(
        self,
        receivers: th.Tensor,
        senders: th.Tensor,
        n_neighbours: th.Tensor | float,
        positions: th.Tensor | None = None,
        edge_mask: th.Tensor | None = None,
        gate: tuple[nn.Linear, nn.Linear] | None = None,
    ) -> tuple[th.Tensor, th.Tensor | None]:
        """``sum_j w_ij phi(x_ij)`` and, with a gate, ``sum_j w_ij (u_i - u_j) gate(phi(x_ij))``.

        :param receivers: ``(B, R, node_dim)`` receiver inputs ``x_i``.
        :param senders: ``(B, N, node_dim)`` sender inputs ``x_j``.
        :param n_neighbours: ``sum_j w_ij``, the real neighbours of each receiver, ``(B, R, 1)``,
            or one number for all.
        :param positions: ``(B, N, 2)`` coordinates ``u`` (for ``|u_i - u_j|^2`` and the gate).
        :param edge_mask: ``(B, R, N)`` edge mask ``w_ij``, or None for a complete graph.
        :param gate: ``(linear, out)``, the gate ``out(SiLU(linear(phi(x_ij))))`` to one scalar.
        :return: ``(messages (B, R, out_dim), pair (B, R, 2) or None)``.
        """
        r, s = self.first.node_terms(receivers, senders)
        common: dict[str, Any] = {  # keyword arguments of both calls below
            "positions": positions,
            "distance_weight": self.first.distance_weight,
            "edge_mask": edge_mask,
            "distance_bound": self.distance_bound,
        }
        if self.edge_mlp == "reference":
            weights = None if gate is None else GateWeights(gate[0].weight, gate[0].bias, gate[1].weight[0])
            return edge_messages(
                r, s, **common, gate=weights, message_weight=self.out.weight, message_bias=self.out.bias
            )
        weights = None
        if gate is not None:  # the gate's first Linear folded through W_2
            weights = GateWeights(
                gate[0].weight @ self.second.weight,
                gate[0].weight @ self.second.bias + gate[0].bias,
                gate[1].weight[0],
            )
        summed, pair = edge_messages(r, s, **common, gate=weights)
        if isinstance(n_neighbours, float):
            return th.nn.functional.linear(summed, self.second.weight, n_neighbours * self.second.bias), pair
        return th.nn.functional.linear(summed, self.second.weight) + n_neighbours * self.second.bias, pair


def edge_mlp_of_state_dict(state_dict: Mapping[str, th.Tensor]) -> EdgeMLPForm | None:
    """The edge MLP form a state dict of these layers was saved with, or None if it has none.

    The per-edge second Linear of the message and node MLPs is ``out`` in the reference form and
    ``second`` in the affine one.
    """
    names = {key.rsplit(".", 2)[-2] for key in state_dict if ".phi_m." in key or ".phi_n." in key}
    if "out" in names:
        return "reference"
    return "affine" if "second" in names else None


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
        """alpha per node.

        :param features: ``(B, N, F)`` input node features ``h^0``.
        :param positions: ``(B, N, 2)`` input positions ``x^0``.
        :return: alpha of shape ``(B, N)``.
        """
        logits = self.net(th.cat([features, positions], dim=-1)).squeeze(-1)
        return self.eps + (1.0 - 2.0 * self.eps) * th.sigmoid(logits)


class PartiallyEquivariantLayer(nn.Module):
    """One PEnGUiN message-passing layer on dense, batched, complete graphs without self-edges.

    The symmetry score alpha (the paper's symbol) the layer is built for decides its branches:
    the equivariant one (``phi_m``, ``phi_u``, ``phi_e``, ``phi_v``) exists unless alpha is the
    constant 0, the non-equivariant one (``phi_n`` and the ``u^p`` output of ``phi_h``) unless
    it is the constant 1. At forward time a layer with one branch accepts only the alpha it was
    built for (:func:`check_alpha`).

    :param hidden_dim: size of the invariant node embedding ``h``.
    :param n_vectors: number of extra equivariant vector channels ``v`` (velocity, heading).
    :param symmetry_score: the alpha the layer is built for: ``1.0`` (E2GN2, EGNN), ``0.0``
        (GNN), or anything else it may be given at forward time (``"learned"``, a float
        strictly between 0 and 1, a callable, a tensor), which builds both branches.
    :param coordinate_update: the equivariant branch's ``u_{i,eq}``: ``"e2gn2"`` for
        ``u_i phi_e(m_i) + sum_j (u_i - u_j) phi_u(m_ij)``, or ``"egnn"`` for Satorras et al.'s
        ``u_i + 1/(n-1) sum_j (u_i - u_j) phi_x(m_ij)``.
    :param message_dim: size of the messages ``m_ij`` and ``n_ij`` (defaults to ``hidden_dim``).
    :param compute_coordinates: whether to compute ``u'`` at all (the value network's last layer
        only needs ``h``).
    :param edge_mlp: the form of ``phi_m`` and ``phi_n``: ``"reference"`` (EGNN's, ending in a
        SiLU) or ``"affine"`` (see :class:`EdgeMLP`).
    :param distance_bound: ``phi_m`` reads ``c^2 tanh(|u_i - u_j|^2 / c^2)`` instead of
        ``|u_i - u_j|^2`` for this ``c``, so that the invariant stream stays bounded however far
        apart the nodes are (exactly invariant); None: the paper's ``|u_i - u_j|^2``.
    """

    def __init__(
        self,
        hidden_dim: int = 32,
        n_vectors: int = 1,
        symmetry_score: SymmetryScore | th.Tensor = "learned",
        coordinate_update: CoordinateUpdate = DEFAULT_COORDINATE_UPDATE,
        message_dim: int | None = None,
        compute_coordinates: bool = True,
        edge_mlp: EdgeMLPForm = DEFAULT_EDGE_MLP,
        distance_bound: float | None = None,
    ) -> None:
        super().__init__()
        if coordinate_update not in COORDINATE_UPDATES:
            raise ValueError(
                f"coordinate_update must be one of {COORDINATE_UPDATES}, got {coordinate_update!r}"
            )
        message_dim = message_dim or hidden_dim
        self.hidden_dim = hidden_dim
        self.n_vectors = n_vectors
        #: the constant alpha the layer is built for (None where alpha varies)
        self.constant_score = constant_symmetry_score(symmetry_score)
        self.coordinate_update = coordinate_update
        self.edge_mlp = edge_mlp
        self.compute_coordinates = compute_coordinates
        if self.has_equivariant_branch:
            # phi_m over [h_i, h_j, |u_i - u_j|^2], as in EGNN's edge MLP.
            self.phi_m = EdgeMLP(hidden_dim, 1, hidden_dim, message_dim, edge_mlp, distance_bound)
            if compute_coordinates:
                # phi_u's first Linear and its SiLU act per edge; the last maps to one scalar.
                self.phi_u_in = nn.Linear(message_dim, hidden_dim)
                self.phi_u_out = nn.Linear(hidden_dim, 1, bias=False)
                # EGNN's small final init keeps early coordinate updates from exploding.
                nn.init.xavier_uniform_(self.phi_u_out.weight, gain=0.001)
                self.phi_e = mlp(message_dim, hidden_dim, 1) if coordinate_update == "e2gn2" else None
                self.phi_v = mlp(hidden_dim, hidden_dim, n_vectors) if n_vectors else None
        if self.has_non_equivariant_branch:
            # phi_n sees raw coordinates and vector channels: [h_i, u_i, v_i] and [h_j, u_j, v_j].
            self.phi_n = EdgeMLP(hidden_dim + 2 + 2 * n_vectors, 0, hidden_dim, message_dim, edge_mlp)
        # phi_h: R^{h+m} -> R^{h+n}; its final Linear is kept as two row blocks (h and u^p).
        self.phi_h_in = nn.Sequential(nn.Linear(hidden_dim + message_dim, hidden_dim), nn.SiLU())
        self.phi_h_node = nn.Linear(hidden_dim, hidden_dim)
        if self.has_non_equivariant_branch and compute_coordinates:
            self.phi_h_coord = nn.Linear(hidden_dim, 2)

    @property
    def has_equivariant_branch(self) -> bool:
        """Whether the layer has the equivariant branch (it was not built for alpha = 0)."""
        return self.constant_score != 0.0

    @property
    def has_non_equivariant_branch(self) -> bool:
        """Whether the layer has the non-equivariant branch (it was not built for alpha = 1)."""
        return self.constant_score != 1.0

    def branches(self, alpha: th.Tensor | float) -> tuple[bool, bool]:
        """``(equivariant, non-equivariant)``: which branches a forward at this alpha runs.

        A branch runs where the layer has it, unless alpha is the float that weights it by zero
        (1 for the non-equivariant branch, 0 for the equivariant one).
        """
        constant = not isinstance(alpha, th.Tensor)
        return (
            self.has_equivariant_branch and not (constant and float(alpha) == 0.0),
            self.has_non_equivariant_branch and not (constant and float(alpha) == 1.0),
        )

    def forward(
        self,
        h: th.Tensor,
        u: th.Tensor,
        vectors: th.Tensor,
        alpha: th.Tensor | float,
        edge_mask: th.Tensor | None,
        n_neighbours: th.Tensor | float,
        n_receivers: int | None = None,
    ) -> tuple[th.Tensor, th.Tensor | None]:
        """Apply the layer.

        :param h: invariant node embeddings ``(B, N, H)``.
        :param u: coordinate embeddings ``(B, N, 2)``.
        :param vectors: extra vector channels ``(B, N, V, 2)``.
        :param alpha: the symmetry score alpha, ``(B, N, 1)`` or a Python float; a float 0 or 1
            skips the branch it weights by zero.
        :param edge_mask: ``(B, N, N)``, 1 where node j sends to node i (``j != i``, both real);
            None for a complete graph without padding (the fast path).
        :param n_neighbours: ``(B, N, 1)`` number of real neighbours of each node, or one number
            for every node (a complete graph).
        :param n_receivers: update only the first ``R`` nodes (the policy needs only node 0 from
            its last layer); None updates all.
        :return: ``(h', u')`` for the updated nodes; ``u'`` is None when ``compute_coordinates`` is False.
        :raises ValueError: if alpha needs a branch the layer lacks (see :func:`check_alpha`).
        """
        alpha = alpha if isinstance(alpha, th.Tensor) else float(alpha)
        check_alpha(alpha, self.constant_score)
        use_eq, use_neq = self.branches(alpha)
        h_all, u_all, vectors_all = h, u, vectors
        if n_receivers is not None:
            h, u, vectors = h[:, :n_receivers], u[:, :n_receivers], vectors[:, :n_receivers]
            if not isinstance(n_neighbours, float):
                n_neighbours = n_neighbours[:, :n_receivers]
            if edge_mask is not None:
                edge_mask = edge_mask[:, :n_receivers]
            if not isinstance(alpha, float):
                alpha = alpha[:, :n_receivers]

        if use_eq:
            # |u_i - u_j|^2 enters phi_m, and pair = sum_j (u_i - u_j) w_ij phi_u(m_ij), per edge in the kernel.
            gate = (self.phi_u_in, self.phi_u_out) if self.compute_coordinates else None
            message_eq, pair = self.phi_m.summed_messages(
                h, h_all, n_neighbours, positions=u_all, edge_mask=edge_mask, gate=gate
            )
        if use_neq:
            z_all = th.cat([h_all, u_all, vectors_all.flatten(2)], dim=-1)
            z = z_all if n_receivers is None else z_all[:, :n_receivers]
            message_neq, _ = self.phi_n.summed_messages(z, z_all, n_neighbours, edge_mask=edge_mask)
        if use_eq and use_neq:
            message = th.lerp(message_neq, message_eq, alpha)  # alpha m_eq + (1 - alpha) m_neq
        else:
            message = message_eq if use_eq else message_neq

        hidden = self.phi_h_in(th.cat([h, message], dim=-1))
        h_new = h + self.phi_h_node(hidden)
        if not self.compute_coordinates:
            return h_new, None

        if use_eq:
            assert pair is not None  # summed_messages had the gate: compute_coordinates
            if self.coordinate_update == "egnn":
                scale = (
                    max(n_neighbours, 1.0) if isinstance(n_neighbours, float) else n_neighbours.clamp(min=1.0)
                )
                u_eq = u + pair / scale
            else:
                assert self.phi_e is not None  # built for the e2gn2 update
                u_eq = u * self.phi_e(message) + pair
            if self.phi_v is not None:
                u_eq = u_eq + (self.phi_v(h).unsqueeze(-1) * vectors).sum(2)
        if use_neq:
            u_p = self.phi_h_coord(hidden)
        if use_eq and use_neq:
            u_new = th.lerp(u_p, u_eq, alpha)
        else:
            u_new = u_eq if use_eq else u_p
        return h_new, u_new
