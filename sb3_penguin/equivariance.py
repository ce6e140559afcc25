"""An equivariance test kit for O(2), in the spirit of e3nn's ``assert_equivariant``.

A function's inputs and outputs are each given a *representation*: ``"vector"`` (the last axis,
of size 2, transforms as ``x -> x @ g.T``) or ``"scalar"`` (invariant). The same functions test
layers, policies and trained models (see :func:`sb3_penguin.diagnostics`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np
import torch as th

Representation = Literal["vector", "scalar"]


def random_o2(
    generator: th.Generator | None = None,
    reflection: bool | None = None,
    dtype: th.dtype = th.float64,
) -> th.Tensor:
    """A random element ``g`` of O(2) as a ``(2, 2)`` matrix.

    :param generator: torch random generator (None: the global one).
    :param reflection: True for a reflection (det -1), False for a rotation (det +1), None for either
        with probability 1/2.
    :param dtype: dtype of the returned matrix.
    """
    angle = float(th.rand((), generator=generator, dtype=th.float64)) * 2.0 * np.pi
    if reflection is None:
        reflection = bool(th.rand((), generator=generator) < 0.5)
    c, s = np.cos(angle), np.sin(angle)
    matrix = th.tensor([[c, -s], [s, c]], dtype=th.float64)
    if reflection:
        matrix = matrix @ th.tensor([[1.0, 0.0], [0.0, -1.0]], dtype=th.float64)
    return matrix.to(dtype)


def o2_samples(n: int, seed: int = 0, dtype: th.dtype = th.float64) -> list[th.Tensor]:
    """``n`` random elements of O(2), alternating rotations and reflections (both always present)."""
    generator = th.Generator().manual_seed(seed)
    return [random_o2(generator, reflection=bool(k % 2), dtype=dtype) for k in range(n)]


def act(tensor: th.Tensor, representation: Representation, matrix: th.Tensor) -> th.Tensor:
    """Apply ``g`` to ``tensor`` according to its representation."""
    if representation == "scalar":
        return tensor
    if representation == "vector":
        if tensor.shape[-1] != 2:
            raise ValueError(
                f"a 'vector' tensor needs a last axis of size 2, got shape {tuple(tensor.shape)}"
            )
        return tensor @ matrix.to(tensor.dtype).T
    raise ValueError(f"representation must be 'vector' or 'scalar', got {representation!r}")


def _as_tuple(outputs: th.Tensor | Sequence[th.Tensor]) -> tuple[th.Tensor, ...]:
    return (outputs,) if isinstance(outputs, th.Tensor) else tuple(outputs)


def equivariance_error(
    func: Callable[..., th.Tensor | Sequence[th.Tensor]],
    args: Sequence[th.Tensor],
    reps_in: Sequence[Representation],
    reps_out: Sequence[Representation],
    matrices: Sequence[th.Tensor],
) -> th.Tensor:
    """Largest ``|f(g x) - g f(x)|`` per output over the given group elements.

    :param func: the function to test; returns one tensor or a sequence of tensors.
    :param args: its inputs.
    :param reps_in: the representation of each input.
    :param reps_out: the representation of each output.
    :param matrices: the group elements ``g`` to try.
    :return: a tensor with one maximum absolute error per output.
    """
    if len(args) != len(reps_in):
        raise ValueError(f"got {len(args)} args but {len(reps_in)} input representations")
    with th.no_grad():
        reference = _as_tuple(func(*args))
        if len(reference) != len(reps_out):
            raise ValueError(
                f"func returned {len(reference)} outputs but {len(reps_out)} representations were given"
            )
        errors = th.zeros(len(reference), dtype=th.float64)
        for g in matrices:
            moved = _as_tuple(func(*(act(a, r, g) for a, r in zip(args, reps_in))))
            for k, (out, ref, rep) in enumerate(zip(moved, reference, reps_out)):
                err = (out - act(ref, rep, g)).abs().max().to(th.float64)
                errors[k] = th.maximum(errors[k], err)
    return errors


def default_tolerance(dtype: th.dtype) -> float:
    """1e-9 in float64, 1e-4 in float32."""
    return 1e-9 if dtype == th.float64 else 1e-4


def assert_equivariant(
    func: Callable[..., th.Tensor | Sequence[th.Tensor]],
    args: Sequence[th.Tensor],
    reps_in: Sequence[Representation],
    reps_out: Sequence[Representation],
    n_samples: int = 8,
    tolerance: float | None = None,
    seed: int = 0,
) -> th.Tensor:
    """Assert that ``func`` is O(2)-equivariant on ``args`` under random rotations and reflections.

    :return: the per-output errors (see :func:`equivariance_error`).
    :raises AssertionError: if any error exceeds ``tolerance`` (default from the inputs' dtype).
    """
    dtype = next((a.dtype for a in args if a.is_floating_point()), th.float64)
    tolerance = default_tolerance(dtype) if tolerance is None else tolerance
    errors = equivariance_error(func, args, reps_in, reps_out, o2_samples(n_samples, seed, dtype))
    if (errors > tolerance).any():
        raise AssertionError(f"not equivariant: max errors per output {errors.tolist()} exceed {tolerance}")
    return errors
