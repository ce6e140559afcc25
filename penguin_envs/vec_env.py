"""The team ``gymnasium.Env`` and the agent-slots SB3 VecEnv for parameter-shared PPO.

Data flows one way::

    MPECore ──► TeamEnv (gymnasium.make(ID)) ──► DummyVecEnv / SubprocVecEnv (SB3 or rl-zoo)
                                                   └──► AgentSlotsVecEnv: one slot per agent per copy

Why our own VecEnv and not SuperSuit's ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1``
(SuperSuit 3.11, read from ``supersuit/vector/``): its SB3 wrapper merges ``truncated`` into
``dones`` and never sets ``info["TimeLimit.truncated"]``, so SB3 treats the ``max_cycles`` cut-off
as a true terminal and does not bootstrap; it has no ``seed()``, so ``PPO(..., seed=0)`` raises
AttributeError; it records no episode statistics; and it goes through PettingZoo's per-agent dicts.
SuperSuit is therefore not used at all (except as the baseline of :mod:`penguin_envs.bench_env`).
:class:`AgentSlotsVecEnv` is instead a thin ``VecEnvWrapper`` over SB3's own VecEnvs, which already
flag truncation and keep the terminal observation correctly; it only reshapes.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from penguin_envs.highway import HIGHWAY_IDS
from penguin_envs.mpe.core import ACTION_BOUND, MPECore
from penguin_envs.registry import make_config

#: Simulation backends of :func:`make_vec_env`: mpe2's own physics, or all copies stepped at once
#: with numpy (:mod:`penguin_envs.mpe.batched`, MPE IDs only, checked step for step against mpe2).
BACKENDS = ("mpe2", "batched")


def stack_space(space: spaces.Space, n: int) -> spaces.Space:
    """The space of ``n`` stacked samples of ``space`` (a Box, or a Dict of Boxes)."""
    if isinstance(space, spaces.Dict):
        return spaces.Dict({key: stack_space(sub, n) for key, sub in space.spaces.items()})
    if isinstance(space, spaces.Box):
        low = np.broadcast_to(space.low, (n, *space.shape))
        high = np.broadcast_to(space.high, (n, *space.shape))
        return spaces.Box(low, high, (n, *space.shape), space.dtype)  # type: ignore[arg-type]
    raise TypeError(f"can only stack Box or Dict-of-Box spaces, got {space!r}")


class TeamEnv(gym.Env):
    """The whole team of an MPE variant as one ``gymnasium.Env`` (highway-env's multi-agent style).

    - observation: the agents' graphs stacked, a Dict of ``positions (A, N, 2)``,
      ``vectors (A, N, 1, 2)``, ``features (A, N, 4)``, ``mask (A, N)`` (float32);
    - action: ``Box(-1000, 1000, (A, 2))``, one 2-D force per agent, each clipped by its norm to 1;
    - reward: the team reward, the mean of the agents' rewards (as highway-env's cooperative envs);
    - info: ``"agents_rewards"`` (tuple of each agent's own reward) and ``"agents_terminated"``.

    This is what ``gymnasium.make(ID)`` returns and what rl-zoo builds;
    :class:`AgentSlotsVecEnv` turns a VecEnv of these into one SB3 slot per agent.

    :param env_id: one of :data:`penguin_envs.ENV_IDS`.
    :param render_mode: None, ``"rgb_array"`` or ``"human"``.
    :param kwargs: keyword arguments of the variant (see :func:`penguin_envs.registry.default_config`).
    """

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(self, env_id: str = "Spread-v0", render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        self.core = MPECore(env_id, render_mode=render_mode, **kwargs)
        self.render_mode = render_mode
        self.n_agents = self.core.n_agents
        self.agents = list(self.core.agents)
        self.observation_space = stack_space(self.core.observation_space, self.n_agents)
        self.action_space = spaces.Box(-ACTION_BOUND, ACTION_BOUND, (self.n_agents, 2), np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode (seeding first if ``seed`` is given); ``options`` is ignored."""
        obs = self.core.reset(seed=seed)
        self._np_random = self.core.np_random  # one generator: gymnasium's is the simulator's
        return obs, {}

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Step the team with one force per agent (shape ``(A, 2)``).

        :raises ValueError: for a wrong shape or a non-finite action.
        """
        obs, rewards, terminated, truncated = self.core.step(action)
        info = {
            "agents_rewards": tuple(float(r) for r in rewards),
            "agents_terminated": (terminated,) * self.n_agents,
        }
        if self.render_mode == "human":
            self.render()
        return obs, float(np.mean(rewards)), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """mpe2's renderer."""
        return self.core.render()

    def close(self) -> None:
        """Release the renderer (idempotent)."""
        self.core.close()


def _slice_space(space: spaces.Space) -> spaces.Space:
    """The per-agent space of a space whose arrays have a leading agent axis."""
    if isinstance(space, spaces.Dict):
        return spaces.Dict({key: _slice_space(sub) for key, sub in space.spaces.items()})
    if isinstance(space, spaces.Box):
        return spaces.Box(space.low[0], space.high[0], space.shape[1:], space.dtype)  # type: ignore[arg-type]
    if _is_team_multi_discrete(space):  # one Discrete(n) per agent (highway meta-actions)
        return spaces.Discrete(int(space.nvec[0]))  # type: ignore[attr-defined]
    raise TypeError(f"AgentSlotsVecEnv needs Box or Dict-of-Box team spaces, got {space!r}")


def _is_team_multi_discrete(space: spaces.Space) -> bool:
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

    :param venv: VecEnv of team envs (e.g. ``DummyVecEnv`` of ``gymnasium.make(ID)``).
    :param flatten: concatenate each agent's graph into one flat float32 vector (keys in the
        observation space's order, each C-flattened), for SB3's ``MlpPolicy``.
    """

    def __init__(self, venv: VecEnv, flatten: bool = False) -> None:
        act_space = venv.action_space
        team_box = isinstance(act_space, spaces.Box) and len(act_space.shape) >= 2
        if not (team_box or _is_team_multi_discrete(act_space)):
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
            self._sizes = [int(np.prod(agent_obs_space.spaces[key].shape)) for key in self._keys]
        else:
            self._keys = None
            self._sizes = [int(np.prod(agent_obs_space.shape))]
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
        return [space.spaces[key] for key in self._keys] if self._keys is not None else [space]  # type: ignore

    # -- observations -------------------------------------------------------------------------
    def _to_slots(self, obs: VecEnvObs) -> VecEnvObs:
        """``(copies, A, ...)`` team arrays -> ``(copies * A, ...)`` slot arrays."""
        n = self.num_envs
        if self._keys is None:
            arrays = [np.asarray(obs)]
        else:
            arrays = [np.asarray(obs[key]) for key in self._keys]  # type: ignore[index]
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

        :raises ValueError: for a wrong shape.
        """
        actions = np.asarray(actions)
        expected = (self.num_envs, *self.action_space.shape)  # type: ignore[misc]
        if actions.shape != expected:
            raise ValueError(
                f"actions must have shape {expected} ({self.n_copies} copies x {self.n_agents} agents, "
                f"one force each), got {actions.shape}"
            )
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
    backend: str = "mpe2",
    flatten_obs: bool = False,
    vec_env_cls: type[VecEnv] | None = None,
    vec_env_kwargs: dict[str, Any] | None = None,
    **kwargs: Any,
) -> VecEnv:
    """An SB3 VecEnv of ``n_envs`` copies of ``env_id`` with one slot per agent per copy.

    ``num_envs`` is ``n_envs * n_agents``; SB3 counts one timestep per agent-step.

    :param env_id: one of :data:`penguin_envs.ENV_IDS` or :data:`penguin_envs.HIGHWAY_IDS`.
    :param n_envs: number of independent copies of the team.
    :param seed: copies are seeded ``seed, seed + 1, ...`` at the first reset (and the action
        space is seeded); None leaves them random. ``PPO(..., seed=s)`` re-seeds the same way.
    :param backend: simulator: ``"mpe2"`` (an :class:`AgentSlotsVecEnv` over mpe2's own physics) or
        ``"batched"`` (a :class:`~penguin_envs.mpe.batched.BatchedMPEVecEnv`: the same physics,
        observations, rewards and infos, all copies stepped at once; MPE IDs only, without
        ``vec_env_cls``/``vec_env_kwargs``).
    :param flatten_obs: flat vector observations for ``MlpPolicy`` instead of graph dicts.
    :param vec_env_cls: VecEnv class of the copies (default ``DummyVecEnv``; ``SubprocVecEnv`` works).
    :param vec_env_kwargs: keyword arguments of ``vec_env_cls``.
    :param kwargs: keyword arguments of the variant (see :func:`penguin_envs.registry.default_config`).
    :raises ValueError: for an unknown ID, backend or ``n_envs < 1``.
    :raises TypeError: for an unknown keyword argument.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; available backends: {', '.join(BACKENDS)}")
    if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
        raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
    if backend == "batched":
        if env_id in HIGHWAY_IDS:
            raise ValueError(
                f"backend='batched' implements only the MPE IDs; {env_id!r} needs backend='mpe2'"
            )
        if vec_env_cls is not None or vec_env_kwargs:
            raise ValueError("backend='batched' steps all copies in one process: vec_env_cls does not apply")
        from penguin_envs.mpe.batched import BatchedMPEVecEnv

        batched = BatchedMPEVecEnv(env_id, n_envs=int(n_envs), flatten=flatten_obs, **kwargs)
        if seed is not None:
            batched.seed(seed)
            batched.action_space.seed(seed)
        return batched
    if env_id in HIGHWAY_IDS:  # highway-env adapters: their own team-env classes, same conventions
        from penguin_envs.highway import env_class

        env_class(env_id).make_config(**kwargs)  # fail here, not in a subprocess, on a bad kwarg
        team_env: Callable[..., gym.Env] = env_class(env_id)
    else:
        make_config(env_id, **kwargs)  # fail here, not in a subprocess, on a bad ID or kwarg
        team_env = partial(TeamEnv, env_id)
    env_fns: list[Callable[[], gym.Env]] = [partial(team_env, **kwargs) for _ in range(int(n_envs))]
    venv = (vec_env_cls or DummyVecEnv)(env_fns, **(vec_env_kwargs or {}))  # type: ignore[call-arg]
    slots = AgentSlotsVecEnv(venv, flatten=flatten_obs)
    if seed is not None:
        slots.seed(seed)
        slots.action_space.seed(seed)
    return slots
