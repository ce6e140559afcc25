"""mpe2's simple_spread and simple_tag scenarios with the paper's asymmetries composed in.

The physics, the collision and landmark rewards and the random placement are mpe2's own (these
classes subclass ``mpe2.simple_spread.simple_spread.Scenario`` and
``mpe2.simple_tag.simple_tag.Scenario``). What is added:

- decoys, appended to ``world.landmarks`` as non-colliding, non-movable entities moved by
  :class:`~penguin_envs.mpe.asymmetries.RandomWalkDecoys` (so mpe2 renders them);
- static real objectives (``objective_positions``);
- start positions resampled outside the penalty region (``spawn_outside_region``);
- in tag, the scripted evader of :mod:`penguin_envs.mpe.evader`, which is not a learning agent.

Which entities are the team and which node type each other entity has is also declared here,
for the graph observations built in :mod:`penguin_envs.mpe.core`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from penguin_envs.mpe.asymmetries import ObservationBias, PenaltyRegion, RandomWalkDecoys
from penguin_envs.mpe.compat import Agent, Entity, Landmark, World, simple_spread, simple_tag
from penguin_envs.mpe.evader import EvaderPolicy

#: One-hot node types of the graph observations (``features[..., k]``).
NODE_TYPES = ("self", "teammate", "landmark", "evader")
SELF, TEAMMATE, LANDMARK, EVADER = range(len(NODE_TYPES))

_MAX_SPAWN_TRIES = 10_000


class AsymmetricScenarioMixin(ABC):
    """What both base scenarios share: the asymmetries and the team/non-team split.

    :param bias: observation bias of non-team entities (read by the observation builder).
    :param region: penalty region (its reward is added by the env, outside mpe2's mixing).
    :param spawn_outside_region: resample learning agents that start inside ``region``.
    :param objective_positions: static positions of the real objective(s), or None.
    :param decoys: the decoys and their motion.
    """

    def _init_asymmetries(
        self,
        bias: ObservationBias | None,
        region: PenaltyRegion | None,
        spawn_outside_region: bool,
        objective_positions: Sequence[Sequence[float]] | None,
        decoys: RandomWalkDecoys | None,
    ) -> None:
        self.bias = bias or ObservationBias()
        self.region = region or PenaltyRegion()
        self.spawn_outside_region = spawn_outside_region
        self.objective_positions = (
            None if objective_positions is None else np.array(objective_positions, float)
        )
        self.decoy_motion = decoys or RandomWalkDecoys()
        self.decoys: list[Entity] = []

    @staticmethod
    def _make_decoy(decoy: Landmark, index: int, size: float) -> Landmark:
        decoy.name = f"decoy {index}"
        decoy.collide = False  # decoys give no reward and exert no force
        decoy.movable = False  # moved by RandomWalkDecoys, never by mpe2's integrator
        decoy.size = size
        decoy.state.p_pos = np.zeros(2)
        decoy.state.p_vel = np.zeros(2)
        return decoy

    def _spawn_outside(
        self, agents: Sequence[Agent], np_random: np.random.Generator, low: float = -1.0
    ) -> None:
        """Resample (rejection) each agent's start until it lies outside the penalty region."""
        for agent in agents:
            tries = 0
            while self.region.contains(agent.state.p_pos):
                tries += 1
                if tries > _MAX_SPAWN_TRIES:
                    raise RuntimeError(f"could not spawn {agent.name} outside {self.region.bounds}")
                agent.state.p_pos = np_random.uniform(low, -low, 2)

    def move_decoys(self, world: World, np_random: np.random.Generator) -> None:
        """Advance the decoys by one step (called by the env after mpe2's world step)."""
        self.decoy_motion.step(self.decoys, np_random, world.dt, world.damping)

    # -- declared by each base --------------------------------------------------------------
    @abstractmethod
    def learning_agents(self, world: World) -> list[Agent]:
        """The agents that act through the env, in slot order."""

    @abstractmethod
    def other_nodes(self, world: World) -> list[tuple[Entity, int]]:
        """Every non-team entity with its node type, in node order (after the team)."""


class SpreadScenario(AsymmetricScenarioMixin, simple_spread.Scenario):
    """simple_spread with asymmetries: N agents, N real landmarks and ``n_decoys`` decoy landmarks."""

    def __init__(
        self,
        bias: ObservationBias | None = None,
        region: PenaltyRegion | None = None,
        spawn_outside_region: bool = False,
        objective_positions: Sequence[Sequence[float]] | None = None,
        decoys: RandomWalkDecoys | None = None,
    ) -> None:
        simple_spread.Scenario.__init__(self)
        self._init_asymmetries(bias, region, spawn_outside_region, objective_positions, decoys)
        self.objectives: list[Landmark] = []

    def make_world(self, N: int = 3) -> simple_spread.ExtendedWorld:  # noqa: N803 (mpe2's name)
        """mpe2's world, then the decoy landmarks appended to ``world.landmarks``."""
        world = super().make_world(N)
        self.objectives = list(world.landmarks)
        # same size and colour as the real landmarks: a decoy "looks like" the objective
        self.decoys = [
            self._make_decoy(Landmark(), k, size=Landmark().size) for k in range(self.decoy_motion.n_decoys)
        ]
        world.landmarks = world.landmarks + self.decoys
        return world

    def reset_world(self, world: simple_spread.ExtendedWorld, np_random: np.random.Generator) -> None:
        """mpe2's random reset, then static objectives, safe spawns and decoy placement."""
        super().reset_world(world, np_random)
        if self.objective_positions is not None:
            for landmark, position in zip(self.objectives, self.objective_positions):
                landmark.state.p_pos = position.copy()
        if self.spawn_outside_region:
            self._spawn_outside(world.agents, np_random)
        self.decoy_motion.reset(self.decoys, np_random)

    def global_reward(self, world: simple_spread.ExtendedWorld) -> float:
        """mpe2's landmark reward, ``-sum_l min_a |x_a - x_l|``, over the real landmarks only (decoys
        give no reward); vectorised, as it is the most expensive part of a step."""
        agents = np.array([agent.state.p_pos for agent in world.agents])
        landmarks = np.array([landmark.state.p_pos for landmark in self.objectives])
        dist = np.sqrt(np.sum(np.square(agents[:, None, :] - landmarks[None, :, :]), axis=-1))
        return -float(np.sum(np.min(dist, axis=0)))

    def learning_agents(self, world: World) -> list[Agent]:
        """All agents."""
        return list(world.agents)

    def other_nodes(self, world: World) -> list[tuple[Entity, int]]:
        """Real landmarks then decoys, all of type landmark."""
        return [(landmark, LANDMARK) for landmark in self.objectives] + [(d, LANDMARK) for d in self.decoys]


class TagScenario(AsymmetricScenarioMixin, simple_tag.Scenario):
    """simple_tag with learning pursuers (mpe2's adversaries), a scripted evader and asymmetries."""

    def __init__(
        self,
        evader: EvaderPolicy | None = None,
        bias: ObservationBias | None = None,
        region: PenaltyRegion | None = None,
        spawn_outside_region: bool = False,
        objective_positions: Sequence[Sequence[float]] | None = None,
        decoys: RandomWalkDecoys | None = None,
    ) -> None:
        simple_tag.Scenario.__init__(self)
        self._init_asymmetries(bias, region, spawn_outside_region, objective_positions, decoys)
        self.evader_policy = evader or EvaderPolicy()
        self.obstacles: list[Landmark] = []
        self.evader: simple_tag.ExtendedAgent | None = None

    def make_world(
        self, num_good: int = 1, num_adversaries: int = 3, num_obstacles: int = 2
    ) -> simple_tag.ExtendedWorld:
        """mpe2's world with one evader, scripted (or static with ``objective_positions``)."""
        if num_good != 1:
            raise ValueError("the paper's tag has exactly one (scripted) evader")
        world = super().make_world(1, num_adversaries, num_obstacles)
        self.evader = next(agent for agent in world.agents if not agent.adversary)
        if self.objective_positions is None:
            self.evader.action_callback = self.evader_policy
        else:
            self.evader.movable = False  # Decoy: the real objective is static
        self.obstacles = list(world.landmarks)
        self.decoys = [
            self._make_decoy(simple_tag.ExtendedLandmark(), k, size=self.evader.size)
            for k in range(self.decoy_motion.n_decoys)
        ]
        world.landmarks = world.landmarks + self.decoys
        return world

    def reset_world(self, world: simple_tag.ExtendedWorld, np_random: np.random.Generator) -> None:
        """mpe2's random reset, then the static evader, safe spawns and decoy placement."""
        super().reset_world(world, np_random)
        assert self.evader is not None
        if self.objective_positions is not None:
            self.evader.state.p_pos = self.objective_positions[0].copy()
            self.evader.state.p_vel = np.zeros(2)
        if self.spawn_outside_region:
            self._spawn_outside(self.adversaries(world), np_random)
        self.decoy_motion.reset(self.decoys, np_random)
        for decoy in self.decoys:
            decoy.color = self.evader.color  # looks like the evader

    def reward(self, agent: simple_tag.ExtendedAgent, world: simple_tag.ExtendedWorld) -> float:
        """mpe2's pursuer reward (+10 per pursuer-evader contact); the scripted evader gets none."""
        if not agent.adversary:
            return 0.0  # the evader does not learn; skip mpe2's boundary shaping
        return super().reward(agent, world)

    def learning_agents(self, world: World) -> list[Agent]:
        """The pursuers (mpe2's adversaries)."""
        return [agent for agent in world.agents if getattr(agent, "adversary", False)]

    def other_nodes(self, world: World) -> list[tuple[Entity, int]]:
        """Obstacles (type landmark), the evader, then decoy evaders (type evader)."""
        assert self.evader is not None
        return (
            [(o, LANDMARK) for o in self.obstacles]
            + [(self.evader, EVADER)]
            + [(d, EVADER) for d in self.decoys]
        )


def build_scenario(base: str, config: Mapping[str, Any]) -> tuple[SpreadScenario | TagScenario, World]:
    """Build the scenario and world of a validated configuration (see :mod:`penguin_envs.mpe.config`)."""
    common: dict[str, Any] = dict(
        bias=ObservationBias(tuple(config["obs_bias"])),
        region=PenaltyRegion(config["safety_penalty"], tuple(config["safety_region"])),
        spawn_outside_region=config["spawn_outside_region"],
        objective_positions=config["objective_positions"],
        decoys=RandomWalkDecoys(
            config["n_decoys"], config["decoy_force_std"], config["decoy_max_speed"], config["decoy_bound"]
        ),
    )
    if base == "spread":
        scenario: SpreadScenario | TagScenario = SpreadScenario(**common)
        world = scenario.make_world(config["n_agents"])
    elif base == "tag":
        evader = EvaderPolicy(
            force_scale=config["evader_force_scale"],
            force_norm=config["evader_force_norm"],
            repulsion=config["evader_repulsion"],
            repulsion_cap=config["evader_repulsion_cap"],
            centre_weight=config["evader_centre_weight"],
        )
        scenario = TagScenario(evader=evader, **common)
        world = scenario.make_world(1, config["n_agents"], config["n_obstacles"])
    else:
        raise ValueError(f"unknown MPE base scenario {base!r}; expected 'spread' or 'tag'")
    return scenario, world
