"""Which path runs graph networks on this machine: the network kernel or the layers.

Both paths compute the same function (:mod:`sb3_penguin.network_kernel` runs the whole network
in one native call; the layers run in PyTorch with the native edge kernel), but which is faster
depends on the CPU: its vector width, its registers and how fast its BLAS is. So the first
process that needs a graph network on a machine times both, on what PPO asks of them (rollout
steps of 24 graphs under ``no_grad``, and training minibatches, forward and backward), and keeps
the faster in a file beside the native library, keyed by that library's build (sources,
compiler, CPU flags, torch) and the torch thread count. A file lock makes parallel workers wait
for the first one's answer instead of timing at once, so every run of a grid takes the same path.
The timing uses its own random state: the caller's is left as it was.

Each run records the path it took (:func:`sb3_penguin.network_kernel.compute_path`, in its
``config.yml``). The two paths round differently, so a run repeats bit for bit only on the same
path and instruction set; ``$SB3_PENGUIN_NETWORK_KERNEL`` (``1`` or ``0``) fixes the path.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import torch as th

from sb3_penguin import edge_kernel, network_kernel
from sb3_penguin.networks import build_network

#: The two paths, as :func:`sb3_penguin.network_kernel.compute_path` names them.
NETWORK_KERNEL, LAYERS = network_kernel.PATHS
#: What is timed: rollout calls of 24 graphs and training minibatches, of 6 nodes (Spread's).
ROLLOUT_GRAPHS, ROLLOUT_CALLS = 24, 20
MINIBATCH_GRAPHS, MINIBATCH_CALLS = 250, 2
NODES = 6
#: Rounds of both paths, interleaved; each path's time is its fastest round.
ROUNDS = 3


def choice_file() -> Path | None:
    """Where this build's choice is kept (None without the native library)."""
    library = edge_kernel.native_library()
    if library is None:
        return None
    return library.with_name(f"{library.stem}-path-{th.get_num_threads()}threads.json")


def _workload() -> Callable[[], None]:
    """One round of PPO's work for a PEnGUiN policy and value network (float32, 32 channels)."""
    with th.random.fork_rng(devices=[]):
        th.manual_seed(0)
        policy = build_network("penguin", 4, 1)
        value = build_network("penguin", 4, 1, compute_final_coordinates=False)

        def graphs(batch: int) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
            features = th.nn.functional.one_hot(th.randint(0, 4, (batch, NODES)), 4).float()
            return th.randn(batch, NODES, 2), th.randn(batch, NODES, 1, 2), features

        rollout, minibatch = graphs(ROLLOUT_GRAPHS), graphs(MINIBATCH_GRAPHS)

    def run() -> None:
        with th.no_grad():
            for _ in range(ROLLOUT_CALLS):
                policy(*rollout, agent_only=True)
                value(*rollout, agent_only=True)
        with th.enable_grad():  # the first graph network may run under no_grad (a rollout, predict)
            for _ in range(MINIBATCH_CALLS):
                loss = policy(*minibatch, agent_only=True).u[:, 0].square().sum()
                (loss + value(*minibatch, agent_only=True).h[:, 0].sum()).backward()

    return run


def time_paths() -> dict[str, float]:
    """Seconds of one round of :func:`_workload` on each path (the fastest of :data:`ROUNDS`)."""
    run = _workload()
    best = {NETWORK_KERNEL: float("inf"), LAYERS: float("inf")}
    for round_index in range(ROUNDS + 1):  # the first round warms both paths up
        for path, enabled in ((NETWORK_KERNEL, True), (LAYERS, False)):
            with network_kernel.use_network_kernel(enabled):
                start = time.perf_counter()
                run()
                elapsed = time.perf_counter() - start
            if round_index > 0:
                best[path] = min(best[path], elapsed)
    return best


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """An exclusive lock on ``path`` + ``.lock`` (none where ``fcntl`` is missing)."""
    try:
        import fcntl
    except ImportError:
        yield
        return
    with open(path.with_suffix(".lock"), "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _timed_choice() -> dict[str, Any]:
    seconds = time_paths()
    # Ties go to the network kernel: it needs no BLAS and gives rollouts one native call.
    faster = NETWORK_KERNEL if seconds[NETWORK_KERNEL] <= seconds[LAYERS] else LAYERS
    return {"path": faster, "seconds": seconds, "threads": th.get_num_threads()}


def choose() -> dict[str, Any]:
    """This machine's choice, from its file, or timed now and written there (timed in this
    process alone, with a warning, where the file cannot be written).

    :return: ``{"path": NETWORK_KERNEL or LAYERS, "seconds": {path: seconds}, "threads": n}``.
    """
    path = choice_file()
    if path is None:
        raise RuntimeError(f"no native library to choose a path for: {edge_kernel.native_error()}")
    try:
        with _locked(path):
            if path.exists():
                with contextlib.suppress(OSError, ValueError, KeyError):
                    kept = json.loads(path.read_text())
                    if kept["path"] in (NETWORK_KERNEL, LAYERS):
                        return kept
            choice = _timed_choice()
            partial = path.with_suffix(f".{os.getpid()}.tmp")
            partial.write_text(json.dumps(choice, indent=1))
            os.replace(partial, path)
            return choice
    except OSError as error:
        warnings.warn(
            f"cannot keep the compute path's choice in {path} ({error}); it is timed in this process alone"
        )
        return _timed_choice()


def prefers_network_kernel() -> bool:
    """Whether :func:`choose` picks the network kernel (:func:`sb3_penguin.network_kernel.network_kernel_on` asks)."""
    return choose()["path"] == NETWORK_KERNEL


network_kernel._Switch.chooser = prefers_network_kernel
