"""Multi-agent racetrack and roundabout on highway-env's own envs, vehicles and reward terms.

:class:`MultiAgentRacetrackEnv` and :class:`MultiAgentRoundaboutEnv` subclass highway-env's
``RacetrackEnv`` and ``RoundaboutEnv`` (1.12.1) and change only what multi-agent control needs:

- **N controlled vehicles** (``controlled_vehicles``, default 2). Racetrack spawns them as
  upstream (vehicle 0 exactly as upstream's ego) but rejects spawn points that are off the road
  or closer than ``spawn_distance`` to a vehicle already placed: upstream places vehicles 1.. at
  10-50 m along a random lane, which lies past the end of the track's short straights and off
  the road, and never checks them against each other. Roundabout's ``_make_vehicles`` builds
  exactly one ego and ignores ``controlled_vehicles`` (HighwayEnv#551): here upstream's scene is
  built unchanged (its ego is agent 0) and agents 1.. are added on the entries in ring order
  south, east, north, west, 125 m down the access road as upstream's ego, 20 m further back per
  round of four, each routed straight across as upstream's ego is.
- **Per-agent rewards and terminations** (HighwayEnv#597: upstream computes both from the first
  controlled vehicle only). Agent ``i``'s reward is upstream's own ``_reward`` evaluated with
  vehicle ``i`` as the ego and agent ``i``'s own action, so the reward terms and weights are
  exactly upstream's; likewise its terminal condition is upstream's ``_is_terminated``.
- **Crash policy: the episode ends for the whole team** on the step any controlled vehicle
  reaches its own terminal condition (racetrack: crashed or off the road, as upstream with
  ``terminate_off_road=True``; roundabout: crashed). That step still pays every agent its own
  reward; ``terminated`` is True for all (no bootstrap), ``info["agents_terminated"]`` says
  whose condition it was. All agents always end together, so every VecEnv slot of a copy is
  done at the same step and no slot ever sees a frozen or dead agent.
- **Episode length in whole policy steps**: ``ceil(duration * policy_frequency)`` (racetrack
  1500, roundabout 11). Upstream's ``time >= duration`` test on accumulated float time runs
  racetrack for 1501 steps (300 s in 0.2 s steps sums to 299.99...).
- **Graph observations** (:mod:`penguin_envs.highway.observation`) instead of upstream's
  occupancy grid / kinematics table; **stacked team actions**: ``Box(-1, 1, (A, 1))`` steering
  for racetrack, ``MultiDiscrete([5] * A)`` meta-actions for roundabout (upstream's per-vehicle
  spaces, one row per agent).

The team reward is the mean of the agents' rewards. The envs follow the conventions of
:class:`penguin_envs.vec_env.TeamEnv`, so ``gymnasium.make``, :class:`AgentSlotsVecEnv` and
rl-zoo use them as they use the MPE team envs.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from itertools import repeat
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.envs.common.action import MultiAgentAction, action_factory
from highway_env.envs.common.graphics import EnvViewer
from highway_env.envs.racetrack_env import RacetrackEnv
from highway_env.envs.roundabout_env import RoundaboutEnv
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

from penguin_envs.highway.observation import VehicleGraphObservation, road_centre

#: Per-agent action types an agent slot can take (wrapped in upstream's ``MultiAgentAction``).
AGENT_ACTION_TYPES = ("ContinuousAction", "DiscreteAction", "DiscreteMetaAction")
#: Config keys fixed by these envs, not accepted as keyword arguments.
FIXED_KEYS = ("observation",)

#: Our keys, shared by both envs (added on top of upstream's ``default_config``).
_COMMON_DEFAULTS: dict[str, Any] = {
    "observation": {"type": "VehicleGraph"},
    # agents; the paper does not say how many vehicles it controlled
    "controlled_vehicles": 2,
    # other vehicles (teammates and traffic) per graph: N = observed_vehicles + 1 nodes
    "observed_vehicles": 4,
    # vehicles farther than this are not observed [m] (highway-env's PERCEPTION_DISTANCE)
    "perception_distance": AbstractEnv.PERCEPTION_DISTANCE,
    # one isotropic length scale for positions [m] and one velocity scale [m/s]
    "length_scale": 50.0,
    "velocity_scale": 20.0,
    # world point mapped to 0; None: the centre of the road's bounding box
    "origin": None,
}

if TYPE_CHECKING:
    # to the type checker the mixin is the AbstractEnv it always comes before in the bases, so
    # that upstream's attributes and super() calls resolve; at runtime it stays a plain mixin
    from highway_env.envs.common.abstract import AbstractEnv as _MixinBase
else:
    _MixinBase = object


class MultiAgentHighwayMixin(_MixinBase):
    """Multi-agent control of a highway-env ``AbstractEnv`` subclass (put it first in the bases).

    Keyword arguments are the env's config keys (see :meth:`default_config`); ``config`` (a dict,
    highway-env style) is accepted as well and the keyword arguments win.

    :param config: highway-env style config overrides.
    :param render_mode: None, ``"rgb_array"`` or ``"human"``.
    :param kwargs: config overrides.
    :raises TypeError: for an unknown key, naming the valid ones.
    :raises ValueError: for a bad value, naming the key.
    """

    #: The Gymnasium ID, for error messages.
    env_id: ClassVar[str] = ""
    #: Most controlled vehicles the env can place (None: no fixed limit).
    max_controlled_vehicles: ClassVar[int | None] = None

    config: dict[str, Any]
    controlled_vehicles: list[Vehicle]
    road: Any
    action_type: MultiAgentAction
    observation_type: VehicleGraphObservation
    action_space: spaces.Space
    observation_space: spaces.Dict
    viewer: EnvViewer | None

    def __init__(
        self, config: Mapping[str, Any] | None = None, render_mode: str | None = None, **kwargs: Any
    ) -> None:
        modes = AbstractEnv.metadata["render_modes"]
        if render_mode is not None and render_mode not in modes:
            raise ValueError(f"render_mode must be one of {modes} or None, got {render_mode!r}")
        overrides = self.make_config(**{**dict(config or {}), **kwargs})
        self._space_key: tuple | None = None
        self._road_centre: np.ndarray | None = None
        self.road_origin = np.zeros(2)
        self.policy_steps = 0
        super().__init__(overrides, render_mode)  # AbstractEnv resets here

    # -- configuration ------------------------------------------------------------------------
    @classmethod
    def make_config(cls, **kwargs: Any) -> dict[str, Any]:
        """The complete config with ``kwargs`` applied on top of :meth:`default_config`, validated.

        :raises TypeError: for an unknown key, naming the valid ones.
        :raises ValueError: for a bad value, naming the key.
        """
        config = cls.default_config()
        valid = sorted(key for key in config if key not in FIXED_KEYS)
        unknown = sorted(set(kwargs) - set(valid))
        if unknown:
            hints = "".join(
                f" ({name!r}: did you mean {match[0]!r}?)"
                for name in unknown
                if (match := difflib.get_close_matches(name, valid, n=1))
            )
            raise TypeError(
                f"{cls.env_id} got unknown keyword argument(s) {unknown}.{hints} "
                f"Valid keyword arguments: {', '.join(valid)}."
            )
        config.update(kwargs)
        cls._validate(config)
        return config

    @classmethod
    def _validate(cls, config: dict[str, Any]) -> None:
        def fail(name: str, message: str) -> None:
            raise ValueError(f"{cls.env_id}: {name}={config[name]!r} {message}")

        for name, minimum in (("controlled_vehicles", 1), ("observed_vehicles", 0)):
            value = config[name]
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
                fail(name, f"must be an integer >= {minimum}")
            config[name] = int(value)
        limit = cls.max_controlled_vehicles
        if limit is not None and config["controlled_vehicles"] > limit:
            fail("controlled_vehicles", f"must be <= {limit} (the spawn points this env has)")
        positive = ["perception_distance", "length_scale", "velocity_scale", "duration"]
        positive += ["policy_frequency", "simulation_frequency"]
        for name in positive:
            value = config[name]
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                fail(name, "must be a number > 0")
            if not (math.isfinite(value) and value > 0):
                fail(name, "must be a finite number > 0")
        if config["simulation_frequency"] < config["policy_frequency"]:
            fail("simulation_frequency", f"must be >= policy_frequency={config['policy_frequency']!r}")
        if config["origin"] is not None:
            origin = np.asarray(config["origin"], dtype=np.float64)
            if origin.shape != (2,) or not np.all(np.isfinite(origin)):
                fail("origin", "must be None or two finite numbers (x, y) in metres")
            config["origin"] = (float(origin[0]), float(origin[1]))
        action = config["action"]
        if not isinstance(action, Mapping) or action.get("type") not in AGENT_ACTION_TYPES:
            fail("action", f"must be a highway-env action config dict with 'type' in {AGENT_ACTION_TYPES}")
        if "spawn_distance" in config and not (
            math.isfinite(config["spawn_distance"]) and config["spawn_distance"] >= 0
        ):
            fail("spawn_distance", "must be a finite number >= 0")

    # -- spaces -------------------------------------------------------------------------------
    @property
    def n_agents(self) -> int:
        """Number of controlled vehicles (agents)."""
        return int(self.config["controlled_vehicles"])

    @property
    def max_episode_steps(self) -> int:
        """Episode length in policy steps: ``ceil(duration * policy_frequency)``."""
        return episode_length(self.config)

    def define_spaces(self) -> None:
        """Graph observations and per-agent actions; the space objects are kept while their shapes hold."""
        self.observation_type = VehicleGraphObservation(self)
        self.action_type = MultiAgentAction(self, action_config=dict(self.config["action"]))
        agent_action_space = action_factory(self, self.config["action"]).space()
        key = (self.n_agents, self.observation_type.n_nodes, repr(agent_action_space))
        if key != self._space_key:  # the same objects across resets, so that seeding them sticks
            self._space_key = key
            self.agent_action_space = agent_action_space
            self.action_space = team_action_space(agent_action_space, self.n_agents)
            self.agent_observation_space = self.observation_type.agent_space()
            self.observation_space = self.observation_type.space()

    # -- episode ------------------------------------------------------------------------------
    def _reset(self) -> None:
        self.policy_steps = 0
        super()._reset()  # upstream: _make_road, then _make_vehicles
        if self.config["origin"] is not None:
            self.road_origin = np.asarray(self.config["origin"], dtype=np.float64)
        else:
            if self._road_centre is None:  # the road is rebuilt identically every reset
                self._road_centre = road_centre(self.road.network)
            self.road_origin = self._road_centre
        if len(self.controlled_vehicles) != self.n_agents:
            raise RuntimeError(
                f"{self.env_id} placed {len(self.controlled_vehicles)} controlled vehicles, "
                f"expected controlled_vehicles={self.n_agents}"
            )

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Step the team: one action per agent, stacked (``(A, 1)`` steering or ``(A,)`` meta-actions).

        :return: the stacked graphs, the team reward (mean of the agents' rewards), terminated
            (any agent's own terminal condition: the episode ends for all), truncated (the
            episode length reached) and info with ``agents_rewards``, ``agents_terminated``,
            ``agents_reward_terms`` (upstream's reward terms per agent), ``agents_crashed``,
            ``agents_on_road`` and ``agents_speeds``.
        :raises ValueError: for a wrong shape, a non-finite or out-of-range action.
        :raises RuntimeError: before the first reset.
        """
        if self.road is None or not self.controlled_vehicles:
            raise RuntimeError("step() called before reset()")
        actions = self.split_actions(action)
        self.time += 1 / self.config["policy_frequency"]
        self._simulate(actions)
        self.policy_steps += 1
        obs = self.observation_type.observe()
        rewards = tuple(self._agent_reward(a, v) for a, v in zip(actions, self.controlled_vehicles))
        agents_terminated = tuple(self._agent_is_terminal(v) for v in self.controlled_vehicles)
        terminated = any(agents_terminated)
        truncated = self._is_truncated()
        info = self._info(obs, actions)
        info["agents_rewards"] = rewards
        info["agents_terminated"] = agents_terminated
        info["agents_reward_terms"] = tuple(
            self._agent_reward_terms(a, v) for a, v in zip(actions, self.controlled_vehicles)
        )
        if self.render_mode == "human":
            self.render()
        return obs, float(np.mean(rewards)), terminated, truncated, info

    def split_actions(self, action: Any) -> tuple[Any, ...]:
        """Validate a stacked team action and split it into upstream's tuple of per-agent actions.

        :raises ValueError: for a wrong shape, a non-finite or out-of-range action.
        """
        n, space = self.n_agents, self.agent_action_space
        if isinstance(space, spaces.Discrete):
            array = np.asarray(action)
            if array.shape != (n,) or not np.issubdtype(array.dtype, np.integer):
                raise ValueError(
                    f"{self.env_id} actions must be {n} integers, one meta-action per agent, got {action!r}"
                )
            if np.any(array < space.start) or np.any(array >= space.start + space.n):
                raise ValueError(f"{self.env_id} actions must lie in [0, {space.n}), got {array.tolist()}")
            return tuple(int(a) for a in array)
        array = np.asarray(action, dtype=np.float32)
        expected = (n, *space.shape)
        if array.shape != expected:
            raise ValueError(
                f"{self.env_id} actions must have shape {expected} (one row per agent), got {array.shape}"
            )
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{self.env_id} actions must be finite, got {array.tolist()}")
        return tuple(array[i] for i in range(n))

    def _is_terminated(self) -> bool:
        return any(self._agent_is_terminal(v) for v in self.controlled_vehicles)

    def _is_truncated(self) -> bool:
        return self.policy_steps >= self.max_episode_steps

    def _reward(self, action: Any) -> float:
        actions = self.split_actions(action) if not isinstance(action, tuple) else action
        return float(np.mean([self._agent_reward(a, v) for a, v in zip(actions, self.controlled_vehicles)]))

    def _info(self, obs: Any, action: Any = None) -> dict[str, Any]:
        return {
            "agents_crashed": tuple(bool(v.crashed) for v in self.controlled_vehicles),
            "agents_on_road": tuple(bool(v.on_road) for v in self.controlled_vehicles),
            "agents_speeds": tuple(float(v.speed) for v in self.controlled_vehicles),
        }

    def render(self) -> np.ndarray | None:
        """highway-env's renderer (``rgb_array`` frames also under ``SDL_VIDEODRIVER=dummy``)."""
        if self.render_mode == "rgb_array" and self.viewer is None:
            self.viewer = EnvViewer(self)
            # highway-env stops drawing when SDL_VIDEODRIVER=dummy (headless setups and mpe2's
            # tests set it), yet off-screen surfaces draw fine there: a blank GIF otherwise
            self.viewer.enabled = True
        return super().render()

    # -- per-agent upstream terms -------------------------------------------------------------
    @contextmanager
    def as_ego(self, vehicle: Vehicle) -> Iterator[None]:
        """Make ``vehicle`` the env's ``vehicle`` (first controlled vehicle) for upstream code.

        Upstream's ``_reward``, ``_rewards`` and ``_is_terminated`` read ``self.vehicle`` and
        ``self.config`` only, so inside this context they are ``vehicle``'s own.
        """
        vehicles = self.controlled_vehicles
        self.controlled_vehicles = [vehicle]
        try:
            yield
        finally:
            self.controlled_vehicles = vehicles

    def _agent_reward(self, action: Any, vehicle: Vehicle) -> float:
        """Upstream's reward with ``vehicle`` as the ego and ``action`` as its action."""
        with self.as_ego(vehicle):
            return float(super()._reward(action))

    def _agent_reward_terms(self, action: Any, vehicle: Vehicle) -> dict[str, float]:
        """Upstream's reward terms (``_rewards``) of ``vehicle``."""
        with self.as_ego(vehicle):
            return {name: float(value) for name, value in super()._rewards(action).items()}

    def _agent_is_terminal(self, vehicle: Vehicle) -> bool:
        """Upstream's terminal condition of ``vehicle``."""
        with self.as_ego(vehicle):
            return bool(super()._is_terminated())


def episode_length(config: Mapping[str, Any]) -> int:
    """Episode length in policy steps of a config: ``ceil(duration * policy_frequency)``.

    Counted in whole steps because upstream's ``time >= duration`` on accumulated float time
    overshoots (300 s in steps of 0.2 s sums to 299.99..., so upstream's racetrack runs 1501).
    """
    return math.ceil(config["duration"] * config["policy_frequency"] - 1e-9)


def team_action_space(agent_space: spaces.Space, n_agents: int) -> spaces.Space:
    """One row per agent: ``Box(low, high, (A, *shape))`` or ``MultiDiscrete([n] * A)``."""
    if isinstance(agent_space, spaces.Box):
        low = np.broadcast_to(agent_space.low, (n_agents, *agent_space.shape))
        high = np.broadcast_to(agent_space.high, (n_agents, *agent_space.shape))
        return spaces.Box(low, high, (n_agents, *agent_space.shape), agent_space.dtype)
    if isinstance(agent_space, spaces.Discrete) and agent_space.start == 0:
        return spaces.MultiDiscrete(np.full(n_agents, agent_space.n, dtype=np.int64))
    raise TypeError(f"per-agent action space must be a Box or a Discrete starting at 0, got {agent_space!r}")


class MultiAgentRacetrackEnv(MultiAgentHighwayMixin, RacetrackEnv):
    """``Racetrack-v0``: N vehicles steer around highway-env's racetrack; traffic as upstream.

    Per-agent action ``Box(-1, 1, (1,))``: steering in ``[-pi/4, pi/4]``, constant speed (the lane's
    10 m/s, upstream ``ContinuousAction(longitudinal=False, lateral=True)``). Per-agent reward
    (upstream): ``lmap(lane_centering_reward * 1 / (1 + 4 lateral^2) + action_reward * |a| +
    collision_reward * crashed, [collision_reward, 1], [0, 1]) * on_road``. Terminal: crashed
    or off the road. Episode: 1500 steps (300 s at 5 Hz).
    """

    env_id = "Racetrack-v0"

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        """Upstream's racetrack config plus the multi-agent keys (see module docstring)."""
        config = super().default_config()
        config.update(_COMMON_DEFAULTS)
        config["observation"] = dict(_COMMON_DEFAULTS["observation"])
        # the minimum distance between spawned vehicles [m] (two vehicle lengths)
        config["spawn_distance"] = 2 * Vehicle.LENGTH
        return config

    def _make_vehicles(self) -> None:
        """Upstream's scene, with controlled vehicles 1.. and the front vehicle spawned clear."""
        rng = self.np_random
        self.controlled_vehicles = []
        lane_index = ("a", "b", 0)
        for i in range(self.config["controlled_vehicles"]):
            for _ in range(100):
                if i == 0:  # upstream's ego, unchanged
                    lane_index = ("a", "b", int(rng.integers(2)))
                    longitudinal = rng.uniform(20, 50)
                else:  # anywhere along a random lane (upstream's 20-50 m overshoots short lanes)
                    lane_index = self.road.network.random_lane_index(rng)
                    longitudinal = rng.uniform(0, self.road.network.get_lane(lane_index).length)
                vehicle = self.action_type.vehicle_class.make_on_lane(
                    self.road, lane_index, speed=None, longitudinal=longitudinal
                )
                if vehicle.on_road and self._is_clear(vehicle.position):
                    break
            else:
                raise RuntimeError(
                    f"{self.env_id}: found no clear spawn point for controlled vehicle {i} in 100 tries; "
                    f"lower controlled_vehicles={self.config['controlled_vehicles']} or "
                    f"spawn_distance={self.config['spawn_distance']}"
                )
            self.controlled_vehicles.append(vehicle)
            self.road.vehicles.append(vehicle)

        if self.config["other_vehicles"] > 0:
            # upstream's front vehicle, on the first bend in the last controlled vehicle's lane
            for _ in range(10):
                vehicle = IDMVehicle.make_on_lane(
                    self.road,
                    ("b", "c", lane_index[-1]),
                    longitudinal=rng.uniform(low=0.0, high=self.road.network.get_lane(("b", "c", 0)).length),
                    speed=6.0 + rng.uniform(high=3.0),
                )
                if self._is_clear(vehicle.position):
                    self.road.vehicles.append(vehicle)
                    break
            # upstream's other vehicles: integers(other_vehicles) of them, 20 m clear
            for _ in repeat(None, rng.integers(self.config["other_vehicles"])):
                rand_lane_index = self.road.network.random_lane_index(rng)
                vehicle = IDMVehicle.make_on_lane(
                    self.road,
                    rand_lane_index,
                    longitudinal=rng.uniform(
                        low=0.0, high=self.road.network.get_lane(rand_lane_index).length
                    ),
                    speed=6.0 + rng.uniform(high=3.0),
                )
                if all(np.linalg.norm(vehicle.position - v.position) >= 20 for v in self.road.vehicles):
                    self.road.vehicles.append(vehicle)

    def _is_clear(self, position: np.ndarray) -> bool:
        distance = self.config["spawn_distance"]
        return all(np.linalg.norm(position - v.position) >= distance for v in self.road.vehicles)


#: Roundabout entries in ring order (south, east, north, west): access lane and straight-across exit.
ROUNDABOUT_ENTRIES: tuple[tuple[tuple[str, str], str], ...] = (
    (("ser", "ses"), "nxs"),
    (("eer", "ees"), "wxs"),
    (("ner", "nes"), "sxs"),
    (("wer", "wes"), "exs"),
)
#: Where controlled vehicles start along their access lane [m] (upstream's ego: 125) and the gap
#: between rounds of four.
ROUNDABOUT_SPAWN_LONGITUDINAL = 125.0
ROUNDABOUT_SPAWN_GAP = 20.0
ROUNDABOUT_ROWS = 4


class MultiAgentRoundaboutEnv(MultiAgentHighwayMixin, RoundaboutEnv):
    """``Roundabout-v0``: N vehicles cross highway-env's roundabout from its entries; traffic as upstream.

    Per-agent action ``Discrete(5)``: upstream's meta-actions ``LANE_LEFT, IDLE, LANE_RIGHT,
    FASTER, SLOWER`` over target speeds ``[0, 8, 16]`` m/s. Per-agent reward (upstream, with
    ``normalize_reward``): ``lmap(collision_reward * crashed + high_speed_reward * speed_index / 2
    + lane_change_reward * (a in {0, 2}), [collision_reward, high_speed_reward], [0, 1]) * on_road``.
    Terminal: crashed. Episode: 11 steps (11 s at 1 Hz).
    """

    env_id = "Roundabout-v0"
    max_controlled_vehicles = len(ROUNDABOUT_ENTRIES) * ROUNDABOUT_ROWS

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        """Upstream's roundabout config plus the multi-agent keys (see module docstring)."""
        config = super().default_config()
        config.update(_COMMON_DEFAULTS)
        config["observation"] = dict(_COMMON_DEFAULTS["observation"])
        # upstream's scene has 4 traffic vehicles: with up to 4 agents everyone sees everyone
        config["observed_vehicles"] = 7
        return config

    def _make_vehicles(self) -> None:
        """Upstream's scene (its ego is agent 0), plus agents 1.. on the other entries."""
        super()._make_vehicles()
        for i in range(1, self.config["controlled_vehicles"]):
            (origin, target), exit_ = ROUNDABOUT_ENTRIES[i % len(ROUNDABOUT_ENTRIES)]
            lane = self.road.network.get_lane((origin, target, 0))
            longitudinal = ROUNDABOUT_SPAWN_LONGITUDINAL - ROUNDABOUT_SPAWN_GAP * (
                i // len(ROUNDABOUT_ENTRIES)
            )
            vehicle = self.action_type.vehicle_class(
                self.road, lane.position(longitudinal, 0.0), speed=8.0, heading=lane.heading_at(longitudinal)
            )
            vehicle.plan_route_to(exit_)
            self.road.vehicles.append(vehicle)
            self.controlled_vehicles.append(vehicle)
