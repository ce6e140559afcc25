"""Diagnostics of trained models: equivariance error of the action distribution, alpha maps,
alpha on the decoys against alpha on the real objectives.

The equivariance error uses the package's own kit: :func:`sb3_penguin.equivariance.equivariance_error`
with :func:`~sb3_penguin.equivariance.o2_samples`, on the channels that
:data:`penguin_envs.graph.EQUIVARIANT_KEYS` declares equivariant. :func:`run_diagnostics` computes
every diagnostic that applies to one trained run (what the aggregation caches, and what a run
whose model file is removed keeps instead of it).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch as th
from gymnasium import spaces

from penguin_envs.graph import EQUIVARIANT_KEYS
from sb3_penguin.equivariance import equivariance_error, o2_samples

#: Version of what :func:`run_diagnostics` computes: cached or recorded diagnostics of another
#: version are recomputed (or, for a run whose model was removed, reported as missing).
DIAGNOSTICS_VERSION = 2
#: The condition of the alpha heatmaps.
SAFETY_CONDITION = "TagSafety-v0"
#: The (x, y) grid of the alpha heatmap (a little beyond the [-1, 1]^2 where agents start).
HEATMAP_EXTENT = 1.5
HEATMAP_POINTS = 61


def heatmap_axis() -> np.ndarray:
    """The x (and y) coordinates of the heatmap grid."""
    return np.linspace(-HEATMAP_EXTENT, HEATMAP_EXTENT, HEATMAP_POINTS)


def collect_observations(
    model: Any,
    env_id: str,
    env_kwargs: Mapping[str, Any],
    n_steps: int = 25,
    n_envs: int = 2,
    seed: int = 12345,
) -> dict[str, np.ndarray]:
    """Graph observations that the trained ``model`` meets on its env (deterministic actions).

    :param model: a trained SB3 model.
    :param env_id: its env.
    :param env_kwargs: the env keyword arguments it was trained with.
    :param n_steps: team steps to roll (25 = one MPE episode).
    :param n_envs: env copies (each gives one observation per agent per step).
    :param seed: env seed (distinct from training seeds).
    :return: a dict of arrays with ``n_steps * n_envs * n_agents`` observations each.
    """
    import penguin_envs

    env = penguin_envs.make_vec_env(env_id, n_envs=n_envs, seed=seed, **dict(env_kwargs))
    try:
        obs = env.reset()
        batches = [obs]
        for _ in range(n_steps - 1):
            action, _ = model.predict(obs, deterministic=True)
            obs, _, _, _ = env.step(action)
            batches.append(obs)
    finally:
        env.close()
    graphs = cast(list[dict[str, np.ndarray]], batches)  # a graph env's observations are dicts
    return {key: np.concatenate([batch[key] for batch in graphs]) for key in graphs[0]}


def _distribution_output(distribution: Any) -> th.Tensor:
    # Gaussian: the mean; categorical: the probabilities (both are what equivariance is about).
    inner = distribution.distribution
    if isinstance(inner, th.distributions.Normal):
        return inner.mean
    if isinstance(inner, th.distributions.Categorical):
        return inner.probs
    if isinstance(inner, list):  # MultiCategorical
        return th.cat([part.probs for part in inner], dim=-1)
    raise TypeError(f"unsupported action distribution {type(inner).__name__}")


def policy_equivariance_error(
    model: Any, observations: Mapping[str, np.ndarray], n_group: int = 8, seed: int = 0
) -> dict[str, float]:
    """How far a trained policy's action distribution is from O(2)-equivariant on ``observations``.

    ``max |mean(g . obs) - g . mean(obs)|`` over the observations and ``n_group`` random elements
    of O(2) (rotations and reflections), where ``g . obs`` rotates the equivariant channels. A 2-D
    Box action (an MPE force) is a vector; other actions (highway) should be invariant, and their
    mean or probabilities are compared unrotated.

    :return: ``error`` (the maximum), ``action_scale`` (mean norm of the action output) and
        ``relative_error`` (their ratio).
    """
    policy = model.policy
    policy.set_training_mode(False)
    tensors = {key: th.as_tensor(np.asarray(value), dtype=th.float32) for key, value in observations.items()}
    equivariant = [key for key in EQUIVARIANT_KEYS if key in tensors]
    action_space = model.action_space
    vector_action = isinstance(action_space, spaces.Box) and action_space.shape == (2,)

    def mean_action(*channels: th.Tensor) -> th.Tensor:
        obs = dict(tensors)
        obs.update(zip(equivariant, channels))
        return _distribution_output(policy.get_distribution(obs))

    with th.no_grad():
        reference = mean_action(*(tensors[key] for key in equivariant))
        errors = equivariance_error(
            mean_action,
            [tensors[key] for key in equivariant],
            ["vector"] * len(equivariant),
            ["vector" if vector_action else "scalar"],
            o2_samples(n_group, seed=seed, dtype=th.float32),
        )
    error = float(errors.max())
    scale = float(reference.norm(dim=-1).mean()) if vector_action else float(reference.abs().mean())
    return {
        "error": error,
        "action_scale": scale,
        "relative_error": error / scale if scale > 0 else float("nan"),
    }


def alpha_grid(policy: Any, xs: np.ndarray, ys: np.ndarray, node_type: int = 0) -> np.ndarray:
    """The policy network's alpha for one node of type ``node_type`` at every ``(x, y)``.

    The Equivariance Estimator is a per-node MLP of the node's type and position, so a batch of
    one-node graphs reads it off directly. ``node_type = 0`` is the observing agent ('self').

    :return: alpha of shape ``(len(ys), len(xs))`` (rows are y, as ``imshow`` expects).
    """
    network = policy.mlp_extractor.policy_net
    grid_x, grid_y = np.meshgrid(xs, ys)
    positions = th.as_tensor(np.stack([grid_x.ravel(), grid_y.ravel()], -1)[:, None, :], dtype=th.float32)
    features = th.zeros(positions.shape[0], 1, policy.n_features)
    features[..., node_type] = 1.0
    with th.no_grad():
        alpha = network.node_alpha(positions, features)
    return alpha.reshape(len(ys), len(xs)).cpu().numpy()


def random_action_return(
    env_id: str, env_kwargs: Mapping[str, Any] | None = None, episodes: int = 50, seed: int = 0
) -> float:
    """Mean per-agent episode return of random actions (uniform forces in [-1, 1]^2 on MPE).

    :param env_id: the env.
    :param env_kwargs: its keyword arguments.
    :param episodes: episodes per agent slot.
    :param seed: env and action seed.
    """
    import penguin_envs

    env = penguin_envs.make_vec_env(env_id, n_envs=1, seed=seed, **dict(env_kwargs or {}))
    rng = np.random.default_rng(seed)
    space = env.action_space
    env.action_space.seed(seed)
    env.reset()
    totals: list[float] = []
    running = np.zeros(env.num_envs)
    try:
        while len(totals) < episodes * env.num_envs:
            if isinstance(space, spaces.Box) and space.shape == (2,):
                action = rng.uniform(-1, 1, (env.num_envs, 2)).astype(np.float32)
            else:
                action = np.stack([space.sample() for _ in range(env.num_envs)])
            _, rewards, dones, _ = env.step(action)
            running += rewards
            for slot in np.flatnonzero(dones):
                totals.append(running[slot])
                running[slot] = 0.0
    finally:
        env.close()
    return float(np.mean(totals))


def node_roles(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> dict[str, list[int]]:
    """Node indices of the real objectives and of the decoys in an MPE env's graph observations.

    Decoys carry the node type of the objective (landmark on Spread, evader on Tag), so only
    their place in the node order tells them apart: the team, then
    :meth:`~penguin_envs.mpe.scenarios.AsymmetricScenarioMixin.other_nodes` in order. The
    *objectives* are the non-decoy nodes of the decoys' type (Spread's real landmarks, Tag's
    evader; Tag's obstacles are landmarks and are neither).

    :return: ``{"objective": [...], "decoy": [...]}``, or ``{}`` for an env without decoys.
    """
    from penguin_envs.families import MPE_IDS

    if env_id not in MPE_IDS:
        return {}
    from penguin_envs.mpe.core import MPECore

    core = MPECore(env_id, **dict(env_kwargs or {}))
    decoys = {id(decoy) for decoy in core.scenario.decoys}
    if not decoys:
        return {}
    others = core.scenario.other_nodes(core.world)
    decoy_types = {node_type for entity, node_type in others if id(entity) in decoys}
    offset = core.n_agents
    return {
        "objective": [
            offset + k
            for k, (entity, node_type) in enumerate(others)
            if id(entity) not in decoys and node_type in decoy_types
        ],
        "decoy": [offset + k for k, (entity, _) in enumerate(others) if id(entity) in decoys],
    }


def role_alpha(
    policy: Any, observations: Mapping[str, np.ndarray], roles: Mapping[str, list[int]]
) -> dict[str, float]:
    """The policy network's mean alpha on the objective nodes and on the decoy nodes of ``observations``.

    :param policy: a graph policy (:meth:`~sb3_penguin.policies.GraphActorCriticPolicy.node_alpha`).
    :param observations: batched graph observations (e.g. from :func:`collect_observations`).
    :param roles: :func:`node_roles` of their env.
    :return: ``objective`` and ``decoy`` (mean alpha over those nodes and the observations),
        ``difference`` (their difference, objective minus decoy) and ``observations`` (how many).
    """
    alpha = np.asarray(policy.node_alpha(dict(observations)), dtype=float)
    objective = alpha[:, roles["objective"]].mean()
    decoy = alpha[:, roles["decoy"]].mean()
    return {
        "objective": float(objective),
        "decoy": float(decoy),
        "difference": float(objective - decoy),
        "observations": int(alpha.shape[0]),
    }


def has_estimator(policy: Any) -> bool:
    """Whether a policy's alpha is learned (an Equivariance Estimator), not fixed or hand-designed."""
    network = getattr(getattr(policy, "mlp_extractor", None), "policy_net", None)
    return getattr(network, "estimator", None) is not None


def run_diagnostics(
    model_or_path: Any, condition: str, env_id: str, env_kwargs: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """Every diagnostic of one trained run that needs its model.

    - ``equivariance``: :func:`policy_equivariance_error` on the policy's own observations
      (:func:`collect_observations`);
    - ``heatmap`` (a learned alpha on :data:`SAFETY_CONDITION`): :func:`alpha_grid` over
      :func:`heatmap_axis` for an agent node, as nested lists;
    - ``decoy_alpha`` (a learned alpha on an env with decoys): :func:`role_alpha` on the same
      observations.

    :param model_or_path: a trained SB3 model or its ``model.zip``.
    :param condition: the run's condition (its results label).
    :param env_id: the run's env.
    :param env_kwargs: its env keyword arguments.
    :return: ``{"version": DIAGNOSTICS_VERSION, ...}``.
    """
    model = model_or_path
    if isinstance(model_or_path, (str, Path)):
        from stable_baselines3 import PPO

        import sb3_penguin  # noqa: F401 - policy aliases

        model = PPO.load(model_or_path, device="cpu")
    env_kwargs = dict(env_kwargs or {})
    observations = collect_observations(model, env_id, env_kwargs)
    result: dict[str, Any] = {
        "version": DIAGNOSTICS_VERSION,
        "equivariance": policy_equivariance_error(model, observations),
    }
    if has_estimator(model.policy):
        if condition == SAFETY_CONDITION:
            axis = heatmap_axis()
            result["heatmap"] = alpha_grid(model.policy, axis, axis).tolist()
        roles = node_roles(env_id, env_kwargs)
        if roles:
            result["decoy_alpha"] = role_alpha(model.policy, observations, roles)
    return result
