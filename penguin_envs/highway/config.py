"""The configuration of the highway IDs: each env class's HighwayEnv ``default_config()``."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, cast

from penguin_envs.families import family_of

if TYPE_CHECKING:
    from penguin_envs.highway.envs import MultiAgentHighwayMixin


def env_class(env_id: str) -> type[MultiAgentHighwayMixin]:
    """The team-env class of a highway ID (imports highway-env).

    :raises ValueError: for an ID that is not a highway ID.
    """
    family = family_of(env_id)
    if family.name != "highway":
        raise ValueError(
            f"{env_id!r} is not a highway ID; the highway IDs are {', '.join(family_of('Racetrack-v0').ids)}"
        )
    # the highway family's team envs all subclass the mixin
    return cast("type[MultiAgentHighwayMixin]", family.team_env_class(env_id))


def default_config(env_id: str) -> dict[str, Any]:
    """The env class's ``default_config()``: every key of ``env_id`` with its default."""
    return env_class(env_id).default_config()


def make_config(env_id: str, **kwargs: Any) -> dict[str, Any]:
    """The env class's ``make_config(**kwargs)``: the defaults with ``kwargs`` applied, validated."""
    return env_class(env_id).make_config(**kwargs)
