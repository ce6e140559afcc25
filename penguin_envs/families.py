"""The one registry of env families: every Gymnasium ID of the package, and how to build it.

A family (MPE, highway) is described by one :class:`EnvFamily`: its IDs, the team env that
``gymnasium.make`` builds, its ``default_config``, its PettingZoo view and its simulators.
Everything is named by ``"module:attribute"`` strings and imported only when used (HighwayEnv's
style), so importing this module imports no simulator. Adding a family is one new subpackage and
one entry of :data:`FAMILIES`; nothing else branches on the ID.
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from penguin_envs.vec_env import TeamEnv

#: The IDs of the paper's MPE suite, in the paper's order.
MPE_IDS: tuple[str, ...] = (
    "Spread-v0",
    "SpreadBias-v0",
    "SpreadSafety-v0",
    "SpreadDecoy-v0",
    "Tag-v0",
    "TagBias-v0",
    "TagSafety-v0",
    "TagDecoy-v0",
)
#: The IDs of the paper's highway suite.
HIGHWAY_IDS: tuple[str, ...] = ("Racetrack-v0", "Roundabout-v0")


def load(entry_point: str) -> Any:
    """The object named by ``"package.module:attribute"`` (imported on demand)."""
    module, _, attribute = entry_point.partition(":")
    return getattr(importlib.import_module(module), attribute)


@dataclass(frozen=True)
class EnvFamily:
    """How to build every ID of one family.

    :param name: the family's name (``"mpe"``, ``"highway"``).
    :param ids: its Gymnasium IDs.
    :param team_envs: ``{ID: "module:Class"}``, the team ``gymnasium.Env`` of each ID: the whole
        team as one env, observations and actions with a leading agent axis and
        ``info["agents_rewards"]`` (what ``gymnasium.make(ID)`` returns).
    :param team_env_takes_id: whether the team env class is shared by the IDs and takes
        ``env_id=ID`` as its first argument.
    :param config: ``"module"`` with ``default_config(env_id) -> dict`` (every keyword argument of
        the ID and its default) and ``make_config(env_id, **kwargs) -> dict`` (validated, naming
        the valid keys on an unknown one).
    :param parallel_env: ``"module:Class"`` of the PettingZoo ParallelEnv view,
        ``Class(env_id, render_mode=None, **kwargs)``.
    :param simulators: ``{name: "module:Class" or None}``; the first is the default. None means
        the family's team envs stepped by an SB3 VecEnv; a class is a VecEnv of its own,
        ``Class(env_id, n_envs=..., flatten=..., **kwargs)``, with one slot per agent per copy.
    :param train_simulator: the simulator training uses by default (the fastest one that is checked
        against the reference).
    :param agents_key: the configuration key that holds the number of learning agents.
    """

    name: str
    ids: tuple[str, ...]
    team_envs: Mapping[str, str]
    team_env_takes_id: bool
    config: str
    parallel_env: str
    simulators: Mapping[str, str | None] = field(default_factory=dict)
    train_simulator: str = ""
    agents_key: str = "n_agents"

    def team_env_class(self, env_id: str) -> type[TeamEnv]:
        """The team-env class of ``env_id`` (imports the simulator)."""
        return load(self.team_envs[env_id])

    def team_env_kwargs(self, env_id: str) -> dict[str, Any]:
        """The keyword arguments that select ``env_id`` in its team-env class."""
        return {"env_id": env_id} if self.team_env_takes_id else {}

    def default_config(self, env_id: str) -> dict[str, Any]:
        """Every keyword argument of ``env_id`` with its default (a fresh copy)."""
        return importlib.import_module(self.config).default_config(env_id)

    def make_config(self, env_id: str, **kwargs: Any) -> dict[str, Any]:
        """The configuration of ``env_id`` with ``kwargs`` applied, validated."""
        return importlib.import_module(self.config).make_config(env_id, **kwargs)

    def n_agents(self, env_id: str, **kwargs: Any) -> int:
        """The number of learning agents of ``env_id`` with the env keyword arguments ``kwargs``
        (validated, as :meth:`make_config` does): the VecEnv slots of one env copy."""
        return int(self.make_config(env_id, **kwargs)[self.agents_key])

    @property
    def default_simulator(self) -> str:
        """The simulator :func:`penguin_envs.make_vec_env` uses unless told otherwise."""
        return next(iter(self.simulators))

    def simulator_vec_env(self, env_id: str, simulator: str, *, vec_env_cls: bool = False) -> str | None:
        """The VecEnv entry point of ``simulator`` (see ``simulators``), checked.

        :param vec_env_cls: whether the caller picks the VecEnv class that steps the copies (SB3's
            ``SubprocVecEnv``, say).
        :return: ``"module:Class"`` of the simulator's own VecEnv, or None for the team envs stepped
            by an SB3 VecEnv.
        :raises ValueError: for a simulator the family lacks, or ``vec_env_cls`` with a simulator
            that steps every copy in one process.
        """
        if simulator not in self.simulators:
            raise ValueError(
                f"unknown simulator {simulator!r} for {env_id}; its simulators: {', '.join(self.simulators)}"
            )
        own_vec_env = self.simulators[simulator]
        if own_vec_env is not None and vec_env_cls:
            raise ValueError(
                f"simulator {simulator!r} of {env_id} steps every copy in one process: another VecEnv class "
                "(vec_env_cls, vec_env='subproc') does not apply; use the default one (vec_env='dummy')"
            )
        return own_vec_env


#: The families of this package.
FAMILIES: tuple[EnvFamily, ...] = (
    EnvFamily(
        name="mpe",
        ids=MPE_IDS,
        team_envs=dict.fromkeys(MPE_IDS, "penguin_envs.mpe.team:MPETeamEnv"),
        team_env_takes_id=True,
        config="penguin_envs.mpe.config",
        parallel_env="penguin_envs.mpe.parallel:MPEGraphParallelEnv",
        simulators={"mpe2": None, "batched": "penguin_envs.mpe.batched_vec_env:BatchedMPEVecEnv"},
        train_simulator="batched",
    ),
    EnvFamily(
        name="highway",
        ids=HIGHWAY_IDS,
        team_envs={
            "Racetrack-v0": "penguin_envs.highway.envs:MultiAgentRacetrackEnv",
            "Roundabout-v0": "penguin_envs.highway.envs:MultiAgentRoundaboutEnv",
        },
        team_env_takes_id=False,
        config="penguin_envs.highway.config",
        parallel_env="penguin_envs.highway.parallel:HighwayGraphParallelEnv",
        simulators={"highway-env": None},
        train_simulator="highway-env",
        agents_key="controlled_vehicles",
    ),
)

#: Every Gymnasium ID of the package.
ENV_IDS: tuple[str, ...] = tuple(env_id for family in FAMILIES for env_id in family.ids)
_BY_ID: dict[str, EnvFamily] = {env_id: family for family in FAMILIES for env_id in family.ids}


def family_of(env_id: str) -> EnvFamily:
    """The family of ``env_id``.

    :raises ValueError: for an unknown ID, naming the closest valid one and listing them all.
    """
    if env_id in _BY_ID:
        return _BY_ID[env_id]
    raise unknown_id_error(env_id, ENV_IDS, "penguin_envs ID")


def unknown_id_error(env_id: str, valid: tuple[str, ...], kind: str) -> ValueError:
    """The error for an unknown ID: the closest valid one and all of them."""
    close = difflib.get_close_matches(str(env_id), valid, n=1, cutoff=0.0)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    return ValueError(f"Unknown {kind} {env_id!r}.{hint} Valid {kind}s: {', '.join(valid)}.")


def default_config(env_id: str) -> dict[str, Any]:
    """Every keyword argument of ``env_id`` with its default, as HighwayEnv's ``default_config()``.

    :raises ValueError: for an unknown ID.
    """
    return family_of(env_id).default_config(env_id)


def register_envs() -> None:
    """Register every ID with Gymnasium by string entry point; IDs already registered are left alone."""
    import gymnasium

    for family in FAMILIES:
        for env_id in family.ids:
            if env_id not in gymnasium.registry:
                gymnasium.register(
                    id=env_id, entry_point=family.team_envs[env_id], kwargs=family.team_env_kwargs(env_id)
                )
