"""Callbacks that log the symmetry score alpha during training (the paper's Figure on alpha)."""

from __future__ import annotations

from typing import cast

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

from penguin_envs.graph import FEATURES, MASK, POSITIONS
from sb3_penguin.policies import GraphActorCriticPolicy


def rollout_symmetry_stats(
    policy: GraphActorCriticPolicy, observations: dict[str, np.ndarray]
) -> dict[str, float]:
    """Mean, min and max of the policy network's alpha over every real node of ``observations``.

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
    return {"mean": float(values.mean()), "min": float(values.min()), "max": float(values.max())}


class SymmetryScoreCallback(BaseCallback):
    """Log alpha's mean, min and max over each rollout as ``symmetry_score/{mean,min,max}``.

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
