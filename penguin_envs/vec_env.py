"""The agent-slots SB3 VecEnv for parameter-shared PPO, for every env family.

Data flows one way::

    family's team env (gymnasium.make(ID)) ──► DummyVecEnv / SubprocVecEnv (SB3 or rl-zoo)
                                                 └──► AgentSlotsVecEnv: one slot per agent per copy

Why our own VecEnv and not SuperSuit's ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1``
(SuperSuit 3.11, read from ``supersuit/vector/``): its SB3 wrapper merges ``truncated`` into
``dones`` and never sets ``info["TimeLimit.truncated"]``, so SB3 treats the ``max_cycles`` cut-off
as a true terminal and does not bootstrap; it has no ``seed()``, so ``PPO(..., seed=0)`` raises
AttributeError; it records no episode statistics; and it goes through PettingZoo's per-agent dicts.
SuperSuit is therefore not used at all (except as the baseline of :mod:`sb3_penguin.experiments.bench_envs`).
:class:`AgentSlotsVecEnv` is instead a thin ``VecEnvWrapper`` over SB3's own VecEnvs, which already
flag truncation and keep the terminal observation correctly; it only reshapes.
"""

from __future__ import annotations

import inspect
import time
import warnings
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any, Protocol, TypeGuard, cast, runtime_checkable

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from penguin_envs.families import family_of, load


@runtime_checkable
class TeamEnv(Protocol):
    """The whole team of one env copy as one ``gymnasium.Env``: what ``gymnasium.make(ID)`` returns.

    :class:`AgentSlotsVecEnv` wraps a VecEnv of these. Each ID's team env
    (:class:`~penguin_envs.mpe.team.MPETeamEnv`,
    :class:`~penguin_envs.highway.envs.MultiAgentRacetrackEnv`,
    :class:`~penguin_envs.highway.envs.MultiAgentRoundaboutEnv`) offers:

    - ``observation_space``: the agents' spaces stacked, every array with a leading agent axis
      (a Dict of Box for the graph observations);
    - ``action_space``: the team's, ``Box(n_agents, ...)`` or ``MultiDiscrete([n] * n_agents)``,
      one row per agent;
    - ``reset(seed=..., options=...)``: ``(obs, info)``;
    - ``step(action)``: ``(obs, team_reward, terminated, truncated, info)``, the team reward the
      mean of the agents' rewards, ``info["agents_rewards"]`` each agent's own reward in agent
      order and ``info["agents_terminated"]`` each agent's terminal condition; all agents act
      every step and their episode ends together;
    - ``render()`` and ``close()``.

    The unwrapped envs also have ``n_agents`` (the length of the agent axis); ``gymnasium.make``'s
    wrappers do not pass it on, so it is not part of this protocol. ``isinstance(env, TeamEnv)``
    checks that these members exist, not their signatures nor the info keys.
    """

    observation_space: spaces.Space
    action_space: spaces.Space

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Start an episode (seeding first if ``seed`` is given)."""
        ...

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step every agent with its row of ``action``."""
        ...

    def render(self) -> Any:
        """A frame (``render_mode="rgb_array"``), or None."""
        ...

    def close(self) -> None:
        """Release the simulator's resources."""
        ...


def _slice_space(space: spaces.Space) -> spaces.Space:
    """The per-agent space of a space whose arrays have a leading agent axis."""
    if isinstance(space, spaces.Dict):
        return spaces.Dict({key: _slice_space(sub) for key, sub in space.spaces.items()})
    if isinstance(space, spaces.Box):
        return spaces.Box(space.low[0], space.high[0], space.shape[1:], space.dtype)
    if _is_team_multi_discrete(space):  # one Discrete(n) per agent (highway meta-actions)
        return spaces.Discrete(int(space.nvec[0]))
    raise TypeError(f"AgentSlotsVecEnv needs Box or Dict-of-Box team spaces, got {space!r}")


def _is_team_multi_discrete(space: spaces.Space) -> TypeGuard[spaces.MultiDiscrete]:
    """``MultiDiscrete([n] * A)``: the team space of ``A`` agents with ``Discrete(n)`` each."""
    return (
        isinstance(space, spaces.MultiDiscrete)
        and space.nvec.ndim == 1
        and bool(np.all(space.nvec == space.nvec[0]))
        and bool(np.all(space.start == 0))
    )


class AgentSlotsVecEnv(VecEnvWrapper):
    """One SB3 slot per agent per copy, over a VecEnv of team envs, for parameter-shared PPO.

    The wrapped VecEnv's observations and actions carry a leading agent axis (as :class:`TeamEnv`'s
    do) and its infos carry ``"agents_rewards"``. Slot ``k = copy * A + agent``:

    - reward: that agent's own reward;
    - done: the copy's done; ``TimeLimit.truncated`` is the copy's (SB3 bootstraps from it);
    - ``terminal_observation``: that agent's slice of the copy's terminal observation;
    - ``episode``: ``{"r": agent's return, "l": length, "t": seconds}`` at the end of each episode,
      so SB3 logs ``ep_rew_mean`` as the mean per-agent return (a Monitor's team-level ``episode``
      entry, as rl-zoo adds, is replaced).

    Seeding and options go to the wrapped VecEnv (one seed per copy). ``get_attr`` and
    ``env_is_wrapped`` answer per slot; ``set_attr`` and ``env_method`` act once per copy.

    Use it as rl-zoo's ``vec_env_wrapper``::

        SpreadBias-v0:
          vec_env_wrapper: penguin_envs.vec_env.AgentSlotsVecEnv   # or {...: {flatten: true}}

    :param venv: VecEnv of :class:`TeamEnv` (e.g. ``DummyVecEnv`` of ``gymnasium.make(ID)``).
    :param flatten: concatenate each agent's graph into one flat float32 vector (keys in the
        observation space's order, each C-flattened), for SB3's ``MlpPolicy``.
    """

    def __init__(self, venv: VecEnv, flatten: bool = False) -> None:
        act_space = venv.action_space
        # one test, so that the type checker knows act_space is a Box or a MultiDiscrete below
        if not (
            (isinstance(act_space, spaces.Box) and len(act_space.shape) >= 2)
            or _is_team_multi_discrete(act_space)
        ):
            raise ValueError(
                f"AgentSlotsVecEnv needs a team action space Box(n_agents, ...) or MultiDiscrete([n] * n_agents) "
                f"(a penguin_envs team env); "
                f"got {act_space!r}"
            )
        self.venv = venv
        self.n_agents = int(act_space.shape[0])
        self.n_copies = venv.num_envs
        self.flatten = bool(flatten)
        self._team_obs_space = venv.observation_space
        agent_obs_space = _slice_space(venv.observation_space)
        if isinstance(agent_obs_space, spaces.Dict):
            self._keys: list[str] | None = list(agent_obs_space.spaces)
        else:
            self._keys = None
        self._sizes = [int(np.prod(s.shape)) for s in self._subspaces(agent_obs_space)]
        if self.flatten:
            low = np.concatenate([np.ravel(s.low) for s in self._subspaces(agent_obs_space)]).astype(
                np.float32
            )
            high = np.concatenate([np.ravel(s.high) for s in self._subspaces(agent_obs_space)]).astype(
                np.float32
            )
            agent_obs_space = spaces.Box(low, high, low.shape, np.float32)
        self.class_attributes = dict(inspect.getmembers(self.__class__))
        VecEnv.__init__(self, self.n_copies * self.n_agents, agent_obs_space, _slice_space(act_space))
        self._returns = np.zeros((self.n_copies, self.n_agents))
        self._lengths = np.zeros(self.n_copies, dtype=np.int64)
        self._t_start = time.time()

    def _subspaces(self, space: spaces.Space) -> list[spaces.Box]:
        # graph observation spaces are a Dict of Box (self._keys) or one Box
        if self._keys is not None:
            return [cast(spaces.Box, cast(spaces.Dict, space).spaces[key]) for key in self._keys]
        return [cast(spaces.Box, space)]

    # -- observations -------------------------------------------------------------------------
    def _to_slots(self, obs: VecEnvObs) -> VecEnvObs:
        """``(copies, A, ...)`` team arrays -> ``(copies * A, ...)`` slot arrays."""
        n = self.num_envs
        if self._keys is None:
            arrays = [np.asarray(obs)]
        else:
            arrays = [np.asarray(cast(dict[str, np.ndarray], obs)[key]) for key in self._keys]  # Dict space
        if self.flatten:
            return np.concatenate([a.reshape(n, -1) for a in arrays], axis=1).astype(np.float32, copy=False)
        if self._keys is None:
            return arrays[0].reshape(n, *arrays[0].shape[2:])
        return {key: a.reshape(n, *a.shape[2:]) for key, a in zip(self._keys, arrays)}

    def _agent_slice(self, team_obs: Any, agent: int) -> Any:
        """One agent's observation from one copy's (unbatched) team observation."""
        if self._keys is None:
            arrays = [np.asarray(team_obs)[agent]]
        else:
            arrays = [np.asarray(team_obs[key])[agent] for key in self._keys]
        if self.flatten:
            return np.concatenate([a.ravel() for a in arrays]).astype(np.float32, copy=False)
        if self._keys is None:
            return arrays[0]
        return dict(zip(self._keys, arrays))

    # -- VecEnv API ---------------------------------------------------------------------------
    def reset(self) -> VecEnvObs:
        """Reset every copy (with the seeds and options set before, if any)."""
        obs = self.venv.reset()
        self._returns[:] = 0.0
        self._lengths[:] = 0
        self.reset_infos = [self.venv.reset_infos[k // self.n_agents] for k in range(self.num_envs)]
        return self._to_slots(obs)

    def step_async(self, actions: np.ndarray) -> None:
        """Send one action per slot, shape ``(num_envs, *action_space.shape)``.

        :raises ValueError: for a wrong shape, or a NaN or infinite action (naming its slot, copy
            and agent).
        """
        actions = np.asarray(actions)
        assert self.action_space.shape is not None  # a Box or a Discrete (shape ())
        expected = (self.num_envs, *self.action_space.shape)
        if actions.shape != expected:
            raise ValueError(
                f"actions must have shape {expected} ({self.n_copies} copies x {self.n_agents} agents, "
                f"one force each), got {actions.shape}"
            )
        if np.issubdtype(actions.dtype, np.inexact) and not np.all(np.isfinite(actions)):
            bad = np.flatnonzero(~np.isfinite(actions.reshape(self.num_envs, -1)).all(axis=1))
            where = "; ".join(
                f"slot {k} (copy {k // self.n_agents}, agent {k % self.n_agents}): {actions[k].tolist()}"
                for k in bad.tolist()
            )
            raise ValueError(f"actions must be finite (NaN or infinite in {where})")
        self.venv.step_async(actions.reshape(self.n_copies, self.n_agents, *actions.shape[1:]))

    def step_wait(self) -> VecEnvStepReturn:
        """Collect the copies' results and split them into slots."""
        obs, _, dones, infos = self.venv.step_wait()
        try:
            rewards = np.array([info["agents_rewards"] for info in infos], dtype=np.float64)
        except KeyError as error:
            raise KeyError("AgentSlotsVecEnv needs each team env to report info['agents_rewards']") from error
        self._returns += rewards
        self._lengths += 1
        slot_infos: list[dict[str, Any]] = []
        for copy, info in enumerate(infos):
            shared = {
                key: value
                for key, value in info.items()
                if key not in ("agents_rewards", "agents_terminated", "terminal_observation", "episode")
            }
            for agent in range(self.n_agents):
                slot_info = dict(shared)
                if dones[copy]:
                    if "terminal_observation" in info:
                        slot_info["terminal_observation"] = self._agent_slice(
                            info["terminal_observation"], agent
                        )
                    slot_info["episode"] = {
                        "r": float(self._returns[copy, agent]),
                        "l": int(self._lengths[copy]),
                        "t": round(time.time() - self._t_start, 6),
                    }
                slot_infos.append(slot_info)
            if dones[copy]:
                self._returns[copy] = 0.0
                self._lengths[copy] = 0
        if np.any(dones):
            self.reset_infos = [self.venv.reset_infos[k // self.n_agents] for k in range(self.num_envs)]
        return (
            self._to_slots(obs),
            rewards.astype(np.float32).reshape(-1),
            np.repeat(np.asarray(dones, dtype=bool), self.n_agents),
            slot_infos,
        )

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the copies (``seed + copy``) for the next reset."""
        return self.venv.seed(seed)

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """Options for the next reset: one dict for all, or one per slot (the first slot of each copy wins)."""
        if isinstance(options, list):
            options = [options[copy * self.n_agents] for copy in range(self.n_copies)]
        self.venv.set_options(options)

    def _copies(self, indices: VecEnvIndices) -> list[int]:
        return sorted({k // self.n_agents for k in self._get_indices(indices)})

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """An attribute of each slot's team env (repeated across the slots of a copy)."""
        values = self.venv.get_attr(attr_name)
        return [values[k // self.n_agents] for k in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute on the team envs of the given slots."""
        self.venv.set_attr(attr_name, value, self._copies(indices))

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a method once per team env of the given slots; returns one value per copy."""
        return self.venv.env_method(method_name, *method_args, indices=self._copies(indices), **method_kwargs)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """Whether each slot's team env is wrapped with ``wrapper_class``."""
        values = self.venv.env_is_wrapped(wrapper_class)
        return [values[k // self.n_agents] for k in self._get_indices(indices)]


def make_vec_env(
    env_id: str,
    n_envs: int = 1,
    seed: int | None = None,
    *,
    simulator: str | None = None,
    flatten_obs: bool = False,
    vec_env_cls: type[DummyVecEnv | SubprocVecEnv] | None = None,
    vec_env_kwargs: dict[str, Any] | None = None,
    backend: str | None = None,
    **kwargs: Any,
) -> VecEnv:
    """An SB3 VecEnv of ``n_envs`` copies of ``env_id`` with one slot per agent per copy.

    ``num_envs`` is ``n_envs * n_agents``; SB3 counts one timestep per agent-step.

    :param env_id: one of :data:`penguin_envs.ENV_IDS`.
    :param n_envs: number of independent copies of the team.
    :param seed: copies are seeded ``seed, seed + 1, ...`` at the first reset (and the action
        space is seeded); None leaves them random. ``PPO(..., seed=s)`` re-seeds the same way.
    :param simulator: one of the family's ``simulators`` (default: its first). MPE:
        ``"mpe2"`` (an :class:`AgentSlotsVecEnv` over mpe2's own physics) or ``"batched"`` (a
        :class:`~penguin_envs.mpe.batched_vec_env.BatchedMPEVecEnv`: the same physics,
        observations, rewards and infos, all copies stepped at once, without
        ``vec_env_cls``/``vec_env_kwargs``). Highway: ``"highway-env"``.
    :param flatten_obs: flat vector observations for ``MlpPolicy`` instead of graph dicts.
    :param vec_env_cls: VecEnv class of the copies (default ``DummyVecEnv``; ``SubprocVecEnv`` works).
    :param vec_env_kwargs: keyword arguments of ``vec_env_cls``.
    :param backend: deprecated; use ``simulator``.
    :param kwargs: keyword arguments of the env (see :func:`penguin_envs.default_config`).
    :raises ValueError: for an unknown ID, simulator or ``n_envs < 1``.
    :raises TypeError: for an unknown keyword argument, or both ``simulator`` and ``backend``.
    """
    if backend is not None:
        if simulator is not None:
            raise TypeError(
                f"got simulator={simulator!r} and backend={backend!r}; backend is deprecated, pass simulator only"
            )
        # scripts written against the keyword backend keep working
        warnings.warn("the keyword backend is deprecated; use simulator", DeprecationWarning, stacklevel=2)
        simulator = backend
    family = family_of(env_id)
    simulator = family.default_simulator if simulator is None else simulator
    own_vec_env = family.simulator_vec_env(
        env_id, simulator, vec_env_cls=vec_env_cls is not None or bool(vec_env_kwargs)
    )
    if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
        raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
    if own_vec_env is not None:
        venv: VecEnv = load(own_vec_env)(env_id, n_envs=int(n_envs), flatten=flatten_obs, **kwargs)
    else:
        family.make_config(env_id, **kwargs)  # fail here, not in a subprocess, on a bad kwarg
        # Every team env class is a gymnasium.Env, as SB3's VecEnvs require.
        team_env = cast(
            "Callable[[], gym.Env]",
            partial(family.team_env_class(env_id), **family.team_env_kwargs(env_id), **kwargs),
        )
        venv = AgentSlotsVecEnv(
            (vec_env_cls or DummyVecEnv)([team_env] * int(n_envs), **(vec_env_kwargs or {})),
            flatten=flatten_obs,
        )
    if seed is not None:
        venv.seed(seed)
        venv.action_space.seed(seed)
    return venv
