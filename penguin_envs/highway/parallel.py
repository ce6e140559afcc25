"""The PettingZoo ParallelEnv view of a multi-agent highway env, with graph observations."""

from __future__ import annotations

from typing import Any

import numpy as np

from penguin_envs.highway.config import env_class
from penguin_envs.team import TeamParallelEnv


class HighwayGraphParallelEnv(TeamParallelEnv):
    """A PettingZoo ParallelEnv whose agents ``agent_0 ..`` are the controlled vehicles.

    Each observation is one vehicle's graph (:mod:`penguin_envs.highway.observation`); each
    action is that vehicle's upstream action (``Box(-1, 1, (1,))`` steering or ``Discrete(5)``
    meta-action). All agents end together (the team env's crash policy): ``terminated`` for all
    on the step any of them crashes (or, on the racetrack, leaves the road), ``truncated`` for
    all at the episode length. ``infos[agent]`` holds that vehicle's upstream reward terms.

    :param env_id: ``"Racetrack-v0"`` or ``"Roundabout-v0"``.
    :param render_mode: None, ``"rgb_array"`` or ``"human"``.
    :param kwargs: keyword arguments of the env.
    """

    def __init__(self, env_id: str, render_mode: str | None = None, **kwargs: Any) -> None:
        self.team = env_class(env_id)(render_mode=render_mode, **kwargs)
        self.metadata = {**self.metadata, "name": env_id, "render_fps": self.team.metadata.get("render_fps")}
        self.render_mode = render_mode
        agents = [f"agent_{i}" for i in range(self.team.n_agents)]
        self._set_agents(agents, self.team.agent_observation_space, self.team.agent_action_space)

    @property
    def max_cycles(self) -> int:
        """Episode length in steps (settable: sets ``duration`` to ``max_cycles / policy_frequency``)."""
        return self.team.max_episode_steps

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self.team.config["duration"] = int(value) / self.team.config["policy_frequency"]

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict[str, Any]]]:
        """Start an episode; ``options`` goes to highway-env (``{"config": {...}}`` reconfigures)."""
        obs, _ = self.team.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        return self._split(obs), {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Step with one action per live agent.

        :raises ValueError: for a missing or unknown agent, or a bad action.
        :raises RuntimeError: on a finished episode.
        """
        self._check_actions(actions)
        stacked = np.stack([np.asarray(actions[agent]) for agent in self.agents])
        obs, _, terminated, truncated, info = self.team.step(stacked)
        agents = self._end_step(terminated, truncated)
        return (
            self._split(obs, agents),
            {agent: info["agents_rewards"][i] for i, agent in enumerate(agents)},
            {agent: bool(terminated) for agent in agents},
            {agent: bool(truncated) for agent in agents},
            {
                agent: {
                    "reward_terms": info["agents_reward_terms"][i],
                    "own_terminal": info["agents_terminated"][i],
                }
                for i, agent in enumerate(agents)
            },
        )

    def render(self) -> np.ndarray | None:
        """highway-env's renderer."""
        return self.team.render()

    def close(self) -> None:
        """Close highway-env's viewer."""
        self.team.close()
