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
import warnings
from collections.abc import Mapping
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
from sb3_penguin import registry
from sb3_penguin.bounds import BOUND_KEYS, check_bound, radial_squash, resolve_bounds
from sb3_penguin.layers import (
    CoordinateUpdate,
    EdgeMLPForm,
    PartiallyEquivariantLayer,
    constant_symmetry_score,
    edge_mlp_of_state_dict,
)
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


def _model_name(model_name: str | None, model: str | None) -> str | None:
    """The model name given as ``model_name`` or as the deprecated keyword ``model``."""
    if model is None:
        return model_name
    if model_name is not None:
        raise TypeError(
            f"got model_name={model_name!r} and model={model!r}; model is deprecated, pass model_name only"
        )
    # saved policy_kwargs and policy.save() files may hold the keyword model
    warnings.warn("the keyword model is deprecated; use model_name", DeprecationWarning, stacklevel=3)
    return model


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
    :param action_bound: radially squash ``u^L_0`` to norms below this
        (:func:`~sb3_penguin.bounds.radial_squash`); None: no bound. Equivariant actions only.
    :param value_position_bound: the value network reads the positions radially squashed to norms
        below this; None: the positions as observed.
    :param distance_bound: both networks' message MLPs read the bounded distance feature for this
        ``c`` (:class:`GraphNetwork`'s ``distance_bound``); None: the squared distance.

    The three bounds are the module's extra state (``_extra_state`` in its state dict), so that a
    saved model says which bounds it was trained with.
    """

    def __init__(
        self,
        n_features: int,
        n_vectors: int,
        network_kwargs: dict[str, Any],
        equivariant_actions: bool,
        action_bound: float | None = None,
        value_position_bound: float | None = None,
        distance_bound: float | None = None,
    ) -> None:
        super().__init__()
        self.equivariant_actions = equivariant_actions
        self.action_bound = check_bound("action_bound", action_bound)
        self.value_position_bound = check_bound("value_position_bound", value_position_bound)
        if self.action_bound is not None and not equivariant_actions:
            raise ValueError(
                "action_bound squashes the equivariant action mean u^L_0; this policy's actions come from "
                "an invariant head (action_head='invariant'): pass action_bound=None"
            )
        self.n_features, self.n_vectors = n_features, n_vectors
        # Both networks read the same observation, so it is validated once per call, here.
        network_kwargs = {**network_kwargs, "check_inputs": False, "distance_bound": distance_bound}
        self.policy_net = GraphNetwork(
            n_features, n_vectors, compute_final_coordinates=equivariant_actions, **network_kwargs
        )
        self.value_net = GraphNetwork(
            n_features, n_vectors, compute_final_coordinates=False, **network_kwargs
        )
        hidden_dim = network_kwargs["hidden_dim"]
        self.latent_dim_pi = 2 if equivariant_actions else hidden_dim
        self.latent_dim_vf = hidden_dim

    @property
    def bounds(self) -> dict[str, float | None]:
        """The bound of each of :data:`~sb3_penguin.bounds.BOUND_KEYS` (None: unbounded)."""
        return {
            "action_bound": self.action_bound,
            "value_position_bound": self.value_position_bound,
            "distance_bound": self.policy_net.distance_bound,
        }

    def get_extra_state(self) -> dict[str, float | None]:
        """The bounds, saved in the state dict."""
        return self.bounds

    def set_extra_state(self, state: Any) -> None:
        """Apply the bounds of a state dict (:meth:`get_extra_state`).

        :raises ValueError: for a state that is not a dict of exactly the bounds.
        """
        if not isinstance(state, dict) or set(state) != set(BOUND_KEYS):
            raise ValueError(f"the saved bounds must be a dict of {list(BOUND_KEYS)}, got {state!r}")
        if state["action_bound"] is not None and not self.equivariant_actions:
            raise ValueError("the saved action_bound needs the equivariant action head")
        self.action_bound = check_bound("action_bound", state["action_bound"])
        self.value_position_bound = check_bound("value_position_bound", state["value_position_bound"])
        self.policy_net.distance_bound = self.value_net.distance_bound = state["distance_bound"]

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
        if not self.equivariant_actions:
            return out.h[:, 0]
        mean = out.u[:, 0]
        return mean if self.action_bound is None else radial_squash(mean, self.action_bound)

    def rollout_step(
        self, obs: dict[str, th.Tensor], value_head: nn.Linear
    ) -> tuple[th.Tensor, th.Tensor] | None:
        """``(latent_pi, values)`` without gradients, each network with its estimator, bounds and
        head in one native call (:meth:`GraphNetwork.node0_inference`); the value head is
        ``value_head``. None where the native calls do not apply.

        :param obs: the graph observation dict.
        :param value_head: the policy's value head (SB3's ``value_net``).
        """
        inputs = self._inputs(obs)
        actor = self.policy_net.node0_inference(*inputs, output_bound=self.action_bound)
        if actor is None:
            return None
        critic = self.value_net.node0_inference(
            *inputs, position_bound=self.value_position_bound, head=value_head
        )
        return None if critic is None else (actor[0], critic[0])

    def _critic(self, inputs: tuple[th.Tensor, ...]) -> th.Tensor:
        positions, *rest = inputs
        if self.value_position_bound is not None:
            positions = radial_squash(positions, self.value_position_bound)
        return self.value_net(positions, *rest, agent_only=True).h[:, 0]


class GraphActorCriticPolicy(ActorCriticPolicy):
    """Actor-critic policy with separate graph networks for the policy and the value function.

    Use through the named subclasses (``PenguinPolicy``, ``E2GN2Policy``, ``EGNNPolicy``,
    ``GNNPolicy``, and the ablations ``BlendPolicy`` and ``RPPPolicy``) or their string aliases,
    e.g. ``PPO("PenguinPolicy", env)``. The observation space must be a graph Dict
    (:mod:`penguin_envs.graph`).

    :param model_name: a graph model of :mod:`sb3_penguin.registry` (a row of
        :data:`~sb3_penguin.networks.MODEL_CONFIGS`); default: the subclass's
        :attr:`default_model_name`.
    :param n_layers: message-passing layers per network (default 2).
    :param hidden_dim: width of ``h`` and of every MLP (paper: 32).
    :param symmetry_score: override the model's alpha: ``"learned"``, a float in [0, 1], or a
        callable ``fn(positions, features) -> (B, N)``; it decides which branches are built, so
        ``symmetry_score=1.0`` on PenguinPolicy builds E2GN2.
    :param coordinate_update: override the model's coordinate update, ``"e2gn2"`` or ``"egnn"``.
    :param edge_mlp: ``"reference"`` (default: EGNN's edge MLP, ending in a SiLU) or ``"affine"``
        (faster: no final SiLU, so the second Linear runs per node); see :class:`~sb3_penguin.layers.EdgeMLP`.
    :param action_head: ``"equivariant"`` (mean = ``u^L_0``, isotropic std; 2-D Box only),
        ``"invariant"`` (a Linear head on ``h^L_0``), or ``"auto"`` (equivariant for 2-D Box).
    :param bounded: True (the default): in a network with the equivariant branch (every model
        but the GNN, alpha = 0), each of the three bounds below that is not given is
        :data:`~sb3_penguin.bounds.DEFAULT_BOUND` (``action_bound`` only for the equivariant
        action head); the stability screen chose this (docs: training). False: the paper's
        networks, with only the bounds given (so ``bounded=False`` alone is the paper's networks,
        and ``bounded=False, action_bound=3.0`` bounds the action mean only).
    :param action_bound: the bound ``b`` of an equivariant squash of the action mean,
        ``v -> v b tanh(|v| / b) / |v|`` (:func:`~sb3_penguin.bounds.radial_squash`): it keeps the
        direction, so the action distribution stays exactly O(2)-equivariant, and bounds the norm
        by ``b``. Equivariant action head only. None: as ``bounded`` says.
    :param value_position_bound: the value network reads every position radially squashed to a
        norm below this bound (the same squash, about the world origin), so that its output stays
        bounded when the observed geometry grows; exactly O(2)-invariant. None: as ``bounded`` says.
    :param distance_bound: both networks' message MLPs ``phi_m`` read the bounded distance feature
        ``c^2 tanh(|u_i - u_j|^2 / c^2)`` for this ``c`` instead of ``|u_i - u_j|^2``
        (:func:`~sb3_penguin.edge_kernel.distance_feature`), so that the invariant embeddings
        stay bounded and the coordinate outputs grow at most linearly with the observed
        geometry; exactly O(2)-invariant. None: as ``bounded`` says.
    :param estimator_lr_scale: the Equivariance Estimators' learning rate, as a multiple of the
        algorithm's (their own optimizer parameter group, scaled at every optimizer step, so
        SB3's learning-rate schedule still applies); 1: one learning rate for every parameter.
        Only for a learned symmetry score.
    :param ortho_init: SB3's orthogonal re-initialisation; off by default because it would
        overwrite EGNN's small coordinate-MLP initialisation.
    :param model: deprecated; use ``model_name``.
    :param kwargs: the remaining :class:`ActorCriticPolicy` arguments (``log_std_init``,
        ``optimizer_class``...). ``net_arch`` and ``features_extractor_class`` do not apply.
        Optimizers that take ``fused`` (Adam, the default) get ``fused=True``, others that take
        ``foreach`` get ``foreach=True``, unless ``optimizer_kwargs`` names either.
    """

    #: The graph model of :mod:`sb3_penguin.registry` that the policy builds unless given ``model_name``.
    default_model_name = "penguin"
    # SB3 types mlp_extractor as its MlpExtractor, while its custom-policy guide has
    # _build_mlp_extractor set any module with latent_dim_pi/vf and forward_actor/critic
    mlp_extractor: GraphActorCriticNetworks  # type: ignore[assignment]

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        model_name: str | None = None,
        n_layers: int = DEFAULT_N_LAYERS,
        hidden_dim: int = DEFAULT_HIDDEN_DIM,
        symmetry_score: SymmetryScore | None = None,
        coordinate_update: CoordinateUpdate | None = None,
        edge_mlp: EdgeMLPForm | None = None,
        action_head: ActionHead = "auto",
        bounded: bool = True,
        action_bound: float | None = None,
        value_position_bound: float | None = None,
        distance_bound: float | None = None,
        estimator_lr_scale: float = 1.0,
        ortho_init: bool = False,
        model: str | None = None,
        **kwargs: Any,
    ) -> None:
        self.n_nodes, self.n_features, self.n_vectors = check_graph_space(observation_space)
        if not isinstance(bounded, bool):
            raise ValueError(f"bounded must be True or False, got {bounded!r}")
        # The bounds as given: a state dict without saved bounds is resolved from them (load_state_dict).
        self.given_bounds = {
            "action_bound": action_bound,
            "value_position_bound": value_position_bound,
            "distance_bound": distance_bound,
        }
        self.bounded = bounded
        if check_bound("estimator_lr_scale", estimator_lr_scale) is None:
            raise ValueError(f"estimator_lr_scale must be a finite number > 0, got {estimator_lr_scale!r}")
        self.estimator_lr_scale = float(estimator_lr_scale)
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
        optimizer_kwargs = kwargs.get("optimizer_kwargs") or {}
        accepted = inspect.signature(optimizer_class).parameters
        # The fused step is the same update in one kernel for all parameter tensors, instead of
        # ~10 kernels per tensor (or a few with foreach); on the CPU torch defaults to neither.
        for option in ("fused", "foreach"):
            if option in accepted and not {"fused", "foreach"} & set(optimizer_kwargs):
                kwargs["optimizer_kwargs"] = {option: True, **optimizer_kwargs}
                break
        #: The graph model of :mod:`sb3_penguin.registry` that the policy builds.
        self.model_name = _model_name(model_name, model) or self.default_model_name
        self.network_kwargs = network_config(
            self.model_name,
            n_layers=n_layers,
            hidden_dim=hidden_dim,
            symmetry_score=symmetry_score,
            coordinate_update=coordinate_update,
            edge_mlp=edge_mlp,
        )
        if self.estimator_lr_scale != 1.0 and self.network_kwargs["symmetry_score"] != "learned":
            raise ValueError(
                f"estimator_lr_scale={estimator_lr_scale!r} needs an Equivariance Estimator, but "
                f"{self.model_name!r} has symmetry_score={self.network_kwargs['symmetry_score']!r}; "
                "use it with a learned score (PenguinPolicy) or leave it at 1"
            )
        self._lr_schedule = lr_schedule
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            ortho_init=ortho_init,
            features_extractor_class=GraphInputExtractor,
            **kwargs,
        )

    def resolved_bounds(self, bounded: bool | None = None) -> dict[str, float | None]:
        """The bounds this policy builds its networks with (:func:`~sb3_penguin.bounds.resolve_bounds`).

        :param bounded: resolve as if built with this ``bounded`` (default: its own).
        """
        return resolve_bounds(
            self.bounded if bounded is None else bounded,
            self.given_bounds,
            equivariant_actions=self.action_head == "equivariant",
            equivariant_branch=constant_symmetry_score(self.network_kwargs["symmetry_score"]) != 0.0,
        )

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = GraphActorCriticNetworks(
            self.n_features,
            self.n_vectors,
            self.network_kwargs,
            self.action_head == "equivariant",
            **self.resolved_bounds(),
        )

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        if self.action_head == "equivariant":
            assert isinstance(self.action_dist, DiagGaussianDistribution)
            # Mean straight from u^L_0 and one std for both axes: a Linear or a per-axis std
            # would break the O(2) equivariance of the action distribution.
            self.action_net = nn.Identity()
            self.log_std = nn.Parameter(th.full((1,), float(self.log_std_init)))
        # SB3 types optimizer_class as type[Optimizer], whose __init__ has no lr (SB3 ignores it alike)
        self.optimizer = self.optimizer_class(
            self.parameter_groups(),
            lr=lr_schedule(1),  # type: ignore[call-arg]
            **self.optimizer_kwargs,
        )
        if any(group.get("lr_scale", 1.0) != 1.0 for group in self.optimizer.param_groups):
            self.optimizer.register_step_pre_hook(_scale_learning_rates)
            self.optimizer.register_step_post_hook(_unscale_learning_rates)

    def forward(self, obs: th.Tensor, deterministic: bool = False) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """SB3's ``forward`` (actions, values and their log-probabilities). Without gradients (a
        rollout step) each network runs with its Equivariance Estimator, bounds and head in one
        native call where it can (:meth:`GraphActorCriticNetworks.rollout_step`); the
        distribution, sampling and log-probabilities are SB3's.

        :param obs: the graph observation dict.
        :param deterministic: the distribution's mode instead of a sample.
        """
        step = None
        if (
            not th.is_grad_enabled()
            and self.share_features_extractor
            and isinstance(self.value_net, nn.Linear)
        ):
            step = self.mlp_extractor.rollout_step(self.extract_features(obs), self.value_net)  # type: ignore[arg-type]
        if step is None:
            return super().forward(obs, deterministic)
        latent_pi, values = step
        distribution = self._get_action_dist_from_latent(latent_pi)
        actions = distribution.get_actions(deterministic=deterministic)
        log_prob = distribution.log_prob(actions)
        return actions.reshape((-1, *self.action_space.shape)), values, log_prob  # type: ignore[misc]

    def parameter_groups(self) -> list[dict[str, Any]]:
        """The optimizer's parameter groups.

        One group of every parameter, unless ``estimator_lr_scale`` differs from 1: then the
        Equivariance Estimators' parameters form the group ``"estimator"`` with that
        ``lr_scale``, and the rest the group ``"rest"``.
        """
        if self.estimator_lr_scale == 1.0:
            return [{"params": list(self.parameters())}]
        estimators = {
            id(p)
            for network in (self.mlp_extractor.policy_net, self.mlp_extractor.value_net)
            if network.estimator is not None
            for p in network.estimator.parameters()
        }
        return [
            {
                "name": "estimator",
                "params": [p for p in self.parameters() if id(p) in estimators],
                "lr_scale": self.estimator_lr_scale,
            },
            {"name": "rest", "params": [p for p in self.parameters() if id(p) not in estimators]},
        ]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.pop("net_arch", None)
        data.pop("activation_fn", None)
        data.pop("features_extractor_class", None)
        data.pop("features_extractor_kwargs", None)
        data.update(
            model_name=self.model_name,
            n_layers=self.network_kwargs["n_layers"],
            hidden_dim=self.network_kwargs["hidden_dim"],
            symmetry_score=self.network_kwargs["symmetry_score"],
            coordinate_update=self.network_kwargs["coordinate_update"],
            edge_mlp=self.network_kwargs["edge_mlp"],
            action_head=self.action_head,
            # The bounds as built, taken literally on rebuilding.
            bounded=False,
            **self.mlp_extractor.bounds,
            estimator_lr_scale=self.estimator_lr_scale,
        )
        return data

    def load_state_dict(
        self, state_dict: Mapping[str, Any], strict: bool = True, assign: bool = False
    ) -> Any:
        """Load parameters; a state dict of the other edge MLP form rebuilds the networks in it.

        A saved model of the affine form may have no ``edge_mlp`` in its saved ``policy_kwargs``
        (whose default is the reference form); its parameter names say which form it has
        (:func:`~sb3_penguin.layers.edge_mlp_of_state_dict`), and it loads and predicts with that
        form.
        """
        saved = edge_mlp_of_state_dict(state_dict)
        if saved is not None and saved != self.network_kwargs["edge_mlp"]:
            self.network_kwargs["edge_mlp"] = saved
            device = self.device
            self._build(self._lr_schedule)
            self.to(device)
        key = "mlp_extractor._extra_state"
        if key not in state_dict and any(k.startswith("mlp_extractor.") for k in state_dict):
            # A state dict without saved bounds holds the paper's networks with only the bounds given.
            state_dict = {**state_dict, key: self.resolved_bounds(bounded=False)}
        return super().load_state_dict(state_dict, strict=strict, assign=assign)

    def node_alpha(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The policy network's symmetry score alpha per node, ``(batch, nodes)`` or ``(nodes,)``.

        :param obs: a graph observation, single or batched.
        """
        tensors, vectorized = self.obs_to_tensor(obs)
        assert isinstance(tensors, dict)  # obs is a dict
        with th.no_grad():
            alpha = self.mlp_extractor.policy_net.node_alpha(tensors[POSITIONS], tensors[FEATURES])
        values = alpha.cpu().numpy()
        return values if vectorized else values[0]


def _scale_learning_rates(optimizer: th.optim.Optimizer, *_: Any) -> None:
    # SB3 sets every group's lr to the schedule's value before each update; a group's lr_scale
    # applies during the step only, so the schedule's value is what the group holds otherwise.
    for group in optimizer.param_groups:
        group["unscaled_lr"] = group["lr"]
        group["lr"] = group["lr"] * group.get("lr_scale", 1.0)


def _unscale_learning_rates(optimizer: th.optim.Optimizer, *_: Any) -> None:
    for group in optimizer.param_groups:
        group["lr"] = group.pop("unscaled_lr")


class PenguinPolicy(GraphActorCriticPolicy):
    """PEnGUiN: alpha learned per node by the Equivariance Estimator."""

    default_model_name = "penguin"


class E2GN2Policy(GraphActorCriticPolicy):
    """E2GN2 (McClellan et al. 2024): alpha = 1, unbiased coordinate update ``u_i phi_e(m_i) + ...``."""

    default_model_name = "e2gn2"


class EGNNPolicy(GraphActorCriticPolicy):
    """EGNN (Satorras et al. 2021): alpha = 1, coordinate update ``u_i + C sum_j (u_i - u_j) phi_x(m_ij)``."""

    default_model_name = "egnn"


class GNNPolicy(GraphActorCriticPolicy):
    """A plain GNN: alpha = 0, messages from raw ``(h_i, h_j, u_i, u_j)``."""

    default_model_name = "gnn"


class BlendPolicy(GraphActorCriticPolicy):
    """Ablation: both branches mixed at the fixed alpha = 0.5, without an Equivariance Estimator.

    The layer is PEnGUiN's with ``m_i = (sum_j m_ij + sum_j n_ij) / 2`` and
    ``u' = (u_eq + u^p) / 2`` at every node; against :class:`PenguinPolicy` it separates what the
    learned, per-node alpha adds from simply having two branches.
    """

    default_model_name = "blend"


#: The equivariant branch's modules of a :class:`~sb3_penguin.layers.PartiallyEquivariantLayer`:
#: ``m_ij``, the gate ``phi_u``, ``phi_e`` and ``phi_v``.
EQUIVARIANT_MODULES: tuple[str, ...] = ("phi_m", "phi_u_in", "phi_u_out", "phi_e", "phi_v")
#: The non-equivariant branch's modules: ``n_ij`` and ``phi_h``'s coordinate output ``u^p``.
NON_EQUIVARIANT_MODULES: tuple[str, ...] = ("phi_n", "phi_h_coord")
#: The modules both branches share: ``phi_h``'s hidden layer and its ``h`` output.
SHARED_LAYER_MODULES: tuple[str, ...] = ("phi_h_in", "phi_h_node")
#: The branches of :func:`branch_parameters`, in the order of RPPPolicy's parameter groups.
BRANCHES: tuple[str, ...] = ("non_equivariant", "equivariant", "shared")

#: RPP's ``basic_wd``, the L2 coefficient of the non-equivariant branch in RPP's convention (the
#: loss gains ``wd * sum w^2``); see :class:`RPPPolicy`.
RPP_BASIC_WEIGHT_DECAY = 1.0
#: RPP's ``equiv_wd``, the L2 coefficient of the equivariant branch (same convention).
RPP_EQUIV_WEIGHT_DECAY = 1e-4


def branch_parameters(module: nn.Module) -> dict[str, list[tuple[str, nn.Parameter]]]:
    """The named parameters of ``module``, split by the branch of the layer they belong to.

    Parameters inside a :class:`~sb3_penguin.layers.PartiallyEquivariantLayer` go to
    ``"equivariant"`` (:data:`EQUIVARIANT_MODULES`) or ``"non_equivariant"``
    (:data:`NON_EQUIVARIANT_MODULES`); every other parameter (the layers'
    :data:`SHARED_LAYER_MODULES`, the embedding, an estimator, the heads, ``log_std``) goes to
    ``"shared"``.

    :param module: a policy, a :class:`~sb3_penguin.networks.GraphNetwork` or a layer.
    :return: ``{branch: [(name, parameter), ...]}`` for every branch of :data:`BRANCHES`, each
        parameter in exactly one list.
    :raises ValueError: if a layer has a module in no branch (a new module must be assigned one).
    """
    branch_of: dict[int, str] = {}
    for prefix, layer in module.named_modules():
        if not isinstance(layer, PartiallyEquivariantLayer):
            continue
        if any(True for _ in layer.parameters(recurse=False)):
            raise ValueError(f"{prefix or type(layer).__name__} has parameters outside its modules")
        for name, child in layer.named_children():
            if name in EQUIVARIANT_MODULES:
                branch = "equivariant"
            elif name in NON_EQUIVARIANT_MODULES:
                branch = "non_equivariant"
            elif name in SHARED_LAYER_MODULES:
                continue
            else:
                raise ValueError(
                    f"{prefix}.{name} is in no branch: add it to EQUIVARIANT_MODULES, "
                    "NON_EQUIVARIANT_MODULES or SHARED_LAYER_MODULES"
                )
            for parameter in child.parameters():
                branch_of[id(parameter)] = branch
    groups: dict[str, list[tuple[str, nn.Parameter]]] = {branch: [] for branch in BRANCHES}
    for name, parameter in module.named_parameters():
        groups[branch_of.get(id(parameter), "shared")].append((name, parameter))
    return groups


class RPPPolicy(GraphActorCriticPolicy):
    """Ablation: Residual Pathway Priors (Finzi, Benton and Wilson, NeurIPS 2021) on the same layer.

    RPP sums an equivariant and a non-equivariant path without a gate and puts a stronger L2 prior
    on the non-equivariant path's weights, so that it is used only where the data need it. Here
    the two paths are the layer's two branches at the fixed alpha = 0.5 (summed and halved, no
    Equivariance Estimator: the network of :class:`BlendPolicy`), and the prior is weight decay
    by optimizer parameter group (:func:`branch_parameters`):

    - ``non_equivariant`` (``phi_n``, ``phi_h_coord``): ``basic_weight_decay``;
    - ``equivariant`` (``phi_m``, ``phi_u_in``, ``phi_u_out``, ``phi_e``, ``phi_v``):
      ``equiv_weight_decay``;
    - ``shared`` (the embedding, ``phi_h_in``, ``phi_h_node``, the value and action heads,
      ``log_std``): no decay. These belong to neither path, and no other model of the grid decays
      them, so RPP differs from Blend by the two branch priors alone; decaying ``log_std`` would
      also pull the policy's standard deviation towards 1.

    Weights and biases of a branch are both decayed, as RPP's regularizer decays every parameter
    of a path, and both networks (policy and value) carry the prior, since both are built of
    these layers. An all-zero non-equivariant branch leaves an O(2)-equivariant network, so the
    prior pulls towards equivariance.

    **Convention.** ``basic_weight_decay`` and ``equiv_weight_decay`` are RPP's ``basic_wd`` and
    ``equiv_wd``: the loss gains ``equiv_wd * sum w^2 + basic_wd * sum w^2`` (RPP's
    ``RL/RPPRegularizer.py`` and the ``loss`` of its ``experiments/*`` scripts). Torch's
    ``weight_decay=c`` adds ``c * w`` to the gradient, the gradient of ``(c / 2) * sum w^2``, so
    each group gets ``weight_decay = 2 * wd``. That is coupled L2 for Adam (the default), RMSprop
    (A2C's) and SGD, the same as RPP's loss term, except that where SB3 clips the loss gradient
    (a finite ``max_grad_norm``; the zoo YAML does not clip), it clips before the optimizer adds
    the decay.

    **Defaults.** ``basic_wd = 1.0`` and ``equiv_wd = 1e-4``, the defaults of RPP's
    ``experiments/perfect-symmetry/pendulum_runner.py`` (lines 108-116) and
    ``experiments/Ensembles/modified_inertia.py`` (lines 150-158) in mfinzi/residual-pathway-priors:
    a basic prior 10^4 times stronger than the equivariant one. RPP's RL code defaults to equal
    coefficients, which express no preference for the equivariant path: ``RL/train_rpp.py``
    (lines 35-36) 1e-6 and 1e-6; ``RL/RPPRegularizer.py`` (line 18, commit 071b08b, since
    removed) 1e-3 and 1e-3; ``RL/tilted_cartpole_runner.py`` (commit 5bb631c) 1e-4 and 1e-4,
    each swept over {1, 1e-2, 1e-4, 1e-6, 0} by ``RL/tilted_runner.sh``. Pass other values to
    sweep them here.

    :param basic_weight_decay: RPP's ``basic_wd``, on the non-equivariant branch.
    :param equiv_weight_decay: RPP's ``equiv_wd``, on the equivariant branch.
    :param kwargs: :class:`GraphActorCriticPolicy` arguments; ``optimizer_kwargs`` may not set a
        non-zero ``weight_decay`` (the groups set their own).
    """

    default_model_name = "rpp"

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        basic_weight_decay: float = RPP_BASIC_WEIGHT_DECAY,
        equiv_weight_decay: float = RPP_EQUIV_WEIGHT_DECAY,
        **kwargs: Any,
    ) -> None:
        for name, value in (
            ("basic_weight_decay", basic_weight_decay),
            ("equiv_weight_decay", equiv_weight_decay),
        ):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if (kwargs.get("optimizer_kwargs") or {}).get("weight_decay"):
            raise ValueError(
                "RPPPolicy sets weight_decay per parameter group; pass basic_weight_decay and "
                f"equiv_weight_decay instead of optimizer_kwargs={kwargs['optimizer_kwargs']!r}"
            )
        self.basic_weight_decay = float(basic_weight_decay)
        self.equiv_weight_decay = float(equiv_weight_decay)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def weight_decays(self) -> dict[str, float]:
        """Torch's ``weight_decay`` of each parameter group (``2 * wd``: see the class docstring)."""
        return {
            "non_equivariant": 2.0 * self.basic_weight_decay,
            "equivariant": 2.0 * self.equiv_weight_decay,
            "shared": 0.0,
        }

    def parameter_groups(self) -> list[dict[str, Any]]:
        """The optimizer's parameter groups: ``{"name", "params", "weight_decay"}`` per branch."""
        decays = self.weight_decays()
        return [
            {"name": branch, "params": [p for _, p in named], "weight_decay": decays[branch]}
            for branch, named in branch_parameters(self).items()
            if named
        ]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(basic_weight_decay=self.basic_weight_decay, equiv_weight_decay=self.equiv_weight_decay)
        return data


def _own_policy(path: str) -> type[GraphActorCriticPolicy]:
    """The class of this module that a registry row's ``policy`` names."""
    module, _, name = path.rpartition(".")
    policy = globals().get(name) if module == __name__ else None
    if not (isinstance(policy, type) and issubclass(policy, GraphActorCriticPolicy)):
        raise ValueError(f"{path!r} is not a GraphActorCriticPolicy of {__name__}")
    return policy


#: The policy of every graph model of :mod:`sb3_penguin.registry`, by model name.
POLICIES: dict[str, type[GraphActorCriticPolicy]] = {
    name: _own_policy(registry.MODELS[name].policy) for name in registry.NETWORK_MODELS
}


class PenguinExtractor(BaseFeaturesExtractor):
    """Invariant agent-node features ``h^L_0`` of a graph network, for any SB3 algorithm.

    ``policy_kwargs=dict(features_extractor_class=PenguinExtractor)`` gives A2C, PPO with any
    action head, or DQN a graph network; its output is O(2)-invariant for E2GN2 and EGNN.

    :param observation_space: a graph Dict observation space.
    :param model_name: a row of :data:`~sb3_penguin.networks.MODEL_CONFIGS` (``"rpp"`` is Blend's
        network here: RPP's prior lives in :class:`RPPPolicy`'s optimizer); default: ``"penguin"``.
    :param n_layers: message-passing layers.
    :param hidden_dim: width, which is also ``features_dim``.
    :param symmetry_score: override the model's alpha.
    :param coordinate_update: override the model's coordinate update.
    :param edge_mlp: ``"reference"`` (default) or ``"affine"`` message MLPs.
    :param model: deprecated; use ``model_name``.
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        model_name: str | None = None,
        n_layers: int = DEFAULT_N_LAYERS,
        hidden_dim: int = DEFAULT_HIDDEN_DIM,
        symmetry_score: SymmetryScore | None = None,
        coordinate_update: CoordinateUpdate | None = None,
        edge_mlp: EdgeMLPForm | None = None,
        model: str | None = None,
    ) -> None:
        _, n_features, n_vectors = check_graph_space(observation_space)
        super().__init__(observation_space, features_dim=hidden_dim)
        kwargs = network_config(
            _model_name(model_name, model) or "penguin",
            n_layers=n_layers,
            hidden_dim=hidden_dim,
            symmetry_score=symmetry_score,
            coordinate_update=coordinate_update,
            edge_mlp=edge_mlp,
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
