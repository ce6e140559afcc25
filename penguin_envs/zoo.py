"""rl-baselines3-zoo integration: evaluation in agent-steps and team episodes.

rl-zoo's ``EvalCallback`` assumes one VecEnv slot per env copy. With
:class:`~penguin_envs.vec_env.AgentSlotsVecEnv` a step of ``n_envs`` team copies is
``n_envs * n_agents`` agent-steps (SB3's ``num_timesteps``), and every team episode ends in
``n_agents`` slots at once. Left alone, ``--eval-freq F`` evaluates every ``F * n_agents``
agent-steps and ``--eval-episodes N`` counts each team episode once per agent.

:class:`TeamEvaluation`, listed as the YAML's ``callback``, fixes both on rl-zoo's own
``EvalCallback`` (and optuna's ``TrialEvalCallback``) at the start of training:

- its ``eval_freq`` (already divided by ``n_envs`` by rl-zoo) is divided by ``n_agents`` too, so
  ``--eval-freq F`` evaluates every ``F`` agent-steps (rounded down to a whole number of
  VecEnv steps), as ``n_timesteps`` counts them;
- its eval env is seen through :class:`TeamEpisodesVecEnv`, so ``--eval-episodes N`` runs ``N``
  team episodes and reports each once. A team episode's return is the mean of its agents'
  returns, the quantity that training logs as ``ep_rew_mean``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from penguin_envs.vec_env import AgentSlotsVecEnv


def find_agent_slots(venv: VecEnv) -> AgentSlotsVecEnv | None:
    """The :class:`AgentSlotsVecEnv` in a chain of VecEnv wrappers, or ``None``."""
    while True:
        if isinstance(venv, AgentSlotsVecEnv):
            return venv
        if not isinstance(venv, VecEnvWrapper):
            return None
        venv = venv.venv


class TeamEpisodesVecEnv(VecEnvWrapper):
    """A view of an agent-slotted VecEnv with one env per team copy, for ``evaluate_policy``.

    Observations stay in slot layout (``n_copies * n_agents`` rows, what the shared policy
    predicts from) and actions are one per slot, but rewards, dones and infos come one per
    copy: the reward is the mean of the agents' rewards and, at the end of an episode,
    ``info["episode"]["r"]`` is the mean of the agents' returns (``"l"`` the team episode's
    length). ``num_envs`` is the number of copies, so SB3's ``evaluate_policy`` counts team
    episodes.

    :param venv: an :class:`AgentSlotsVecEnv`, or wrappers (without ``VecNormalize``) around one.
    :raises ValueError: if ``venv`` holds no :class:`AgentSlotsVecEnv`.
    """

    def __init__(self, venv: VecEnv) -> None:
        slots = find_agent_slots(venv)
        if slots is None:
            raise ValueError(f"TeamEpisodesVecEnv needs an AgentSlotsVecEnv, got {venv!r}")
        super().__init__(venv)
        self.n_agents = slots.n_agents
        self.n_copies = venv.num_envs // self.n_agents
        # evaluate_policy counts episodes per env: one env per team copy
        self.num_envs = self.n_copies

    def reset(self) -> VecEnvObs:
        """Reset every copy; the observations are the slots'."""
        obs = self.venv.reset()
        self.reset_infos = [self.venv.reset_infos[copy * self.n_agents] for copy in range(self.n_copies)]
        return obs

    def step_wait(self) -> VecEnvStepReturn:
        """Step every copy and merge each copy's slots into one team result."""
        obs, rewards, dones, infos = self.venv.step_wait()
        team_rewards = (
            np.asarray(rewards, dtype=np.float64).reshape(self.n_copies, self.n_agents).mean(axis=1)
        )
        team_dones = np.asarray(dones).reshape(self.n_copies, self.n_agents)[:, 0]
        team_infos: list[dict[str, Any]] = []
        for copy in range(self.n_copies):
            slot_infos = infos[copy * self.n_agents : (copy + 1) * self.n_agents]
            info = {key: value for key, value in slot_infos[0].items() if key != "terminal_observation"}
            if "episode" in info:
                info["episode"] = {
                    **info["episode"],
                    "r": float(np.mean([slot_info["episode"]["r"] for slot_info in slot_infos])),
                }
            team_infos.append(info)
        return obs, team_rewards.astype(np.float32), team_dones, team_infos


def _eval_callbacks(callback: BaseCallback) -> list[EvalCallback]:
    """The ``EvalCallback`` instances in a (nested) callback list."""
    if isinstance(callback, EvalCallback):
        return [callback]
    if isinstance(callback, CallbackList):
        return [found for child in callback.callbacks for found in _eval_callbacks(child)]
    return []


class TeamEvaluation(BaseCallback):
    """Make rl-zoo's evaluation count agent-steps and team episodes.

    List it in the rl-zoo YAML; it adapts the ``EvalCallback`` that ``--eval-freq`` and
    ``--eval-episodes`` create (see the module docstring), and does nothing without one::

        SpreadBias-v0:
          vec_env_wrapper: penguin_envs.vec_env.AgentSlotsVecEnv
          callback: penguin_envs.zoo.TeamEvaluation

    :param verbose: SB3's verbosity; ``1`` prints the adapted evaluation frequency.
    :raises ValueError: at the start of training, if the evaluated env is normalised by
        ``VecNormalize`` (its statistics could not be synchronised through the team view).
    """

    def __init__(self, verbose: int = 0) -> None:
        super().__init__(verbose)

    def _on_training_start(self) -> None:
        callback = self.locals.get("callback")
        slots = find_agent_slots(self.training_env)
        if callback is None or slots is None:
            return
        for evaluation in _eval_callbacks(callback):
            if (
                isinstance(evaluation.eval_env, TeamEpisodesVecEnv)
                or find_agent_slots(evaluation.eval_env) is None
            ):
                continue
            if self.model.get_vec_normalize_env() is not None or _has_vec_normalize(evaluation.eval_env):
                raise ValueError("TeamEvaluation does not support VecNormalize (normalize: true)")
            evaluation.eval_env = TeamEpisodesVecEnv(evaluation.eval_env)
            if evaluation.eval_freq > 0:
                evaluation.eval_freq = max(evaluation.eval_freq // slots.n_agents, 1)
            if self.verbose >= 1:
                print(
                    f"TeamEvaluation: evaluating {evaluation.n_eval_episodes} team episodes every "
                    f"{evaluation.eval_freq * self.training_env.num_envs} agent-steps"
                )

    def _on_step(self) -> bool:
        return True


def _has_vec_normalize(venv: VecEnv) -> bool:
    """Whether a chain of VecEnv wrappers holds a ``VecNormalize``."""
    while isinstance(venv, VecEnvWrapper):
        if isinstance(venv, VecNormalize):
            return True
        venv = venv.venv
    return False
