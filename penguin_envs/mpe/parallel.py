"""The PettingZoo ParallelEnv view of an MPE variant, with graph observations."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from penguin_envs.mpe.core import MPECore
from penguin_envs.team import TeamParallelEnv


class MPEGraphParallelEnv(TeamParallelEnv):
    """A PettingZoo ParallelEnv whose agents are the learning agents of an MPE variant.

    Each observation is one agent's graph (see :mod:`penguin_envs.graph`); each action is a 2-D
    force in ``Box(-1000, 1000, (2,))``, clipped by its norm to 1 inside the env. In tag the
    scripted evader is part of the world but not an agent here. All agents end together, at
    ``max_cycles``, with ``truncated`` set.

    :param env_id: one of :data:`penguin_envs.MPE_IDS`.
    :param render_mode: None, ``"rgb_array"`` or ``"human"``.
    :param kwargs: keyword arguments of the variant.
    """

    metadata: dict[str, Any] = {
        "render_modes": ["human", "rgb_array"],
        "is_parallelizable": True,
        "render_fps": 10,
    }

    def __init__(self, env_id: str = "Spread-v0", render_mode: str | None = None, **kwargs: Any) -> None:
        self.core = MPECore(env_id, render_mode=render_mode, **kwargs)
        self.metadata = {**self.metadata, "name": env_id}
        self.render_mode = render_mode
        self._set_agents(list(self.core.agents), self.core.observation_space, self.core.action_space)
        n_state = 4 * len(self.core.world.entities)
        self.state_space = spaces.Box(-np.inf, np.inf, (n_state,), np.float32)

    @property
    def max_cycles(self) -> int:
        """Episode length (settable; takes effect immediately)."""
        return self.core.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self.core.max_cycles = int(value)

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict[str, Any]]]:
        """Start an episode; ``options`` is accepted and ignored."""
        obs = self.core.reset(seed=seed)
        self.agents = list(self.possible_agents)
        return self._split(obs), {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Step with one force per live agent.

        :raises ValueError: for a missing or unknown agent, a wrong shape or a non-finite action.
        """
        self._check_actions(actions)
        forces = []
        for agent in self.agents:
            force = np.asarray(actions[agent], dtype=np.float64)
            if force.shape != (2,):
                raise ValueError(
                    f"the action of {agent} must be a 2-D force of shape (2,), got shape {force.shape}"
                )
            forces.append(force)
        obs, rewards, terminated, truncated = self.core.step(np.stack(forces))
        agents = self._end_step(terminated, truncated)
        return (
            self._split(obs, agents),
            {agent: float(r) for agent, r in zip(agents, rewards)},
            {agent: terminated for agent in agents},
            {agent: truncated for agent in agents},
            {agent: {} for agent in agents},
        )

    def state(self) -> np.ndarray:
        """Global state: positions then velocities of every world entity (including the evader)."""
        return self.core.flat_state()

    def render(self) -> np.ndarray | None:
        """mpe2's renderer."""
        return self.core.render()

    def close(self) -> None:
        """Release the renderer."""
        self.core.close()
