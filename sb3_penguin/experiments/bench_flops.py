"""The FLOPs of a graph-network minibatch, and this machine's GEMM rate on the same shapes.

:func:`count_minibatch` runs a policy and a value network's forward and backward (the bench's
minibatch) on the PyTorch reference path, ``use_kernel("torch")``, and counts every matrix
product it runs, ``2 m k n`` for each ``mm``/``addmm``/``bmm``/``baddbmm``, under a
``TorchDispatchMode`` (what ``torch.utils.flop_counter`` counts, with the shapes kept). These are
the model's FLOPs: the native kernels run the same products, and in addition their backward
recomputes the edge MLP's forward products instead of storing edge-sized tensors; that
recomputation is counted separately (the edge-sized products of the forward). Elementwise work
(the SiLUs, the sums) is not counted.

:func:`gemm_pass` runs ``th.mm`` on exactly the counted shapes, as often as each occurs, so the
ratio of the two says how close the network comes to the machine's own matrix-product speed.
"""

from __future__ import annotations

import contextlib
from collections import Counter
from collections.abc import Callable, Iterator
from typing import Any

import torch as th
from torch.utils._python_dispatch import TorchDispatchMode

from sb3_penguin import edge_kernel
from sb3_penguin.edge_kernel import use_kernel

aten = th.ops.aten
_PRODUCTS = {aten.mm.default, aten.addmm.default, aten.bmm.default, aten.baddbmm.default}


class MatmulCounter(TorchDispatchMode):
    """Counts the matrix products run inside it: ``shapes[(m, k, n)]`` and, apart, those run
    inside the PyTorch edge block (``edge_shapes``)."""

    def __init__(self) -> None:
        super().__init__()
        self.shapes: Counter[tuple[int, int, int]] = Counter()
        self.edge_shapes: Counter[tuple[int, int, int]] = Counter()
        self.in_edges = False

    def __torch_dispatch__(self, func: Any, types: Any, args: tuple = (), kwargs: dict | None = None) -> Any:
        out = func(*args, **(kwargs or {}))
        if func in _PRODUCTS:
            a, b = (args[1], args[2]) if func in (aten.addmm.default, aten.baddbmm.default) else args[:2]
            batch = a.shape[0] if a.dim() == 3 else 1
            shape = (batch * a.shape[-2], a.shape[-1], b.shape[-1])
            self.shapes[shape] += 1
            if self.in_edges:
                self.edge_shapes[shape] += 1
        return out


def gflop(shapes: Counter[tuple[int, int, int]]) -> float:
    """``sum 2 m k n`` over the counted products, in GFLOP."""
    return sum(2.0 * m * k * n * count for (m, k, n), count in shapes.items()) / 1e9


@contextlib.contextmanager
def _marking_edges(counter: MatmulCounter) -> Iterator[None]:
    original = edge_kernel.edge_messages_reference

    def marked(*args: Any, **kwargs: Any) -> Any:
        counter.in_edges = True
        try:
            return original(*args, **kwargs)
        finally:
            counter.in_edges = False

    edge_kernel.edge_messages_reference = marked
    try:
        yield
    finally:
        edge_kernel.edge_messages_reference = original


def count_minibatch(forward: Callable[[], th.Tensor]) -> dict[str, Any]:
    """Count the products of ``forward()`` (returning a loss) and of its backward.

    :return: ``model_gflop`` (forward and backward), ``recompute_gflop`` (the edge block's forward
        products, which the native backward runs again), and ``shapes``, every product's
        ``(m, k, n)`` with its count.
    """
    forward_counter, backward_counter = MatmulCounter(), MatmulCounter()
    with use_kernel("torch"):
        with forward_counter, _marking_edges(forward_counter):
            loss = forward()
        with backward_counter:
            loss.backward()
    shapes = forward_counter.shapes + backward_counter.shapes
    return {
        "model_gflop": gflop(shapes),
        "recompute_gflop": gflop(forward_counter.edge_shapes),
        "shapes": shapes,
    }


def gemm_pass(shapes: Counter[tuple[int, int, int]]) -> Callable[[], None]:
    """One pass of ``th.mm`` over exactly these shapes, each as often as counted (warmed up)."""
    operands = {shape: (th.randn(shape[0], shape[1]), th.randn(shape[1], shape[2])) for shape in shapes}
    for a, b in operands.values():
        th.mm(a, b)

    def run() -> None:
        for shape, count in shapes.items():
            a, b = operands[shape]
            for _ in range(count):
                th.mm(a, b)

    return run
