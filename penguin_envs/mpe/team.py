"""The whole team of an MPE variant as one ``gymnasium.Env``: what ``gymnasium.make(ID)`` builds."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from penguin_envs.graph import stack_space
from penguin_envs.mpe.core import ACTION_BOUND, MPECore


class MPETeamEnv(gym.Env):
    """The whole team of an MPE variant as one ``gymnasium.Env`` (highway-env's multi-agent style).

    - observation: the agents' graphs stacked, a Dict of ``positions (A, N, 2)``,
      ``vectors (A, N, 1, 2)``, ``features (A, N, 4)``, ``mask (A, N)`` (float32);
    - action: ``Box(-1000, 1000, (A, 2))``, one 2-D force per agent, each clipped by its norm to 1;
    - reward: the team reward, the mean of the agents' rewards (as highway-env's cooperative envs);
    - info: ``"agents_rewards"`` (tuple of each agent's own reward) and ``"agents_terminated"``.

    This is what ``gymnasium.make(ID)`` returns and what rl-zoo builds;
    :class:`AgentSlotsVecEnv` turns a VecEnv of these into one SB3 slot per agent.

    :param env_id: one of :data:`penguin_envs.MPE_IDS`.
    :param render_mode: None, ``"rgb_array"`` or ``"human"``.
    :param kwargs: keyword arguments of the variant (see :func:`penguin_envs.default_config`).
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
