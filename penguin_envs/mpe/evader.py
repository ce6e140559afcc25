"""The scripted evader of the paper's simple tag (appendix, "Experiment design").

The appendix writes ``force = -x_i + 0.3/N * sum_j (x_j - x_i) / |x_j - x_i|^2`` and says the
evader "tries to move away from the pursuers, and to stay close to the center". We read the sign
with the stated intent, i.e. the pursuer term points *away* from each pursuer:

.. math::

    r = \\mathrm{cap}_{2}\\Big(\\frac{0.3}{N} \\sum_j \\frac{x_i - x_j}{\\lVert x_i - x_j\\rVert^2}\\Big),
    \\qquad f = \\frac{1}{3} \\frac{-x_i + r}{\\lVert -x_i + r \\rVert}

where ``cap_2`` limits the norm to 2. The result is rotation- and reflection-equivariant about the
origin, so it keeps the None variants exactly O(2)-symmetric.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from penguin_envs.mpe.compat import Action, Agent, World

_EPS = 1e-12


def evader_force(
    evader_pos: np.ndarray,
    pursuer_pos: np.ndarray,
    repulsion: float = 0.3,
    repulsion_cap: float = 2.0,
    centre_weight: float = 1.0,
    force_norm: float = 1.0 / 3.0,
) -> np.ndarray:
    """The heuristic force of the evader, before any scaling by the physics.

    :param evader_pos: evader position ``x_i``, shape ``(2,)``.
    :param pursuer_pos: pursuer positions ``x_j``, shape ``(N, 2)``.
    :param repulsion: weight of the pursuer term (0.3, divided by ``N``).
    :param repulsion_cap: maximum norm of the pursuer term (2).
    :param centre_weight: weight of the pull ``-x_i`` towards the origin (1).
    :param force_norm: norm of the returned force (1/3: "normalised and divided by 3").
    :return: the force, shape ``(2,)``; zero where the direction is undefined.
    """
    evader_pos = np.asarray(evader_pos, dtype=np.float64)
    pursuer_pos = np.asarray(pursuer_pos, dtype=np.float64).reshape(-1, 2)
    away = evader_pos - pursuer_pos
    dist2 = np.maximum(np.sum(away * away, axis=-1), _EPS)
    push = np.zeros(2)
    if len(pursuer_pos):
        push = repulsion / len(pursuer_pos) * np.sum(away / dist2[:, None], axis=0)
    push_norm = float(np.sqrt(push @ push))
    if push_norm > repulsion_cap:
        push *= repulsion_cap / push_norm
    force = -centre_weight * evader_pos + push
    norm = float(np.sqrt(force @ force))
    if norm < _EPS:
        return np.zeros(2)
    return force * (force_norm / norm)


@dataclass(frozen=True)
class EvaderPolicy:
    """mpe2 ``action_callback`` of the scripted evader: the heuristic force times ``force_scale``.

    mpe2's World calls scripted callbacks and uses their ``u`` as the force directly (SimpleEnv's
    ``accel`` scaling only applies to policy actions). ``force_scale`` makes the choice explicit: the
    default 4.0 is mpe2's evader ``accel``, as if the heuristic's output were the evader's action.
    The terminal speed under a constant force ``F`` is ``F * dt / damping``, here
    ``4 * (1/3) * 0.1 / 0.25 = 0.533`` (below the evader's max_speed 1.3; pursuers reach 1.0).

    :param force_scale: multiplier applied to the heuristic force.
    :param force_norm: norm of the heuristic force before scaling.
    :param repulsion: see :func:`evader_force`.
    :param repulsion_cap: see :func:`evader_force`.
    :param centre_weight: see :func:`evader_force`.
    """

    force_scale: float = 4.0
    force_norm: float = 1.0 / 3.0
    repulsion: float = 0.3
    repulsion_cap: float = 2.0
    centre_weight: float = 1.0

    @property
    def magnitude(self) -> float:
        """Norm of the applied force (``force_scale * force_norm``)."""
        return self.force_scale * self.force_norm

    def terminal_speed(self, dt: float = 0.1, damping: float = 0.25, mass: float = 1.0) -> float:
        """Speed reached under a constant force of norm :attr:`magnitude` (mpe2 integration)."""
        return self.magnitude * dt / (mass * damping)

    def __call__(self, agent: Agent, world: World) -> Action:
        """Compute the evader's action from the current world state."""
        pursuers = np.array(
            [other.state.p_pos for other in world.agents if getattr(other, "adversary", False)]
        )
        action = Action()
        action.u = self.force_scale * evader_force(
            agent.state.p_pos,
            pursuers.reshape(-1, 2),
            repulsion=self.repulsion,
            repulsion_cap=self.repulsion_cap,
            centre_weight=self.centre_weight,
            force_norm=self.force_norm,
        )
        action.c = np.zeros(world.dim_c)
        return action
