"""Multi-agent highway-env benchmarks of the PEnGUiN paper: ``Racetrack-v0`` and ``Roundabout-v0``.

Both are highway-env's own ``racetrack-v0`` / ``roundabout-v0`` (which stay registered and
untouched) with several controlled vehicles, per-agent rewards and vehicle-graph observations;
see :mod:`penguin_envs.highway.envs` and :mod:`penguin_envs.highway.observation`. This module is
light: highway-env is imported only when an env is built.
"""

from __future__ import annotations

from typing import Any

import gymnasium

#: The Gymnasium IDs and the classes that implement them.
ENTRY_POINTS: dict[str, str] = {
    "Racetrack-v0": "penguin_envs.highway.envs:MultiAgentRacetrackEnv",
    "Roundabout-v0": "penguin_envs.highway.envs:MultiAgentRoundaboutEnv",
}
HIGHWAY_IDS: tuple[str, ...] = tuple(ENTRY_POINTS)

__all__ = [
    "ENTRY_POINTS",
    "HIGHWAY_IDS",
    "env_class",
    "make_team_env",
    "parallel_env",
    "register_highway_envs",
]


def register_highway_envs() -> None:
    """Register :data:`HIGHWAY_IDS` with Gymnasium; IDs already registered are left alone."""
    for env_id, entry_point in ENTRY_POINTS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)


def env_class(env_id: str) -> type:
    """The team-env class of a highway ID.

    :raises ValueError: for an ID that is not in :data:`HIGHWAY_IDS`.
    """
    if env_id not in ENTRY_POINTS:
        raise ValueError(f"unknown highway ID {env_id!r}; valid IDs: {', '.join(HIGHWAY_IDS)}")
    from penguin_envs.highway import envs

    return getattr(envs, ENTRY_POINTS[env_id].rsplit(":", 1)[1])


def make_team_env(env_id: str, render_mode: str | None = None, **kwargs: Any) -> gymnasium.Env:
    """The team env of ``env_id`` (what ``gymnasium.make(env_id).unwrapped`` is)."""
    return env_class(env_id)(render_mode=render_mode, **kwargs)


def parallel_env(env_id: str, render_mode: str | None = None, **kwargs: Any) -> Any:
    """A PettingZoo ParallelEnv of ``env_id`` with graph observations (one agent per controlled vehicle)."""
    from penguin_envs.highway.parallel import HighwayGraphParallelEnv

    return HighwayGraphParallelEnv(env_id, render_mode=render_mode, **kwargs)
