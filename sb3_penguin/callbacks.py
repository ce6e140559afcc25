"""Callbacks that log the symmetry score alpha during training (the paper's Figure on alpha)."""

from __future__ import annotations

from typing import cast

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

from penguin_envs.graph import FEATURES, MASK, POSITIONS
from sb3_penguin.policies import GraphActorCriticPolicy

#: alpha's low and high marks: the shares of nodes below the first and above the second are logged
#: beside alpha's mean, min and max (a mean near 0.5 can be every node at 0.5, or half the nodes
#: near 0 and half near 1).
LOW_ALPHA = 0.3
HIGH_ALPHA = 0.7
#: The names of those two shares (``symmetry_score/below_0.3``, ``symmetry_score/above_0.7``).
ALPHA_SHARES = (f"below_{LOW_ALPHA:g}", f"above_{HIGH_ALPHA:g}")


def rollout_symmetry_stats(
    policy: GraphActorCriticPolicy, observations: dict[str, np.ndarray]
) -> dict[str, float]:
    """Mean, min and max of the policy network's alpha over every real node of ``observations``,
    and the shares of those nodes below :data:`LOW_ALPHA` and above :data:`HIGH_ALPHA` (:data:`ALPHA_SHARES`).

    :param policy: a graph policy.
    :param observations: graph observations with any leading batch dimensions.
    """
    positions = observations[POSITIONS]
    n_nodes = positions.shape[-2]
    flat = {
        key: observations[key].reshape(-1, *observations[key].shape[-2:]) for key in (POSITIONS, FEATURES)
    }
    mask = observations[MASK].reshape(-1, n_nodes) > 0.5
    with th.no_grad():
        alpha = policy.mlp_extractor.policy_net.node_alpha(
            th.as_tensor(flat[POSITIONS], device=policy.device),
            th.as_tensor(flat[FEATURES], device=policy.device),
        )
    values = alpha.cpu().numpy()[mask]
    return {
        "mean": float(values.mean()),
        "min": float(values.min()),
        "max": float(values.max()),
        ALPHA_SHARES[0]: float((values < LOW_ALPHA).mean()),
        ALPHA_SHARES[1]: float((values > HIGH_ALPHA).mean()),
    }


class SymmetryScoreCallback(BaseCallback):
    """Log alpha's mean, min and max over each rollout as ``symmetry_score/{mean,min,max}``, and
    the shares of nodes below 0.3 and above 0.7 as ``symmetry_score/below_0.3`` and ``above_0.7``.

    Works with any on-policy algorithm whose policy is a :class:`GraphActorCriticPolicy`; the
    values reach every configured SB3 logger output (stdout, tensorboard, CSV).
    """

    model: OnPolicyAlgorithm  # its rollout buffer is read

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        policy = self.model.policy
        if not isinstance(policy, GraphActorCriticPolicy):
            raise TypeError(f"SymmetryScoreCallback needs a graph policy, got {type(policy).__name__}")
        # graph (Dict) observations: the buffer is a DictRolloutBuffer, its observations a dict
        observations = cast(dict[str, np.ndarray], self.model.rollout_buffer.observations)
        stats = rollout_symmetry_stats(policy, observations)
        for name, value in stats.items():
            self.logger.record(f"symmetry_score/{name}", value)
