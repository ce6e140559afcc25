"""The three composable asymmetries of the paper, each independent of the base scenario.

- :class:`ObservationBias` (Bias, "approximate equivariance"): a constant shift of the *observed*
  positions of non-team entities. Physics and rewards keep the true positions.
- :class:`PenaltyRegion` (Safety, "regional equivariance"): an exact per-step reward inside an
  axis-aligned open box, added outside mpe2's local/global reward mixing.
- :class:`RandomWalkDecoys` (Decoy, "feature-wise equivariance"): entities that carry the node type
  of the objective, move randomly and give no reward; the real objective is static.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch as th

if TYPE_CHECKING:
    from penguin_envs.mpe.compat import Entity


@dataclass(frozen=True)
class ObservationBias:
    """Shift added to the observed world positions of non-team entities.

    :param shift: ``(dx, dy)``; the paper's Bias variants use ``(0.3, 0.0)``.
    """

    shift: tuple[float, float] = (0.0, 0.0)

    @property
    def active(self) -> bool:
        """Whether the shift is non-zero."""
        return any(value != 0.0 for value in self.shift)


@dataclass(frozen=True)
class PenaltyRegion:
    """A reward of ``penalty`` per step for each agent strictly inside an axis-aligned box.

    :param penalty: reward added per agent per step inside the region (spread -5, tag -15).
    :param bounds: ``(x_min, y_min, x_max, y_max)``; the region is the *open* box
        ``x_min < x < x_max and y_min < y < y_max``, so the paper's ``x > 0, y > 0`` is
        ``(0, 0, inf, inf)`` and the axes themselves are outside.
    """

    penalty: float = 0.0
    bounds: tuple[float, float, float, float] = (0.0, 0.0, np.inf, np.inf)

    @property
    def active(self) -> bool:
        """Whether the penalty is non-zero."""
        return self.penalty != 0.0

    def contains(self, positions: np.ndarray) -> np.ndarray:
        """Boolean mask of the positions (shape ``(..., 2)``) that lie inside the region."""
        positions = np.asarray(positions)
        x, y = positions[..., 0], positions[..., 1]
        x_min, y_min, x_max, y_max = self.bounds
        return (x > x_min) & (x < x_max) & (y > y_min) & (y < y_max)

    def rewards(self, positions: np.ndarray) -> np.ndarray:
        """The exact reward (``penalty`` or 0) of each position, shape ``positions.shape[:-1]``."""
        return np.where(self.contains(positions), self.penalty, 0.0)


def safety_region_score(positions: th.Tensor, features: th.Tensor) -> th.Tensor:
    """The paper's hand-designed symmetry score for the Safety variants: alpha = 0 inside the
    penalty region ``x > 0, y > 0`` (the default :class:`PenaltyRegion`), 1 elsewhere.

    A ``symmetry_score`` callable of the graph policies (``policy_kwargs=dict(symmetry_score=
    safety_region_score)``): the network is non-equivariant exactly where the region breaks the
    symmetry.

    :param positions: ``(B, N, 2)`` node positions.
    :param features: ``(B, N, F)`` node features (unused).
    :return: ``(B, N)`` alpha per node.
    """
    return 1.0 - ((positions[..., 0] > 0) & (positions[..., 1] > 0)).to(positions.dtype)


@dataclass(frozen=True)
class RandomWalkDecoys:
    """Decoys that move like an MPE particle pushed by a random force.

    mpe2 never integrates non-movable entities, so decoys are non-colliding, non-movable landmarks
    that this class moves itself, once per environment step, with mpe2's own integration order::

        p <- p + v * dt                       (reflected back into [-bound, bound]^2, v flipped)
        v <- (1 - damping) * v + dt * force_std * xi,   xi ~ N(0, I_2) from the env's seeded RNG
        v <- v * min(1, max_speed / |v|)

    They start uniformly in ``[-bound, bound]^2`` at rest. With the defaults (force_std 2, dt 0.1,
    damping 0.25) the stationary speed is about 0.43 (0.30 per axis).

    :param n_decoys: number of decoys.
    :param force_std: standard deviation of each component of the random force.
    :param max_speed: speed limit.
    :param bound: half-width of the square the decoys stay in.
    """

    n_decoys: int = 0
    force_std: float = 2.0
    max_speed: float = 1.0
    bound: float = 1.0

    def reset(self, decoys: Sequence[Entity], np_random: np.random.Generator) -> None:
        """Place the decoys uniformly in the square, at rest."""
        for decoy in decoys:
            decoy.state.p_pos = np_random.uniform(-self.bound, self.bound, 2)
            decoy.state.p_vel = np.zeros(2)

    def step(
        self, decoys: Sequence[Entity], np_random: np.random.Generator, dt: float, damping: float
    ) -> None:
        """Advance every decoy by one environment step."""
        if not decoys:
            return
        # one draw for all decoys, so the RNG stream does not depend on how they are stored
        noise = np_random.standard_normal((len(decoys), 2))
        for decoy, xi in zip(decoys, noise):
            pos = decoy.state.p_pos + decoy.state.p_vel * dt
            vel = decoy.state.p_vel.copy()
            for axis in range(2):
                if pos[axis] > self.bound:
                    pos[axis], vel[axis] = 2 * self.bound - pos[axis], -vel[axis]
                elif pos[axis] < -self.bound:
                    pos[axis], vel[axis] = -2 * self.bound - pos[axis], -vel[axis]
            vel = vel * (1.0 - damping) + dt * self.force_std * xi
            speed = float(np.sqrt(vel @ vel))
            if speed > self.max_speed:
                vel *= self.max_speed / speed
            decoy.state.p_pos = pos
            decoy.state.p_vel = vel
