"""The asymmetric multi-agent benchmarks of the PEnGUiN paper as Gymnasium IDs.

Importing this package registers :data:`ENV_IDS` with Gymnasium (idempotently, as highway-env
does), so ``gymnasium.make("SpreadBias-v0")`` and rl-zoo's ``--gym-packages penguin_envs`` work,
and :data:`HIGHWAY_IDS` (``Racetrack-v0``, ``Roundabout-v0``: :mod:`penguin_envs.highway`).
The three ways in:

- ``gymnasium.make(ID, **kwargs)``: the team as one ``gymnasium.Env`` (:class:`~penguin_envs.vec_env.TeamEnv`);
- :func:`parallel_env`: a PettingZoo ParallelEnv with graph observations;
- :func:`make_vec_env`: an SB3 VecEnv with one slot per agent per copy, for parameter-shared PPO.
"""

from __future__ import annotations

from typing import Any

import gymnasium

from penguin_envs import graph
from penguin_envs.highway import HIGHWAY_IDS, register_highway_envs
from penguin_envs.mpe.parallel import parallel_env as _mpe_parallel_env
from penguin_envs.registry import ENV_IDS, VARIANTS, default_config
from penguin_envs.vec_env import AgentSlotsVecEnv, TeamEnv, make_vec_env

__all__ = [
    "ENV_IDS",
    "HIGHWAY_IDS",
    "AgentSlotsVecEnv",
    "TeamEnv",
    "default_config",
    "graph",
    "make_vec_env",
    "parallel_env",
    "register_envs",
]


def register_envs() -> None:
    """Register every ID of :data:`ENV_IDS` with Gymnasium; IDs already registered are left alone."""
    for variant in VARIANTS:
        if variant.env_id not in gymnasium.registry:
            gymnasium.register(
                id=variant.env_id,
                entry_point=variant.entry_point,
                kwargs={"env_id": variant.env_id},
            )
    register_highway_envs()  # Racetrack-v0, Roundabout-v0 (highway-env's lowercase IDs untouched)


def parallel_env(env_id: str, render_mode: str | None = None, **kwargs: Any) -> Any:
    """A PettingZoo ParallelEnv of ``env_id`` (an MPE or a highway ID) with graph observations.

    :param env_id: one of :data:`ENV_IDS` or :data:`HIGHWAY_IDS`.
    :param render_mode: None, ``"rgb_array"`` or ``"human"``.
    :param kwargs: keyword arguments of the env.
    """
    if env_id in HIGHWAY_IDS:
        from penguin_envs.highway import parallel_env as highway_parallel_env

        return highway_parallel_env(env_id, render_mode=render_mode, **kwargs)
    return _mpe_parallel_env(env_id, render_mode=render_mode, **kwargs)


register_envs()
