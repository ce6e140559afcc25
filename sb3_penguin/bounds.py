"""Equivariant bounds on a graph policy's inputs and outputs: the radial squash.

E2GN2-style networks multiply coordinate outputs by MLPs of squared distances, layer after layer,
so their outputs grow like high-degree polynomials of the observed distances. A radial squash
bounds a vector's norm and keeps its direction,

.. math:: v \\mapsto v \\, \\frac{b \\tanh(|v| / b)}{|v|},

which commutes with every rotation and reflection about the origin, so it keeps O(2)
equivariance exactly. It is the identity to first order near 0 and tends to norm ``b`` far away.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch as th

#: Norms below this are treated as this norm, so that the squash and its gradient stay finite at
#: ``v = 0`` (where the squash is the identity).
NORM_EPS = 1e-12


def radial_squash(vectors: th.Tensor, bound: float) -> th.Tensor:
    """``v * b tanh(|v| / b) / |v|`` over the last axis: the direction kept, the norm below ``b``.

    :param vectors: ``(..., D)`` vectors.
    :param bound: the bound ``b > 0`` on the output norm.
    :return: the squashed vectors, same shape.
    """
    squared = (vectors * vectors).sum(-1, keepdim=True).clamp_min(NORM_EPS**2)
    norm = squared.sqrt()
    return vectors * (bound * th.tanh(norm / bound) / norm)


#: The bound of every output bound of the default (bounded) graph policies.
DEFAULT_BOUND = 3.0
#: The policy keywords that bound a graph policy's outputs (see :func:`resolve_bounds`).
BOUND_KEYS: tuple[str, ...] = ("action_bound", "value_position_bound", "distance_bound")


def resolve_bounds(
    bounded: bool,
    given: Mapping[str, float | None],
    equivariant_actions: bool,
    equivariant_branch: bool = True,
) -> dict[str, float | None]:
    """The bound of each of :data:`BOUND_KEYS`: the one given, else :data:`DEFAULT_BOUND` where
    ``bounded`` and the network has an equivariant branch (``action_bound`` only for an
    equivariant action head), else None (no bound).

    The default bounds are for the equivariant branch, whose coordinate update multiplies
    functions of the squared distances layer after layer. A network without it (alpha = 0, the
    GNN) is a SiLU MLP of the positions, so it grows at most linearly and keeps the paper's form.

    :param bounded: whether the bounds not given take :data:`DEFAULT_BOUND` (False: the paper's
        networks, with only the bounds given).
    :param given: the bounds given, by keyword; None or absent: not given.
    :param equivariant_actions: whether the action mean is the equivariant ``u^L_0``.
    :param equivariant_branch: whether the network has the equivariant branch (alpha is not the
        constant 0).
    """
    resolved = {}
    for key in BOUND_KEYS:
        value = given.get(key)
        default = bounded and equivariant_branch and (key != "action_bound" or equivariant_actions)
        if value is None and default:
            value = DEFAULT_BOUND
        resolved[key] = value
    return resolved


def check_bound(name: str, bound: float | None) -> float | None:
    """``bound`` as a float, or None (no bound).

    :param name: the keyword, for the message.
    :raises ValueError: unless ``bound`` is None or a finite number > 0.
    """
    if bound is None:
        return None
    if (
        isinstance(bound, bool)
        or not isinstance(bound, int | float)
        or not math.isfinite(bound)
        or bound <= 0
    ):
        raise ValueError(f"{name} must be None (no bound) or a finite number > 0, got {bound!r}")
    return float(bound)
