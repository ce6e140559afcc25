"""PettingZoo plumbing shared by the MPE and highway ParallelEnv views of a team env."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from penguin_envs.graph import split_by_agent


class TeamParallelEnv(ParallelEnv):
    """A ParallelEnv whose agents all act every step and end together, with graph observations.

    Subclasses build their simulator, call :meth:`_set_agents`, and implement ``reset``,
    ``step`` (using :meth:`_check_actions` and :meth:`_end_step`), ``render`` and ``close``.
    """

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "is_parallelizable": True}
    render_mode: str | None

    def _set_agents(
        self, agents: list[str], observation_space: spaces.Space, action_space: spaces.Space
    ) -> None:
        self.possible_agents = list(agents)
        self.agents: list[str] = []
        # the same space objects every call (PettingZoo's seeding contract)
        self.observation_spaces = {agent: observation_space for agent in self.possible_agents}
        self.action_spaces = {agent: action_space for agent in self.possible_agents}

    def observation_space(self, agent: str) -> spaces.Space:
        """The graph observation space of ``agent``."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        """The action space of ``agent``."""
        return self.action_spaces[agent]

    def _check_actions(self, actions: dict[str, Any]) -> None:
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        if set(actions) != set(self.agents):
            raise ValueError(
                f"actions must have one entry per agent {self.agents}, got keys {sorted(actions)}"
            )

    def _end_step(self, terminated: bool, truncated: bool) -> list[str]:
        """The agents that acted this step; the episode ends for all of them together."""
        agents = self.agents
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return agents

    def _split(
        self, obs: dict[str, np.ndarray], agents: list[str] | None = None
    ) -> dict[str, dict[str, np.ndarray]]:
        return split_by_agent(obs, self.possible_agents if agents is None else agents)
