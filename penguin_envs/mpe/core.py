"""The array-level simulator of one MPE variant: forces in, graph observations and rewards out.

:class:`MPECore` is what every way in (the PettingZoo ParallelEnv, the team ``gymnasium.Env`` and
the agent-slots VecEnv) drives. It owns an mpe2 ``SimpleEnv`` built on a scenario of
:mod:`penguin_envs.mpe.scenarios` and uses mpe2's own action mapping, physics and reward mixing
(``SimpleEnv._execute_world_step``). It does not use mpe2's per-agent observation functions or its
AEC turn-taking, which cost more than the physics: observations are built with numpy from
``entity.state.p_pos`` / ``p_vel`` directly.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from penguin_envs.graph import FEATURES, MASK, POSITIONS, VECTORS, graph_space
from penguin_envs.mpe.compat import TERMINAL_BEFORE_TIME_LIMIT, SimpleEnv
from penguin_envs.mpe.config import get_variant, make_config
from penguin_envs.mpe.render import MPERenderer
from penguin_envs.mpe.scenarios import NODE_TYPES, SELF, TEAMMATE, build_scenario

#: Half-width ``B`` of the per-axis action Box ``[-B, B]^2``.
#: The force actually applied is the action clipped by its *norm* to :data:`MAX_FORCE` (norm
#: clipping keeps the None variants exactly rotation-equivariant; a per-axis clip does not). B is
#: chosen so that SB3's own per-axis clipping of sampled actions (``np.clip(actions, low, high)``
#: in ``collect_rollouts``, which also makes the stored log-prob disagree with the executed action)
#: never cuts: a Gaussian policy would need ``|mean| + k * std > 1000``. B must stay finite
#: (SB3 asserts finite Box bounds) and moderate (``high - low`` must not overflow in float32).
#: Trade-off: squashed-output algorithms (SAC, TD3, gSDE with squashing) map ``[-1, 1]`` onto
#: ``[-B, B]``, which makes almost every action full force; use PPO/A2C, or rescale actions.
ACTION_BOUND = 1.0e3
#: Maximum norm of the applied force, in mpe2's action units (mpe2 then multiplies by ``accel``).
MAX_FORCE = 1.0


def clip_by_norm(forces: np.ndarray, max_norm: float = MAX_FORCE) -> np.ndarray:
    """Scale each row of ``forces`` (shape ``(..., 2)``) down to norm at most ``max_norm``."""
    norms = np.sqrt(np.sum(forces * forces, axis=-1, keepdims=True))
    return forces * np.minimum(1.0, max_norm / np.maximum(norms, 1e-300))


def forces_to_mpe_actions(forces: np.ndarray) -> np.ndarray:
    """Map 2-D forces (shape ``(A, 2)``) onto mpe2's continuous 5-slot action.

    mpe2's layout is ``[no_op, left, right, down, up]`` with ``u_x = a[2] - a[1]`` and
    ``u_y = a[4] - a[3]``, so the positive and negative parts of each component go to their own
    slot and mpe2 recovers the force exactly.
    """
    actions = np.zeros((len(forces), 5))
    actions[:, 1] = np.maximum(-forces[:, 0], 0.0)
    actions[:, 2] = np.maximum(forces[:, 0], 0.0)
    actions[:, 3] = np.maximum(-forces[:, 1], 0.0)
    actions[:, 4] = np.maximum(forces[:, 1], 0.0)
    return actions


def check_actions(actions: Any, n_agents: int) -> np.ndarray:
    """Validate a batch of forces and return it as float64 of shape ``(n_agents, 2)``.

    :raises ValueError: for a wrong shape or a non-finite entry.
    """
    try:
        forces = np.asarray(actions, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"actions must be numbers of shape ({n_agents}, 2), got {actions!r}") from error
    if forces.shape != (n_agents, 2):
        raise ValueError(
            f"actions must have shape ({n_agents}, 2): one 2-D force per agent; got shape {forces.shape}"
        )
    if not np.all(np.isfinite(forces)):
        raise ValueError(f"actions must be finite, got {forces.tolist()}")
    return forces


class MPECore:
    """One MPE variant as arrays: ``reset() -> obs`` and ``step(forces) -> obs, rewards, term, trunc``.

    Observations are stacked graphs, one per learning agent: a dict with
    ``positions (A, N, 2)``, ``vectors (A, N, 1, 2)`` (velocity), ``features (A, N, 4)`` (one-hot
    :data:`~penguin_envs.mpe.scenarios.NODE_TYPES`) and ``mask (A, N)``, all float32, in the format
    of :mod:`penguin_envs.graph`. Row ``i`` is agent ``i``'s graph: node 0 is agent ``i``, then its
    teammates in agent order, then the non-team entities (landmarks/obstacles, evader, decoys).
    Positions are absolute world positions (plus the Bias shift on non-team entities).

    :param env_id: one of :data:`penguin_envs.MPE_IDS`.
    :param render_mode: None, ``"rgb_array"`` (:mod:`penguin_envs.mpe.render`) or ``"human"``
        (mpe2's window).
    :param kwargs: keyword arguments of the variant (see :func:`penguin_envs.mpe.config.default_config`).
    """

    def __init__(self, env_id: str = "Spread-v0", render_mode: str | None = None, **kwargs: Any) -> None:
        self.env_id = env_id
        self.variant = get_variant(env_id)
        self.config = make_config(env_id, **kwargs)
        self.scenario, self.world = build_scenario(self.variant.base, self.config)
        # SimpleEnv supplies mpe2's action mapping, accel scaling, reward mixing and renderer
        self._mpe = SimpleEnv(
            scenario=self.scenario,
            world=self.world,
            max_cycles=self.config["max_cycles"],
            render_mode=render_mode,
            continuous_actions=True,
            local_ratio=self.config.get("local_ratio"),
        )
        self._mpe.metadata = {**SimpleEnv.metadata, "name": env_id}
        self.render_mode = render_mode
        self._renderer: MPERenderer | None = None
        self.max_cycles = int(self.config["max_cycles"])
        self.steps = 0

        self.learners = self.scenario.learning_agents(self.world)
        self.agents = [agent.name for agent in self.learners]
        self.n_agents = len(self.learners)
        others = self.scenario.other_nodes(self.world)
        # entity order of the observation arrays: the team, then the other nodes
        self._obs_entities = list(self.learners) + [entity for entity, _ in others]
        self.n_nodes = len(self._obs_entities)
        index = {id(agent): k for k, agent in enumerate(self.world.agents)}
        self._learner_slots = [index[id(agent)] for agent in self.learners]
        self._idle_action = np.zeros(5)

        a, n = self.n_agents, self.n_nodes
        # node order of agent i: itself, its teammates in order, then the other nodes
        self._perm = np.array([[i] + [j for j in range(a) if j != i] + list(range(a, n)) for i in range(a)])
        types = np.array([SELF] + [TEAMMATE] * (a - 1) + [node_type for _, node_type in others])
        self._features = np.eye(len(NODE_TYPES), dtype=np.float32)[types][None].repeat(a, axis=0)
        self._mask = np.ones((a, n), dtype=np.float32)
        # Bias: a constant shift of the observed positions of every non-team entity
        self._shift = np.zeros((n, 2))
        self._shift[a:] = self.scenario.bias.shift

        self.observation_space: spaces.Dict = graph_space(n, len(NODE_TYPES), n_vectors=1)
        self.action_space = spaces.Box(-ACTION_BOUND, ACTION_BOUND, (2,), np.float32)

    @property
    def np_random(self) -> np.random.Generator:
        """The one random generator of this env (placement, decoys), seeded by :meth:`reset`."""
        return self._mpe.np_random

    # -- simulation ---------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> dict[str, np.ndarray]:
        """Start a new episode (seeding the generator first if ``seed`` is given)."""
        self._mpe.reset(seed=seed)  # mpe2's reset_world, with our scenario's additions
        self.steps = 0
        return self.observe()

    def step(self, actions: Any) -> tuple[dict[str, np.ndarray], np.ndarray, bool, bool]:
        """Apply one 2-D force per learning agent and advance the world by one step.

        :param actions: array-like of shape ``(n_agents, 2)``; each row is clipped by its norm to 1.
        :return: ``(obs, rewards, terminated, truncated)`` with ``rewards`` of shape ``(n_agents,)``
            (float64): mpe2's reward of each agent, plus the exact Safety penalty.
        :raises ValueError: for a wrong shape or a non-finite action.
        """
        forces = clip_by_norm(check_actions(actions, self.n_agents))
        mpe_actions = forces_to_mpe_actions(forces)
        current = [self._idle_action] * len(self.world.agents)  # the evader's is replaced by its script
        for slot, action in zip(self._learner_slots, mpe_actions):
            current[slot] = action
        self._mpe.current_actions = current
        self._mpe._execute_world_step()
        self.scenario.move_decoys(self.world, self.np_random)
        rewards = np.array([self._mpe.rewards[name] for name in self.agents])
        if self.scenario.region.active:
            # added here, after mpe2's global/local mixing, so local_ratio cannot halve it
            positions = np.array([agent.state.p_pos for agent in self.learners])
            rewards = rewards + self.scenario.region.rewards(positions)
        self.steps += 1
        # the installed mpe2's precedence between success and the time limit (see penguin_envs.mpe.compat)
        out_of_time = self.steps >= self.max_cycles
        terminal = bool(self.scenario.is_terminal(self.world))
        terminated = terminal and (TERMINAL_BEFORE_TIME_LIMIT or not out_of_time)
        truncated = out_of_time and not terminated
        return self.observe(), rewards, terminated, truncated

    def observe(self) -> dict[str, np.ndarray]:
        """Stacked graph observations of the current state (fresh arrays)."""
        pos = np.array([entity.state.p_pos for entity in self._obs_entities])
        vel = np.array([entity.state.p_vel for entity in self._obs_entities])
        return {
            POSITIONS: (pos + self._shift)[self._perm].astype(np.float32),
            VECTORS: vel[self._perm][:, :, None, :].astype(np.float32),
            FEATURES: self._features.copy(),
            MASK: self._mask.copy(),
        }

    # -- state access (tests, diagnostics) ----------------------------------------------------
    @property
    def entity_names(self) -> list[str]:
        """Names of ``world.entities``, the row order of :meth:`get_state`."""
        return [entity.name for entity in self.world.entities]

    def get_state(self) -> dict[str, np.ndarray]:
        """Copy of the world state: ``p_pos`` and ``p_vel`` of every entity, shape ``(E, 2)`` each."""
        entities = self.world.entities
        return {
            "p_pos": np.array([entity.state.p_pos for entity in entities], dtype=np.float64),
            "p_vel": np.array([entity.state.p_vel for entity in entities], dtype=np.float64),
        }

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Overwrite the world state with ``state`` (as returned by :meth:`get_state`)."""
        entities = self.world.entities
        p_pos = np.asarray(state["p_pos"], dtype=np.float64)
        p_vel = np.asarray(state["p_vel"], dtype=np.float64)
        if p_pos.shape != (len(entities), 2) or p_vel.shape != (len(entities), 2):
            raise ValueError(f"state arrays must have shape ({len(entities)}, 2)")
        for entity, pos, vel in zip(entities, p_pos, p_vel):
            entity.state.p_pos = pos.copy()
            entity.state.p_vel = vel.copy()

    def flat_state(self) -> np.ndarray:
        """The world state as one float32 vector ``[p_pos.ravel(), p_vel.ravel()]``."""
        state = self.get_state()
        return np.concatenate([state["p_pos"].ravel(), state["p_vel"].ravel()]).astype(np.float32)

    # -- rendering ----------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """The current frame.

        ``"rgb_array"``: an ``(700, 700, 3)`` uint8 array from :class:`~penguin_envs.mpe.render.MPERenderer`
        (fixed camera over ``[-2, 2]^2``, axes, the penalty region, decoys as rings).
        ``"human"``: mpe2's window. None: mpe2's warning, and None.
        """
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                self._renderer = MPERenderer()
            return self._renderer.draw_core(self)
        return self._mpe.render()

    def close(self) -> None:
        """Release the renderer (idempotent)."""
        self._renderer = None
        if self.render_mode == "human" and self._mpe.screen is not None:
            self._mpe.close()
        else:
            # mpe2's close calls pygame.quit(), which would also close other envs' windows
            self._mpe.screen = None
