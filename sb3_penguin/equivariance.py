"""An equivariance test kit for O(2), in the spirit of e3nn's ``assert_equivariant``.

A function's inputs and outputs are each given a *representation*: ``"vector"`` (the last axis,
of size 2, transforms as ``x -> x @ g.T``), ``"scalar"`` (invariant) or ``"graph"`` (a graph
observation dict of :mod:`penguin_envs.graph`, whose equivariant keys transform as vectors). The
same functions test layers, policies and trained models.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Literal, cast, overload

import numpy as np
import torch as th

from penguin_envs.graph import EQUIVARIANT_KEYS, transform

Representation = Literal["vector", "scalar", "graph"]
REPRESENTATIONS = ("vector", "scalar", "graph")
#: A graph observation: a dict of numpy arrays or of tensors (see :mod:`penguin_envs.graph`).
GraphObservation = Mapping[str, np.ndarray | th.Tensor]
#: What a representation acts on: a tensor, or a graph observation for ``"graph"``.
Value = th.Tensor | GraphObservation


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


def act_on_graph(obs: GraphObservation, matrix: th.Tensor) -> GraphObservation:
    """Apply ``g`` to a graph observation: its equivariant keys transform as vectors.

    A dict of numpy arrays goes through :func:`penguin_envs.graph.transform`; a dict of tensors
    has the same keys moved with :func:`act`.

    :param obs: a graph observation, single or batched.
    :param matrix: the ``(2, 2)`` group element ``g``.
    """
    if all(isinstance(value, np.ndarray) for value in obs.values()):
        return transform(cast(Mapping[str, np.ndarray], obs), matrix.detach().cpu().numpy())
    # act raises for an equivariant value that is not a tensor
    return {
        key: act(cast(th.Tensor, value), "vector", matrix) if key in EQUIVARIANT_KEYS else value
        for key, value in obs.items()
    }


@overload
def act(tensor: th.Tensor, representation: Representation, matrix: th.Tensor) -> th.Tensor: ...
@overload
def act(tensor: Value, representation: Representation, matrix: th.Tensor) -> Value: ...
def act(tensor: Value, representation: Representation, matrix: th.Tensor) -> Value:
    """Apply ``g`` to ``tensor`` according to its representation.

    :param tensor: a tensor, or a graph observation for ``"graph"``.
    :param representation: ``"vector"``, ``"scalar"`` or ``"graph"``.
    :param matrix: the ``(2, 2)`` group element ``g``.
    """
    if representation not in REPRESENTATIONS:
        raise ValueError(f"representation must be one of {REPRESENTATIONS}, got {representation!r}")
    if representation == "scalar":
        return tensor
    if representation == "graph":
        if not isinstance(tensor, Mapping):
            raise ValueError(f"a 'graph' value must be a graph observation dict, got {type(tensor).__name__}")
        return act_on_graph(tensor, matrix)
    if not isinstance(tensor, th.Tensor):
        raise ValueError(f"a {representation!r} value must be a tensor, got {type(tensor).__name__}")
    if tensor.shape[-1] != 2:
        raise ValueError(f"a 'vector' tensor needs a last axis of size 2, got shape {tuple(tensor.shape)}")
    return tensor @ matrix.to(tensor.dtype).T


def _as_tuple(outputs: th.Tensor | Sequence[th.Tensor]) -> tuple[th.Tensor, ...]:
    return (outputs,) if isinstance(outputs, th.Tensor) else tuple(outputs)


def _floating_dtype(args: Sequence[Value]) -> th.dtype:
    """The first floating dtype among the inputs (and graph observations' values), else float64."""
    for arg in args:
        for value in arg.values() if isinstance(arg, Mapping) else (arg,):
            value = th.as_tensor(value)
            if value.is_floating_point():
                return value.dtype
    return th.float64


def equivariance_error(
    func: Callable[..., th.Tensor | Sequence[th.Tensor]],
    args: Sequence[Value],
    reps_in: Sequence[Representation],
    reps_out: Sequence[Representation],
    matrices: Sequence[th.Tensor],
) -> th.Tensor:
    """Largest ``|f(g x) - g f(x)|`` per output over the given group elements.

    :param func: the function to test; returns one tensor or a sequence of tensors.
    :param args: its inputs: tensors, or graph observations for ``"graph"``.
    :param reps_in: the representation of each input.
    :param reps_out: the representation of each output (``"vector"`` or ``"scalar"``).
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
    args: Sequence[Value],
    reps_in: Sequence[Representation],
    reps_out: Sequence[Representation],
    n_samples: int = 8,
    tolerance: float | None = None,
    seed: int = 0,
) -> th.Tensor:
    """Assert that ``func`` is O(2)-equivariant on ``args`` under random rotations and reflections.

    :param func: the function to test (see :func:`equivariance_error`).
    :param args: its inputs.
    :param reps_in: the representation of each input.
    :param reps_out: the representation of each output.
    :param n_samples: group elements to try, alternating rotations and reflections.
    :param tolerance: largest error allowed (None: :func:`default_tolerance` of the inputs' dtype).
    :param seed: seed of the group elements.
    :return: the per-output errors (see :func:`equivariance_error`).
    :raises AssertionError: if any error exceeds ``tolerance`` (default from the inputs' dtype).
    """
    dtype = _floating_dtype(args)
    tolerance = default_tolerance(dtype) if tolerance is None else tolerance
    errors = equivariance_error(func, args, reps_in, reps_out, o2_samples(n_samples, seed, dtype))
    if (errors > tolerance).any():
        raise AssertionError(f"not equivariant: max errors per output {errors.tolist()} exceed {tolerance}")
    return errors
