"""sb3-penguin: partially equivariant graph networks (PEnGUiN) and baselines for Stable-Baselines3."""

from sb3_penguin.equivariance import assert_equivariant, equivariance_error, random_o2
from sb3_penguin.layers import EquivarianceEstimator, PartiallyEquivariantLayer
from sb3_penguin.networks import MODEL_CONFIGS, GraphNetwork, GraphOutput, build_network
from sb3_penguin.path_choice import choose as choose_compute_path

__version__ = "0.1.0"

__all__ = [
    "MODEL_CONFIGS",
    "EquivarianceEstimator",
    "GraphNetwork",
    "GraphOutput",
    "PartiallyEquivariantLayer",
    "assert_equivariant",
    "build_network",
    "choose_compute_path",
    "equivariance_error",
    "random_o2",
]

from sb3_penguin.policies import (  # noqa: E402
    BlendPolicy,
    E2GN2Policy,
    EGNNPolicy,
    GNNPolicy,
    GraphActorCriticPolicy,
    PenguinExtractor,
    PenguinPolicy,
    RPPPolicy,
    register_policy_aliases,
)
from sb3_penguin.ppo import RLlibPPO  # noqa: E402

register_policy_aliases()
__all__ += [
    "BlendPolicy",
    "E2GN2Policy",
    "EGNNPolicy",
    "GNNPolicy",
    "GraphActorCriticPolicy",
    "PenguinExtractor",
    "PenguinPolicy",
    "RLlibPPO",
    "RPPPolicy",
]
