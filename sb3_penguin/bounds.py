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
