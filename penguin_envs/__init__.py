"""The asymmetric multi-agent benchmarks of the PEnGUiN paper as Gymnasium IDs.

Importing this package registers :data:`ENV_IDS` with Gymnasium by string entry point
(idempotently, as highway-env does) and imports no simulator: mpe2 or highway-env is imported
when an env is built. ``gymnasium.make("SpreadBias-v0")`` and rl-zoo's
``--gym-packages penguin_envs`` work. The IDs come in two families
(:mod:`penguin_envs.families`): :data:`MPE_IDS` and :data:`HIGHWAY_IDS`. The three ways in:

- ``gymnasium.make(ID, **kwargs)``: the team as one ``gymnasium.Env``;
- :func:`parallel_env`: a PettingZoo ParallelEnv with graph observations;
- :func:`make_vec_env`: an SB3 VecEnv with one slot per agent per copy, for parameter-shared PPO.

:func:`default_config` lists every keyword argument of an ID with its default.
"""

from __future__ import annotations

from typing import Any

from penguin_envs import graph
from penguin_envs.families import (
    ENV_IDS,
    FAMILIES,
    HIGHWAY_IDS,
    MPE_IDS,
    default_config,
    family_of,
    load,
    register_envs,
)
from penguin_envs.vec_env import AgentSlotsVecEnv, make_vec_env

__all__ = [
    "ENV_IDS",
    "FAMILIES",
    "HIGHWAY_IDS",
    "MPE_IDS",
    "AgentSlotsVecEnv",
    "default_config",
    "graph",
    "make_vec_env",
    "parallel_env",
    "register_envs",
]


def parallel_env(env_id: str, render_mode: str | None = None, **kwargs: Any) -> Any:
    """A PettingZoo ParallelEnv of ``env_id`` with graph observations (one agent per learner).

    :param env_id: one of :data:`ENV_IDS`.
    :param render_mode: None, ``"rgb_array"`` or ``"human"``.
    :param kwargs: keyword arguments of the env (see :func:`default_config`).
    :raises ValueError: for an unknown ID.
    """
    return load(family_of(env_id).parallel_env)(env_id, render_mode=render_mode, **kwargs)


register_envs()
