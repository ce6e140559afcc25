"""The batched MPE physics: every copy of a variant stepped at once with numpy array operations.

:class:`BatchedMPEWorld` is a second implementation of what the ``"mpe2"`` simulator
(:class:`~penguin_envs.mpe.core.MPECore` on mpe2's ``SimpleEnv``) computes, with the state of all
copies held as ``(copies, entities, 2)`` float64 arrays. A step has no Python loop over copies or
entities, only short loops over the terms of a contact-force or pursuer sum, which keep mpe2's
summation order; resets loop over the copies that reset, since each copy draws from its own
generator. What it re-implements, each against the source it must match:

- mpe2's ``World.step`` (``mpe2/_mpe_utils/core.py``): action force ``u = accel * a`` (SimpleEnv's
  sensitivity, 5 when ``accel`` is unset), the scripted evader's force (not scaled by accel), the
  soft contact force ``contact_force * delta / dist * k * logaddexp(0, -(dist - dist_min) / k)``
  between every pair of ``collide`` entities, added in mpe2's pair order; then, for movable
  entities only, position first (``p += v dt``), then damping (``v *= 1 - damping``), then
  ``v += F / m dt``, then the speed clip to ``max_speed``;
- the heuristic of :func:`~penguin_envs.mpe.evader.evader_force` times ``force_scale``;
- :class:`~penguin_envs.mpe.asymmetries.RandomWalkDecoys` (reflection, damping, random force,
  speed clip), after the world step;
- mpe2's random placement (``reset_world`` of simple_spread / simple_tag, including its draws for
  decoys), static objectives, rejection spawning outside the penalty region, decoy placement;
- the rewards: simple_spread's ``global * (1 - local_ratio) + local * local_ratio`` with the
  global term over the real landmarks and ``-1`` per colliding teammate; simple_tag's ``+10`` per
  (evader, pursuer) contact to every pursuer; the Safety penalty added after the mixing;
- the graph observations of :meth:`MPECore.observe <penguin_envs.mpe.core.MPECore.observe>`
  (same node order, Bias shift, float32 cast).

Static entity properties (sizes, ``movable``, ``collide``, ``accel``, ``max_speed``, mass) and
world constants (``dt``, damping, contact parameters) are read from the same mpe2 scenario objects
the ``"mpe2"`` simulator builds, so the two cannot drift apart in configuration.

Every arithmetic operation is written in the order mpe2 and our scenarios perform it, so that the
two simulators agree bit for bit, not merely to 1e-9 (``tests/test_envs_batched.py``). One detail
this needs: ``v @ v`` on a 2-vector (used by the evader and the decoys) goes through BLAS ``ddot``,
which rounds differently from ``v[0]**2 + v[1]**2`` in about one case in six; :func:`_dot2` uses a
stacked ``matmul``, which calls the same ``ddot`` per row.

Random numbers: each copy owns a ``numpy.random.Generator`` seeded exactly as the ``"mpe2"``
simulator seeds its copy (``gymnasium.utils.seeding.np_random(seed + copy)`` at a seeded reset), and
draws from it in the same order, so a seeded ``make_vec_env`` gives the same episodes on both
simulators. The decoys' random forces for a whole episode are drawn at its reset, in one call per copy
(the stream is the same as one draw per step, since nothing else draws during an episode); a reset
before the time limit rewinds the generator so that the next placement still matches.

The SB3 view of a world, one slot per agent per copy, is
:class:`~penguin_envs.mpe.batched_vec_env.BatchedMPEVecEnv`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding

from penguin_envs.graph import FEATURES, MASK, POSITIONS, VECTORS
from penguin_envs.mpe.core import clip_by_norm
from penguin_envs.mpe.evader import _EPS as EVADER_EPS
from penguin_envs.mpe.scenarios import NODE_TYPES, SELF, TEAMMATE, build_scenario

#: The base scenarios this simulator implements.
BATCHED_BASES = ("spread", "tag")
#: SimpleEnv's action sensitivity for an agent whose ``accel`` is None.
DEFAULT_ACCEL = 5.0
_MAX_SPAWN_TRIES = 10_000


def _dot2(v: np.ndarray) -> np.ndarray:
    """``v @ v`` for every 2-vector of ``v`` (shape ``(..., 2)``), rounded exactly as numpy's 1-D
    ``v @ v`` (BLAS ddot, which may fuse multiply and add): a stacked matmul calls the same ddot."""
    return (v[..., None, :] @ v[..., :, None])[..., 0, 0]


def _length(v: np.ndarray) -> np.ndarray:
    """``np.sqrt(np.sum(np.square(v)))`` for every 2-vector of ``v`` (two terms: same rounding),
    without numpy's slow reduction over a length-2 axis."""
    x, y = v[..., 0], v[..., 1]
    return np.sqrt(x * x + y * y)


def _index(indices: Sequence[int]) -> slice | np.ndarray:
    """A slice for a contiguous run of indices (cheaper than fancy indexing), else an index array."""
    indices = list(indices)
    if indices and indices == list(range(indices[0], indices[0] + len(indices))):
        return slice(indices[0], indices[0] + len(indices))
    return np.asarray(indices, dtype=np.intp)


class BatchedMPEWorld:
    """The state and physics of ``n_copies`` copies of one MPE variant, stepped at once.

    Positions and velocities are ``(n_copies, n_entities, 2)`` float64 arrays in mpe2's
    ``world.entities`` order; each copy has its own generator and step counter. The entity layout
    and every constant are read from the mpe2 scenario that :func:`~penguin_envs.mpe.scenarios.build_scenario`
    builds for ``base`` and ``config``, as the ``"mpe2"`` simulator does.

    :param base: the variant's base scenario, one of :data:`BATCHED_BASES`.
    :param config: the variant's complete config (:func:`penguin_envs.mpe.config.make_config`).
    :param n_copies: number of copies.
    :raises ValueError: for a base scenario this simulator does not implement, or a config that asks
        for mpe2's action noise.
    """

    def __init__(self, base: str, config: Mapping[str, Any], n_copies: int) -> None:
        if base not in BATCHED_BASES:
            raise ValueError(
                f"the batched physics implements the MPE scenarios {BATCHED_BASES}, not {base!r}"
            )
        self.base = base
        self.config = config
        self.n_copies = int(n_copies)
        self._max_cycles = int(config["max_cycles"])
        self._read_scenario()

        b, e = self.n_copies, self.n_entities
        self._pos = np.zeros((b, e, 2))
        self._vel = np.zeros((b, e, 2))
        self._steps = np.zeros(b, dtype=np.int64)
        self._rngs = [seeding.np_random(None)[0] for _ in range(b)]
        # decoy noise of the current episode, drawn at reset; generator state before that draw
        self._noise = np.zeros((b, self._max_cycles, self.n_decoys, 2))
        self._noise_state: list[Mapping[str, Any] | None] = [None] * b
        for k in range(b):  # a valid state before the first reset, as SimpleEnv.__init__ gives
            self.place(k)

    # -- construction -------------------------------------------------------------------------
    def _read_scenario(self) -> None:
        """Entity layout and constants from the mpe2 scenario the ``"mpe2"`` simulator would build."""
        scenario, world = build_scenario(self.base, self.config)
        entities = world.entities
        index = {id(entity): k for k, entity in enumerate(entities)}
        self.entity_names = [entity.name for entity in entities]
        self.n_entities = len(entities)
        for agent in world.agents:
            if agent.u_noise or agent.c_noise:
                raise ValueError("the batched simulator does not implement mpe2's action noise")
        self.dt = float(world.dt)
        self.damping = float(world.damping)
        self.contact_force = float(world.contact_force)
        self.contact_margin = float(world.contact_margin)

        self._sizes = np.array([entity.size for entity in entities], dtype=np.float64)
        self._mass = np.array([entity.mass for entity in entities], dtype=np.float64)
        self._max_speed = np.array(
            [np.inf if entity.max_speed is None else entity.max_speed for entity in entities],
            dtype=np.float64,
        )
        movable = [k for k, entity in enumerate(entities) if entity.movable]
        colliders = [k for k, entity in enumerate(entities) if entity.collide]
        self._movable = _index(movable)
        self._mass_mov = self._mass[movable][None, :, None]
        self._max_speed_mov = self._max_speed[movable][None, :]
        row = {entity: m for m, entity in enumerate(movable)}  # entity -> row of the movable arrays
        self._row = row
        # Contact pairs (a, b), a < b, both `collide`, as mpe2 enumerates them; pairs of two
        # non-movable entities are left out, since mpe2 applies their force to neither.
        pairs = [
            (a, b)
            for i, a in enumerate(colliders)
            for b in colliders[i + 1 :]
            if entities[a].movable or entities[b].movable
        ]
        self.n_pairs = len(pairs)
        self._pair_a = np.array([a for a, _ in pairs], dtype=np.intp)
        self._pair_b = np.array([b for _, b in pairs], dtype=np.intp)
        self._pair_dist_min = np.array([self._sizes[a] + self._sizes[b] for a, b in pairs])  # size_a + size_b
        # Each movable collider receives +force of its pairs as `a` and -force as `b`, added in
        # increasing order of the other entity (mpe2's loop order); padded with a zero pair.
        receivers = [e for e in colliders if entities[e].movable]
        self._receiver_rows = _index([row[e] for e in receivers])
        order = [
            [(p, 1.0 if a == e else -1.0) for p, (a, b) in enumerate(pairs) if e in (a, b)] for e in receivers
        ]
        n_terms = max((len(terms) for terms in order), default=0)
        self._contrib = np.full((len(receivers), n_terms), self.n_pairs, dtype=np.intp)
        self._contrib_sign = np.ones((len(receivers), n_terms, 1))
        for r, terms in enumerate(order):
            for t, (p, sign) in enumerate(terms):
                self._contrib[r, t], self._contrib_sign[r, t, 0] = p, sign

        learners = scenario.learning_agents(world)
        self.n_agents = len(learners)
        self.agents = [agent.name for agent in learners]
        learner_ids = [index[id(agent)] for agent in learners]
        self._learners = _index(learner_ids)
        self._learner_ids = learner_ids
        self._accel = np.array([DEFAULT_ACCEL if a.accel is None else a.accel for a in learners])[
            None, :, None
        ]
        # which learners are movable (all, in the paper's variants): only those get an action force
        movers = np.array([agent.movable for agent in learners])
        self._learner_movable = slice(None) if movers.all() else np.flatnonzero(movers)
        self._learner_rows = _index([self._row[k] for k in learner_ids if entities[k].movable])
        self.n_movable = len(self._row)
        learner_sizes = self._sizes[learner_ids]
        self._agent_dist_min = learner_sizes[:, None] + learner_sizes[None, :]  # is_collision's dist_min
        self._agent_range = np.arange(self.n_agents)

        self.n_world_agents = len(world.agents)
        self.n_landmarks = len(world.landmarks)  # real landmarks/obstacles and decoys
        self._decoy_ids = [index[id(decoy)] for decoy in scenario.decoys]
        self.n_decoys = len(self._decoy_ids)
        self._decoys = _index(self._decoy_ids)
        motion = scenario.decoy_motion
        self.decoy_force_std, self.decoy_max_speed, self.decoy_bound = (
            float(motion.force_std),
            float(motion.max_speed),
            float(motion.bound),
        )
        self.region = scenario.region
        self.spawn_outside_region = bool(scenario.spawn_outside_region)

        if self.base == "spread":
            self.local_ratio: float | None = float(self.config["local_ratio"])
            self._objectives = np.array([index[id(landmark)] for landmark in scenario.objectives])
            # simple_spread.reset_world: agents and every landmark (decoys included) in U(-1, 1)^2
            self._landmark_range = 1.0
            self._spawn_ids = learner_ids
            self._evader: int | None = None
            self._evader_policy = None
        else:
            self.local_ratio = None  # simple_tag mixes no global reward
            evader = scenario.evader
            assert evader is not None  # TagScenario.make_world sets it
            self._evader = index[id(evader)]
            self._objectives = np.array([self._evader])
            # simple_tag.reset_world: agents in U(-1, 1)^2, non-boundary landmarks in U(-0.9, 0.9)^2
            self._landmark_range = 0.9
            self._spawn_ids = learner_ids  # TagScenario spawns the pursuers outside the region
            self._evader_policy = scenario.evader_policy if evader.action_callback is not None else None
            self._catch_dist = self._sizes[self._evader] + learner_sizes
        self._objective_positions = (
            None
            if self.config["objective_positions"] is None
            else np.array(self.config["objective_positions"], dtype=np.float64)
        )

        # observation nodes: the team, then the other entities, each agent's graph led by itself
        others = scenario.other_nodes(world)
        obs_ids = np.array(learner_ids + [index[id(entity)] for entity, _ in others])
        a, n = self.n_agents, len(obs_ids)
        self.n_nodes = n
        perm = np.array([[i] + [j for j in range(a) if j != i] + list(range(a, n)) for i in range(a)])
        self._node_entity = obs_ids[perm]  # (A, N) entity of each node of each agent's graph
        shift = np.zeros((n, 2))
        shift[a:] = scenario.bias.shift
        self._node_shift = shift[perm]  # (A, N, 2), the Bias shift of non-team nodes
        types = np.array([SELF] + [TEAMMATE] * (a - 1) + [node_type for _, node_type in others])
        self._features = np.eye(len(NODE_TYPES), dtype=np.float32)[types]
        self._mask = np.ones(n, dtype=np.float32)

    # -- properties ---------------------------------------------------------------------------
    @property
    def max_cycles(self) -> int:
        """Episode length, the config's ``max_cycles`` (the decoy noise of an episode is drawn for it)."""
        return self._max_cycles

    @property
    def steps(self) -> np.ndarray:
        """Steps taken in the current episode of each copy (a copy)."""
        return self._steps.copy()

    # -- placement ----------------------------------------------------------------------------
    def place(self, k: int, seed: int | None = None) -> None:
        """mpe2's ``reset_world`` plus our scenario's additions for copy ``k``, with its generator.

        The draws are those of the ``"mpe2"`` simulator, in its order: one ``uniform`` per agent,
        then per landmark (decoys included), the rejection draws of spawns inside the penalty
        region, the decoys' own placement, then (ours only) the episode's decoy noise.
        """
        if seed is not None:
            self._rngs[k] = seeding.np_random(seed)[0]
        elif (noise_state := self._noise_state[k]) is not None and self._steps[k] < self._max_cycles:
            # the episode ended early: un-draw the decoy noise it did not use (mpe2 draws per step)
            rng = self._rngs[k]
            rng.bit_generator.state = noise_state
            rng.standard_normal((int(self._steps[k]), self.n_decoys, 2))
        rng = self._rngs[k]
        pos = self._pos[k]
        # uniform(-1, 1, (n, 2)) is the same stream as n calls of uniform(-1, 1, 2)
        pos[: self.n_world_agents] = rng.uniform(-1, +1, (self.n_world_agents, 2))
        r = self._landmark_range
        pos[self.n_world_agents :] = rng.uniform(-r, +r, (self.n_landmarks, 2))
        self._vel[k] = 0.0
        if self._objective_positions is not None:
            pos[self._objectives] = self._objective_positions
        if self.spawn_outside_region:
            for entity in self._spawn_ids:
                tries = 0
                while self.region.contains(pos[entity]):
                    tries += 1
                    if tries > _MAX_SPAWN_TRIES:
                        raise RuntimeError(
                            f"could not spawn {self.entity_names[entity]} outside {self.region.bounds}"
                        )
                    pos[entity] = rng.uniform(-1.0, 1.0, 2)
        if self.n_decoys:
            pos[self._decoys] = rng.uniform(-self.decoy_bound, self.decoy_bound, (self.n_decoys, 2))
            self._noise_state[k] = rng.bit_generator.state
            self._noise[k] = rng.standard_normal((self._max_cycles, self.n_decoys, 2))
        self._steps[k] = 0

    # -- physics ------------------------------------------------------------------------------
    def _evader_forces(self, pos: np.ndarray) -> np.ndarray:
        """:func:`~penguin_envs.mpe.evader.evader_force` times ``force_scale`` for every copy, shape ``(B, 2)``."""
        policy = self._evader_policy
        assert policy is not None and self._evader is not None
        evader = pos[:, self._evader]
        away = evader[:, None, :] - pos[:, self._learners]
        dist2 = np.maximum(np.sum(away * away, axis=-1), EVADER_EPS)
        terms = away / dist2[..., None]
        total = terms[:, 0]
        for j in range(1, self.n_agents):  # np.sum over the pursuers adds them one after another
            total = total + terms[:, j]
        push = policy.repulsion / self.n_agents * total
        push_norm = np.sqrt(_dot2(push))
        with np.errstate(divide="ignore", invalid="ignore"):
            capped = push * (policy.repulsion_cap / push_norm)[:, None]
        push = np.where((push_norm > policy.repulsion_cap)[:, None], capped, push)
        force = -policy.centre_weight * evader + push
        norm = np.sqrt(_dot2(force))
        with np.errstate(divide="ignore", invalid="ignore"):
            scaled = force * (policy.force_norm / norm)[:, None]
        force = np.where((norm < EVADER_EPS)[:, None], 0.0, scaled)
        return policy.force_scale * force

    def _world_step(self, forces: np.ndarray) -> None:
        """mpe2's ``World.step`` for every copy; ``forces`` are the clipped actions, ``(B, A, 2)``."""
        pos, vel = self._pos, self._vel
        p_force = np.zeros((self.n_copies, self.n_movable, 2))  # rows: the movable entities
        # SimpleEnv: u = (a[2] - a[1], a[4] - a[3]) * accel, which is the force itself times accel
        u = forces * self._accel
        p_force[:, self._learner_rows] = u[:, self._learner_movable]
        if self._evader_policy is not None:  # scripted: its callback's force, not scaled by accel
            assert self._evader is not None  # set together with _evader_policy
            p_force[:, self._row[self._evader]] = self._evader_forces(pos)
        if self.n_pairs:
            delta = np.take(pos, self._pair_a, axis=1) - np.take(pos, self._pair_b, axis=1)  # p_a - p_b
            dist = _length(delta)
            k = self.contact_margin
            penetration = np.logaddexp(0, -(dist - self._pair_dist_min) / k) * k
            pair = np.zeros((self.n_copies, self.n_pairs + 1, 2))  # last: the zero padding pair
            pair[:, : self.n_pairs] = self.contact_force * delta / dist[..., None] * penetration[..., None]
            total = p_force[:, self._receiver_rows]
            for t in range(self._contrib.shape[1]):
                total = total + self._contrib_sign[:, t] * pair[:, self._contrib[:, t]]
            p_force[:, self._receiver_rows] = total
        mov = self._movable
        p = pos[:, mov]
        v = vel[:, mov]
        p = p + v * self.dt
        v = v * (1 - self.damping)
        v = v + (p_force / self._mass_mov) * self.dt
        speed = np.sqrt(np.square(v[..., 0]) + np.square(v[..., 1]))
        over = speed > self._max_speed_mov
        if over.any():
            with np.errstate(divide="ignore", invalid="ignore"):
                clipped = v / speed[..., None] * self._max_speed_mov[..., None]
            v = np.where(over[..., None], clipped, v)
        pos[:, mov] = p
        vel[:, mov] = v

    def _move_decoys(self) -> None:
        """:meth:`RandomWalkDecoys.step <penguin_envs.mpe.asymmetries.RandomWalkDecoys.step>` for every copy."""
        if not self.n_decoys:
            return
        xi = self._noise[np.arange(self.n_copies), self._steps]  # (B, D, 2), this step's draws
        d, bound = self._decoys, self.decoy_bound
        pos = self._pos[:, d] + self._vel[:, d] * self.dt
        vel = self._vel[:, d]
        high, low = pos > bound, pos < -bound
        pos = np.where(high, 2 * bound - pos, np.where(low, -2 * bound - pos, pos))
        vel = np.where(high | low, -vel, vel)
        vel = vel * (1.0 - self.damping) + self.dt * self.decoy_force_std * xi
        speed = np.sqrt(_dot2(vel))
        with np.errstate(divide="ignore", invalid="ignore"):
            clipped = vel * (self.decoy_max_speed / speed)[..., None]
        vel = np.where((speed > self.decoy_max_speed)[..., None], clipped, vel)
        self._pos[:, d] = pos
        self._vel[:, d] = vel

    def _rewards(self) -> np.ndarray:
        """Each learner's reward after the world step, ``(B, A)`` float64 (mpe2's, plus Safety)."""
        pos = self._pos
        agents = pos[:, self._learners]
        ax, ay = agents[..., 0], agents[..., 1]  # (B, A) each: cheaper broadcasts than (B, A, 2)
        if self.base == "spread":
            assert self.local_ratio is not None
            landmarks = np.take(pos, self._objectives, axis=1)
            lx, ly = landmarks[..., 0], landmarks[..., 1]
            dx, dy = ax[:, :, None] - lx[:, None, :], ay[:, :, None] - ly[:, None, :]
            dist = np.sqrt(dx * dx + dy * dy)  # (B, A, L), as _length
            nearest = dist[:, 0]
            for a in range(1, self.n_agents):  # min over the agents (exact in any order)
                nearest = np.minimum(nearest, dist[:, a])
            # np.sum over the last axis adds as the 1-D np.sum of SpreadScenario.global_reward, for any L
            global_reward = -np.sum(nearest, axis=-1)
            dx, dy = ax[:, :, None] - ax[:, None, :], ay[:, :, None] - ay[:, None, :]
            close = np.sqrt(dx * dx + dy * dy) < self._agent_dist_min
            close[:, self._agent_range, self._agent_range] = False  # `a != agent`
            local = -np.count_nonzero(close, axis=-1).astype(np.float64)
            rewards = global_reward[:, None] * (1 - self.local_ratio) + local * self.local_ratio
        else:
            assert self._evader is not None
            dx, dy = pos[:, self._evader, 0][:, None] - ax, pos[:, self._evader, 1][:, None] - ay
            caught = np.sqrt(dx * dx + dy * dy) < self._catch_dist
            rewards = np.repeat((10.0 * np.count_nonzero(caught, axis=-1))[:, None], self.n_agents, axis=1)
        if self.region.active:
            # added after mpe2's global/local mixing, as MPECore.step does
            rewards = rewards + self.region.rewards(agents)
        return rewards

    # -- observations -------------------------------------------------------------------------
    def observe(self, dtype: type = np.float32) -> dict[str, np.ndarray]:
        """Graph observations of the current state of every copy (fresh arrays).

        Row ``copy * n_agents + agent`` holds that agent's graph; the keys are those of
        :func:`~penguin_envs.graph.graph_space`.

        :param dtype: dtype of ``positions`` and ``vectors`` (float32 as :meth:`MPECore.observe
            <penguin_envs.mpe.core.MPECore.observe>` returns them; float64 gives the un-rounded
            values, for equivalence tests).
        """
        b, a, n = self.n_copies, self.n_agents, self.n_nodes
        return {
            FEATURES: np.broadcast_to(self._features, (b * a, *self._features.shape)).copy(),
            MASK: np.broadcast_to(self._mask, (b * a, n)).copy(),
            # np.take along an axis is several times faster than the equivalent fancy index
            POSITIONS: (np.take(self._pos, self._node_entity, axis=1) + self._node_shift)
            .reshape(b * a, n, 2)
            .astype(dtype),
            VECTORS: np.take(self._vel, self._node_entity, axis=1).reshape(b * a, n, 1, 2).astype(dtype),
        }

    # -- stepping and resetting ---------------------------------------------------------------
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance every copy by one step, as :meth:`MPECore.step <penguin_envs.mpe.core.MPECore.step>`.

        :param actions: one force per learner, ``(n_copies, n_agents, 2)`` float64, finite; each is
            clipped by its norm to 1.
        :return: each learner's reward, ``(n_copies, n_agents)`` float64, and for each copy whether
            it has reached ``max_cycles`` (no scenario here terminates early: mpe2's
            ``terminate_on_success`` is off).
        """
        self._world_step(clip_by_norm(actions))
        # mpe2 computes the rewards inside its world step, before the decoys move
        rewards = self._rewards()
        self._move_decoys()
        self._steps += 1
        return rewards, self._steps >= self._max_cycles

    def reset_copy(self, index: int, seed: int | None = None) -> dict[str, np.ndarray]:
        """Place copy ``index`` anew and return its team observation (``(A, ...)`` graph arrays).

        :param index: the copy.
        :param seed: seed its generator first (``None``: go on with its current stream).
        """
        self.place(index, seed=seed)
        obs = self.observe()
        a = self.n_agents
        return {key: value[index * a : (index + 1) * a] for key, value in obs.items()}

    # -- state access -------------------------------------------------------------------------
    def get_state(self, index: int | None = None) -> dict[str, np.ndarray]:
        """Copy of the world state in ``world.entities`` order (as :meth:`MPECore.get_state
        <penguin_envs.mpe.core.MPECore.get_state>`): ``(E, 2)`` arrays for copy ``index``,
        ``(n_copies, E, 2)`` for all copies if ``index`` is None."""
        where = slice(None) if index is None else index
        return {"p_pos": self._pos[where].copy(), "p_vel": self._vel[where].copy()}

    def set_state(self, state: dict[str, np.ndarray], index: int | None = None) -> None:
        """Overwrite the state of copy ``index`` (``(E, 2)`` arrays) or of all copies (``(n_copies, E, 2)``)."""
        shape = (self.n_entities, 2) if index is not None else (self.n_copies, self.n_entities, 2)
        p_pos = np.asarray(state["p_pos"], dtype=np.float64)
        p_vel = np.asarray(state["p_vel"], dtype=np.float64)
        if p_pos.shape != shape or p_vel.shape != shape:
            raise ValueError(f"state arrays must have shape {shape}, got {p_pos.shape} and {p_vel.shape}")
        where = slice(None) if index is None else index
        self._pos[where] = p_pos
        self._vel[where] = p_vel

    def rng(self, index: int) -> np.random.Generator:
        """The random generator of copy ``index`` (placement and decoy noise)."""
        return self._rngs[index]
