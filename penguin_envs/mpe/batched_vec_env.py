"""The batched MPE simulator as an SB3 VecEnv: one slot per agent per copy of a variant.

:class:`BatchedMPEVecEnv` is ``make_vec_env(ID, n_envs, simulator="batched")``. It holds one
:class:`~penguin_envs.mpe.physics.BatchedMPEWorld`, which steps every copy at once and matches the
``"mpe2"`` simulator bit for bit, and gives it the interface of that simulator: the slot layout,
``TimeLimit.truncated``, ``terminal_observation`` and ``episode`` infos of
:class:`~penguin_envs.vec_env.AgentSlotsVecEnv` over SB3's ``DummyVecEnv``, automatic resets, and
seeding copy ``c`` with ``seed + c`` as ``DummyVecEnv`` does.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from penguin_envs.graph import graph_space
from penguin_envs.mpe.config import get_variant, make_config
from penguin_envs.mpe.core import ACTION_BOUND
from penguin_envs.mpe.physics import BATCHED_BASES, BatchedMPEWorld
from penguin_envs.mpe.scenarios import NODE_TYPES


class BatchedCopy:
    """One copy of a :class:`BatchedMPEVecEnv`, as ``get_attr`` and ``env_method`` see it.

    Its ``reset(seed=...)`` answers as a :class:`~penguin_envs.vec_env.TeamEnv`'s does, with the
    copy's stacked team observation and ``{}``; ``get_state``/``set_state`` use the ``(E, 2)``
    arrays of :meth:`MPECore.get_state <penguin_envs.mpe.core.MPECore.get_state>`. Any other
    attribute (``step`` included: it steps every copy) is the batched env's own.

    :param venv: the batched env.
    :param index: the copy.
    """

    render_mode: str | None = None

    def __init__(self, venv: BatchedMPEVecEnv, index: int) -> None:
        self.venv = venv
        self.index = index

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Reset this copy only (seeding its generator first if ``seed`` is given)."""
        return self.venv.reset_copy(self.index, seed=seed), {}

    def get_state(self) -> dict[str, np.ndarray]:
        """Copy of this copy's ``p_pos`` and ``p_vel``, shape ``(E, 2)`` each."""
        return self.venv.get_state(self.index)

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Overwrite this copy's state."""
        self.venv.set_state(state, self.index)

    def render(self) -> None:
        """The batched simulator does not render (use ``simulator="mpe2"``)."""
        return None

    def close(self) -> None:
        """Nothing to release."""

    def __getattr__(self, name: str) -> Any:
        return getattr(self.venv, name)


class BatchedMPEVecEnv(VecEnv):
    """All copies of an MPE variant in one SB3 VecEnv, one slot per agent per copy, stepped at once.

    The interface is that of ``make_vec_env(ID, n_envs, simulator="mpe2")`` (an
    :class:`~penguin_envs.vec_env.AgentSlotsVecEnv` over a ``DummyVecEnv`` of
    :class:`~penguin_envs.vec_env.TeamEnv`): ``num_envs = n_envs * n_agents``, slot
    ``k = copy * n_agents + agent``; observations are graph dicts (or flat vectors with
    ``flatten=True``); each slot's reward is its agent's own reward; all slots of a copy are done
    together at ``max_cycles`` with ``info["TimeLimit.truncated"] = True``, the slot's
    ``terminal_observation`` and an ``episode`` entry ``{"r", "l", "t"}``; copies reset
    automatically; ``seed(s)`` seeds copy ``c`` with ``s + c`` at the next reset.

    :param env_id: one of :data:`penguin_envs.MPE_IDS`.
    :param n_envs: number of copies.
    :param flatten: flat float32 observations (for ``MlpPolicy``), as ``make_vec_env(flatten_obs=True)``.
    :param kwargs: keyword arguments of the variant (see :func:`penguin_envs.mpe.config.default_config`).
    :raises ValueError: for an ID whose base scenario this simulator does not implement, or a bad kwarg.
    """

    def __init__(
        self, env_id: str = "Spread-v0", n_envs: int = 1, flatten: bool = False, **kwargs: Any
    ) -> None:
        variant = get_variant(env_id)
        if variant.base not in BATCHED_BASES:
            raise ValueError(
                f"simulator='batched' implements only the MPE scenarios {BATCHED_BASES}; {env_id!r} has base "
                f"{variant.base!r}: use simulator='mpe2' or the ID's own simulator"
            )
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
        self.env_id = env_id
        self.variant = variant
        self.base = variant.base
        self.config = make_config(env_id, **kwargs)
        self.n_copies = int(n_envs)
        self.flatten = bool(flatten)
        #: The physics of every copy.
        self.world = BatchedMPEWorld(self.base, self.config, self.n_copies)
        self.n_agents = self.world.n_agents
        self._init_spaces()

        b = self.n_copies
        self._returns = np.zeros((b, self.n_agents))
        self._lengths = np.zeros(b, dtype=np.int64)
        self._t_start = time.time()
        self._actions: np.ndarray | None = None
        self._copy_seeds: list[int | None] = [None] * b
        self._copies = [BatchedCopy(self, k) for k in range(b)]
        super().__init__(self.n_copies * self.n_agents, self._slot_space, self._action_space)
        self.reset_infos = [{} for _ in range(self.num_envs)]

    # -- construction -------------------------------------------------------------------------
    def _init_spaces(self) -> None:
        agent_space = graph_space(self.world.n_nodes, len(NODE_TYPES), n_vectors=1)
        self._agent_obs_space = agent_space
        self._keys = list(agent_space.spaces)
        if self.flatten:
            # graph_space's sub-spaces are Boxes
            boxes = [cast(spaces.Box, agent_space.spaces[key]) for key in self._keys]
            low = np.concatenate([np.ravel(box.low) for box in boxes])
            high = np.concatenate([np.ravel(box.high) for box in boxes])
            self._slot_space: spaces.Space = spaces.Box(low, high, low.shape, np.float32)
        else:
            self._slot_space = agent_space
        self._action_space = spaces.Box(-ACTION_BOUND, ACTION_BOUND, (2,), np.float32)

    # -- properties ---------------------------------------------------------------------------
    @property
    def max_cycles(self) -> int:
        """Episode length (fixed at construction: pass ``max_cycles=`` to ``make_vec_env``)."""
        return self.world.max_cycles

    @property
    def steps(self) -> np.ndarray:
        """Steps taken in the current episode of each copy (a copy)."""
        return self.world.steps

    @property
    def entity_names(self) -> list[str]:
        """Names of the entities of a copy, in mpe2's ``world.entities`` order."""
        return self.world.entity_names

    # -- observations -------------------------------------------------------------------------
    def observe(self, dtype: type = np.float32, flatten: bool | None = None) -> VecEnvObs:
        """Slot observations of the current state of every copy (fresh arrays).

        :param dtype: dtype of ``positions`` and ``vectors`` (float32 as returned by :meth:`step`;
            float64 gives the un-rounded values, for equivalence tests).
        :param flatten: flat vectors (default: as constructed).
        """
        obs = self.world.observe(dtype)
        if self.flatten if flatten is None else flatten:
            n_slots = self.n_copies * self.n_agents
            return np.concatenate([obs[key].reshape(n_slots, -1) for key in self._keys], axis=1).astype(
                np.float32, copy=False
            )
        return {key: obs[key] for key in self._keys}

    def _slot_obs(self, obs: VecEnvObs, slot: int) -> Any:
        if isinstance(obs, dict):
            return {key: value[slot] for key, value in obs.items()}
        return obs[slot]

    # -- VecEnv API ---------------------------------------------------------------------------
    def reset(self) -> VecEnvObs:
        """Reset every copy (with the seeds set by :meth:`seed` before, if any)."""
        for k in range(self.n_copies):
            self.world.place(k, seed=self._copy_seeds[k])
        self._copy_seeds = [None] * self.n_copies  # seeds are used once, as DummyVecEnv's
        self._returns[:] = 0.0
        self._lengths[:] = 0
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self.observe()

    def reset_copy(self, index: int, seed: int | None = None) -> dict[str, np.ndarray]:
        """Reset copy ``index`` only and return its team observation (``(A, ...)`` graph arrays).

        As with ``env_method("reset")`` on the ``"mpe2"`` simulator, the slots' running episode
        statistics are not restarted; only :meth:`reset` restarts them.
        """
        return self.world.reset_copy(index, seed=seed)

    def step_async(self, actions: np.ndarray) -> None:
        """Send one 2-D force per slot, shape ``(num_envs, 2)``; each is clipped by its norm to 1.

        :raises ValueError: for a wrong shape.
        """
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs, 2):
            raise ValueError(
                f"actions must have shape ({self.num_envs}, 2) ({self.n_copies} copies x {self.n_agents} "
                f"agents, one force each), got {actions.shape}"
            )
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Step every copy, reset the copies that reached ``max_cycles``, and return slot arrays.

        :raises ValueError: for a NaN or infinite action, naming its slot, copy and agent.
        """
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        forces = np.asarray(self._actions, dtype=np.float64).reshape(self.n_copies, self.n_agents, 2)
        self._actions = None
        if not np.all(np.isfinite(forces)):
            copies, agents = np.nonzero(~np.isfinite(forces).all(axis=2))
            where = "; ".join(
                f"slot {copy * self.n_agents + agent} (copy {copy}, agent {agent}): {forces[copy, agent].tolist()}"
                for copy, agent in zip(copies.tolist(), agents.tolist(), strict=True)
            )
            raise ValueError(f"actions must be finite (NaN or infinite in {where})")
        rewards, truncated = self.world.step(forces)
        self._returns += rewards
        self._lengths += 1
        obs = self.observe()
        a = self.n_agents
        slot_truncated = np.repeat(truncated, a)
        infos: list[dict[str, Any]] = [{"TimeLimit.truncated": flag} for flag in slot_truncated.tolist()]
        if truncated.any():
            stamp = round(time.time() - self._t_start, 6)
            for k in np.flatnonzero(truncated).tolist():
                for agent in range(a):
                    slot = k * a + agent
                    infos[slot]["terminal_observation"] = self._slot_obs(obs, slot)
                    infos[slot]["episode"] = {
                        "r": float(self._returns[k, agent]),
                        "l": int(self._lengths[k]),
                        "t": stamp,
                    }
                self.world.place(k)
                self._returns[k] = 0.0
                self._lengths[k] = 0
            obs = self.observe()
            self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs, rewards.astype(np.float32).reshape(-1), slot_truncated, infos

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed the copies (``seed + copy``) for the next reset; returns one seed per copy."""
        if seed is None:
            # as SB3's VecEnv.seed: numpy's global generator, which set_random_seed seeds
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))  # noqa: NPY002
        self._copy_seeds = [seed + k for k in range(self.n_copies)]
        return list(self._copy_seeds)

    def close(self) -> None:
        """Nothing to release."""

    def get_images(self) -> Sequence[np.ndarray | None]:
        """The batched simulator does not render."""
        return [None] * self.n_copies

    def _copy_indices(self, indices: VecEnvIndices) -> list[int]:
        return sorted({slot // self.n_agents for slot in self._get_indices(indices)})

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """An attribute of each slot's copy (see :class:`BatchedCopy`)."""
        return [
            getattr(self._copies[slot // self.n_agents], attr_name) for slot in self._get_indices(indices)
        ]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the env; the copies share their configuration, so all of them see it."""
        setattr(self, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a :class:`BatchedCopy` method once per copy of the given slots; one value per copy."""
        return [
            getattr(self._copies[k], method_name)(*method_args, **method_kwargs)
            for k in self._copy_indices(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """No copy is a wrapped gymnasium env."""
        return [False] * len(list(self._get_indices(indices)))  # SB3 types it as an Iterable

    # -- state access (tests, diagnostics) ----------------------------------------------------
    def get_state(self, index: int | None = None) -> dict[str, np.ndarray]:
        """Copy of the world state of copy ``index`` (or of all copies): see
        :meth:`BatchedMPEWorld.get_state <penguin_envs.mpe.physics.BatchedMPEWorld.get_state>`."""
        return self.world.get_state(index)

    def set_state(self, state: dict[str, np.ndarray], index: int | None = None) -> None:
        """Overwrite the state of copy ``index`` (or of all copies): see
        :meth:`BatchedMPEWorld.set_state <penguin_envs.mpe.physics.BatchedMPEWorld.set_state>`."""
        self.world.set_state(state, index)

    def rng(self, index: int) -> np.random.Generator:
        """The random generator of copy ``index`` (placement and decoy noise)."""
        return self.world.rng(index)
