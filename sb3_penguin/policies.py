"""Stable-Baselines3 policies and a features extractor built on :class:`GraphNetwork`.

Following the paper's appendix (and E2GN2), the policy and the value function are separate
graph networks. The value is a Linear of the observing agent's (node 0) final invariant
embedding ``h^L_0``. For 2-D Box actions the Gaussian mean *is* node 0's coordinate output
``u^L_0`` (no Linear in between) and the standard deviation is one learned value shared by both
axes, so for E2GN2 and EGNN the whole action distribution is O(2)-equivariant. Other action
spaces (Discrete, Box steering) read an invariant head on ``h^L_0``.
"""

from __future__ import annotations

import inspect
from typing import Any, Literal

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from penguin_envs.graph import FEATURES, MASK, POSITIONS, VECTORS, check_graph_space
from sb3_penguin.layers import CoordinateUpdate
from sb3_penguin.networks import (
    DEFAULT_HIDDEN_DIM,
    DEFAULT_N_LAYERS,
    GraphNetwork,
    SymmetryScore,
    check_graph_inputs,
    network_config,
)

ActionHead = Literal["auto", "equivariant", "invariant"]
ACTION_HEADS = ("auto", "equivariant", "invariant")


def _graph_inputs(obs: dict[str, th.Tensor]) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
    return obs[POSITIONS], obs[VECTORS], obs[FEATURES], obs[MASK]


class GraphInputExtractor(BaseFeaturesExtractor):
    """Passes the (preprocessed) graph observation dict through unchanged.

    The graph networks live in the policy's ``mlp_extractor`` so that the policy and the value
    function can be separate networks, as the paper prescribes.
    """

    def __init__(self, observation_space: spaces.Dict) -> None:
        check_graph_space(observation_space)
        super().__init__(observation_space, features_dim=1)

    def forward(self, observations: dict[str, th.Tensor]) -> dict[str, th.Tensor]:
        """The graph dict itself.

        :param observations: the graph observation dict.
        """
        return observations


class GraphActorCriticNetworks(nn.Module):
    """The policy and value :class:`GraphNetwork` pair, in SB3's ``mlp_extractor`` role.

    :param n_features: invariant features per node.
    :param n_vectors: extra vector channels per node.
    :param network_kwargs: keyword arguments of both :class:`GraphNetwork`.
    :param equivariant_actions: the actor's latent is ``u^L_0`` (2-D) instead of ``h^L_0``.
    """

    def __init__(
        self, n_features: int, n_vectors: int, network_kwargs: dict[str, Any], equivariant_actions: bool
    ) -> None:
        super().__init__()
        self.equivariant_actions = equivariant_actions
        self.n_features, self.n_vectors = n_features, n_vectors
        # Both networks read the same observation, so it is validated once per call, here.
        network_kwargs = {**network_kwargs, "check_inputs": False}
        self.policy_net = GraphNetwork(
            n_features, n_vectors, compute_final_coordinates=equivariant_actions, **network_kwargs
        )
        self.value_net = GraphNetwork(
            n_features, n_vectors, compute_final_coordinates=False, **network_kwargs
        )
        hidden_dim = network_kwargs["hidden_dim"]
        self.latent_dim_pi = 2 if equivariant_actions else hidden_dim
        self.latent_dim_vf = hidden_dim

    def _inputs(self, obs: dict[str, th.Tensor]) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        inputs = _graph_inputs(obs)
        check_graph_inputs(*inputs, self.n_features, self.n_vectors)
        return inputs

    def forward(self, obs: dict[str, th.Tensor]) -> tuple[th.Tensor, th.Tensor]:
        """``(latent_pi, latent_vf)``.

        :param obs: the graph observation dict.
        """
        inputs = self._inputs(obs)
        return self._actor(inputs), self._critic(inputs)

    def forward_actor(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        """Node 0's ``u^L`` (equivariant actions) or ``h^L`` (invariant actions), ``(B, latent_dim_pi)``.

        :param obs: the graph observation dict.
        """
        return self._actor(self._inputs(obs))

    def forward_critic(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        """Node 0's ``h^L`` of the value network, ``(B, hidden_dim)``.

        :param obs: the graph observation dict.
        """
        return self._critic(self._inputs(obs))

    def _actor(self, inputs: tuple[th.Tensor, ...]) -> th.Tensor:
        out = self.policy_net(*inputs, agent_only=True)
        return out.u[:, 0] if self.equivariant_actions else out.h[:, 0]

    def _critic(self, inputs: tuple[th.Tensor, ...]) -> th.Tensor:
        return self.value_net(*inputs, agent_only=True).h[:, 0]


class GraphActorCriticPolicy(ActorCriticPolicy):
    """Actor-critic policy with separate graph networks for the policy and the value function.

    Use through the named subclasses (``PenguinPolicy``, ``E2GN2Policy``, ``EGNNPolicy``,
    ``GNNPolicy``) or their string aliases, e.g. ``PPO("PenguinPolicy", env)``. The observation
    space must be a graph Dict (:mod:`penguin_envs.graph`).

    :param model: ``"penguin"``, ``"e2gn2"``, ``"egnn"`` or ``"gnn"`` (a row of
        :data:`~sb3_penguin.networks.MODEL_CONFIGS`).
    :param n_layers: message-passing layers per network (default 2).
    :param hidden_dim: width of ``h`` and of every MLP (paper: 32).
    :param symmetry_score: override the model's alpha: ``"learned"``, a float in [0, 1], or a
        callable ``fn(positions, features) -> (B, N)``; it decides which branches are built, so
        ``symmetry_score=1.0`` on PenguinPolicy builds E2GN2.
    :param coordinate_update: override the model's coordinate update, ``"e2gn2"`` or ``"egnn"``.
    :param action_head: ``"equivariant"`` (mean = ``u^L_0``, isotropic std; 2-D Box only),
        ``"invariant"`` (a Linear head on ``h^L_0``), or ``"auto"`` (equivariant for 2-D Box).
    :param ortho_init: SB3's orthogonal re-initialisation; off by default because it would
        overwrite EGNN's small coordinate-MLP initialisation.
    :param kwargs: the remaining :class:`ActorCriticPolicy` arguments (``log_std_init``,
        ``optimizer_class``...). ``net_arch`` and ``features_extractor_class`` do not apply.
        Optimizers that take ``foreach`` (Adam, the default) get ``foreach=True`` unless
        ``optimizer_kwargs`` says otherwise.
    """

    default_model = "penguin"

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        model: str | None = None,
        n_layers: int = DEFAULT_N_LAYERS,
        hidden_dim: int = DEFAULT_HIDDEN_DIM,
        symmetry_score: SymmetryScore | None = None,
        coordinate_update: CoordinateUpdate | None = None,
        action_head: ActionHead = "auto",
        ortho_init: bool = False,
        **kwargs: Any,
    ) -> None:
        self.n_nodes, self.n_features, self.n_vectors = check_graph_space(observation_space)
        if action_head not in ACTION_HEADS:
            raise ValueError(f"action_head must be one of {ACTION_HEADS}, got {action_head!r}")
        is_planar_box = isinstance(action_space, spaces.Box) and action_space.shape == (2,)
        if action_head == "equivariant" and not is_planar_box:
            raise ValueError(
                f"action_head='equivariant' needs a Box action space of shape (2,), got {action_space}; "
                "use action_head='invariant'"
            )
        self.action_head = "equivariant" if action_head == "auto" and is_planar_box else action_head
        if self.action_head == "auto":
            self.action_head = "invariant"
        for unsupported in ("net_arch", "features_extractor_class", "use_sde"):
            if kwargs.get(unsupported):
                raise ValueError(
                    f"{type(self).__name__} does not support {unsupported}={kwargs[unsupported]!r}"
                )
        kwargs.pop("net_arch", None)
        optimizer_class = kwargs.get("optimizer_class", th.optim.Adam)
        if "foreach" in inspect.signature(optimizer_class).parameters:
            # The multi-tensor step is the same update in a few kernels instead of ~10 per
            # parameter tensor; torch turns it on by default only on GPUs.
            kwargs["optimizer_kwargs"] = {"foreach": True, **(kwargs.get("optimizer_kwargs") or {})}
        self.model = model or self.default_model
        self.network_kwargs = network_config(
            self.model,
            n_layers=n_layers,
            hidden_dim=hidden_dim,
            symmetry_score=symmetry_score,
            coordinate_update=coordinate_update,
        )
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            ortho_init=ortho_init,
            features_extractor_class=GraphInputExtractor,
            **kwargs,
        )

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = GraphActorCriticNetworks(
            self.n_features, self.n_vectors, self.network_kwargs, self.action_head == "equivariant"
        )

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        if self.action_head == "equivariant":
            assert isinstance(self.action_dist, DiagGaussianDistribution)
            # Mean straight from u^L_0 and one std for both axes: a Linear or a per-axis std
            # would break the O(2) equivariance of the action distribution.
            self.action_net = nn.Identity()
            self.log_std = nn.Parameter(th.full((1,), float(self.log_std_init)))
            self.optimizer = self.optimizer_class(
                self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
            )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.pop("net_arch", None)
        data.pop("activation_fn", None)
        data.pop("features_extractor_class", None)
        data.pop("features_extractor_kwargs", None)
        data.update(
            model=self.model,
            n_layers=self.network_kwargs["n_layers"],
            hidden_dim=self.network_kwargs["hidden_dim"],
            symmetry_score=self.network_kwargs["symmetry_score"],
            coordinate_update=self.network_kwargs["coordinate_update"],
            action_head=self.action_head,
        )
        return data

    def symmetry_scores(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The policy network's symmetry score alpha per node, ``(batch, nodes)`` or ``(nodes,)``.

        :param obs: a graph observation, single or batched.
        """
        tensors, vectorized = self.obs_to_tensor(obs)
        with th.no_grad():
            alpha = self.mlp_extractor.policy_net.symmetry_scores(tensors[POSITIONS], tensors[FEATURES])
        alpha = alpha.cpu().numpy()
        return alpha if vectorized else alpha[0]


class PenguinPolicy(GraphActorCriticPolicy):
    """PEnGUiN: alpha learned per node by the Equivariance Estimator."""

    default_model = "penguin"


class E2GN2Policy(GraphActorCriticPolicy):
    """E2GN2 (McClellan et al. 2024): alpha = 1, unbiased coordinate update ``u_i phi_e(m_i) + ...``."""

    default_model = "e2gn2"


class EGNNPolicy(GraphActorCriticPolicy):
    """EGNN (Satorras et al. 2021): alpha = 1, coordinate update ``u_i + C sum_j (u_i - u_j) phi_x(m_ij)``."""

    default_model = "egnn"


class GNNPolicy(GraphActorCriticPolicy):
    """A plain GNN: alpha = 0, messages from raw ``(h_i, h_j, u_i, u_j)``."""

    default_model = "gnn"


POLICIES: dict[str, type[GraphActorCriticPolicy]] = {
    "penguin": PenguinPolicy,
    "e2gn2": E2GN2Policy,
    "egnn": EGNNPolicy,
    "gnn": GNNPolicy,
}


class PenguinExtractor(BaseFeaturesExtractor):
    """Invariant agent-node features ``h^L_0`` of a graph network, for any SB3 algorithm.

    ``policy_kwargs=dict(features_extractor_class=PenguinExtractor)`` gives A2C, PPO with any
    action head, or DQN a graph network; its output is O(2)-invariant for E2GN2 and EGNN.

    :param observation_space: a graph Dict observation space.
    :param model: ``"penguin"``, ``"e2gn2"``, ``"egnn"`` or ``"gnn"``.
    :param n_layers: message-passing layers.
    :param hidden_dim: width, which is also ``features_dim``.
    :param symmetry_score: override the model's alpha.
    :param coordinate_update: override the model's coordinate update.
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        model: str = "penguin",
        n_layers: int = DEFAULT_N_LAYERS,
        hidden_dim: int = DEFAULT_HIDDEN_DIM,
        symmetry_score: SymmetryScore | None = None,
        coordinate_update: CoordinateUpdate | None = None,
    ) -> None:
        _, n_features, n_vectors = check_graph_space(observation_space)
        super().__init__(observation_space, features_dim=hidden_dim)
        kwargs = network_config(
            model,
            n_layers=n_layers,
            hidden_dim=hidden_dim,
            symmetry_score=symmetry_score,
            coordinate_update=coordinate_update,
        )
        self.network = GraphNetwork(n_features, n_vectors, compute_final_coordinates=False, **kwargs)

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        """Node 0's final invariant embedding ``h^L_0``, ``(B, hidden_dim)``.

        :param observations: the graph observation dict.
        """
        return self.network(*_graph_inputs(observations), agent_only=True).h[:, 0]


def register_policy_aliases() -> None:
    """Make ``PPO("PenguinPolicy", env)`` (and A2C) work; idempotent."""
    from stable_baselines3 import A2C, PPO

    for algo in (PPO, A2C):
        for policy in POLICIES.values():
            algo.policy_aliases[policy.__name__] = policy
