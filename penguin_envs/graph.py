"""The graph observation format shared by every environment and policy in this project.

One observation is the graph of everything one agent perceives, as a
:class:`gymnasium.spaces.Dict` with four keys (``N`` nodes, ``V`` vector channels, ``F`` features):

============== ============== ========= ===========================================================
key            shape          dtype     meaning
============== ============== ========= ===========================================================
``positions``  ``(N, 2)``     float32   world position of each node; node 0 is the observing agent
``vectors``    ``(N, V, 2)``  float32   other 2-D vector channels (velocity, heading); 0 if unseen
``features``   ``(N, F)``     float32   rotation-invariant node features (one-hot entity type, ...)
``mask``       ``(N,)``       float32   1 for a real node, 0 for padding
============== ============== ========= ===========================================================

``positions`` and ``vectors`` are the equivariant channels: a rotation or reflection ``g`` of
the world acts on them as ``x -> g x``. ``features`` and ``mask`` are invariant.
:func:`transform` is the one place that encodes this.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import overload

import numpy as np
from gymnasium import spaces

POSITIONS = "positions"
VECTORS = "vectors"
FEATURES = "features"
MASK = "mask"
GRAPH_KEYS = (POSITIONS, VECTORS, FEATURES, MASK)
EQUIVARIANT_KEYS = (POSITIONS, VECTORS)


def graph_space(n_nodes: int, n_features: int, n_vectors: int = 1, bound: float = np.inf) -> spaces.Dict:
    """Build the observation space of a graph with ``n_nodes`` nodes.

    :param n_nodes: number of nodes ``N`` (including padding), node 0 being the observer.
    :param n_features: number of invariant node features ``F``.
    :param n_vectors: number of extra 2-D vector channels ``V`` (velocity, heading, ...).
    :param bound: bound on the absolute value of positions and vectors.
    """
    if n_nodes < 1 or n_features < 1 or n_vectors < 0:
        raise ValueError(
            f"graph_space needs n_nodes >= 1, n_features >= 1 and n_vectors >= 0, "
            f"got n_nodes={n_nodes}, n_features={n_features}, n_vectors={n_vectors}"
        )
    return spaces.Dict(
        {
            POSITIONS: spaces.Box(-bound, bound, (n_nodes, 2), np.float32),
            VECTORS: spaces.Box(-bound, bound, (n_nodes, n_vectors, 2), np.float32),
            FEATURES: spaces.Box(-np.inf, np.inf, (n_nodes, n_features), np.float32),
            MASK: spaces.Box(0.0, 1.0, (n_nodes,), np.float32),
        }
    )


def check_graph_space(space: spaces.Space) -> tuple[int, int, int]:
    """Check that ``space`` is a graph observation space and return ``(N, F, V)``.

    :raises ValueError: naming what is missing or mis-shaped, and the format expected.
    """
    expected = (
        "a gymnasium.spaces.Dict with keys 'positions' (N, 2), 'vectors' (N, V, 2), "
        "'features' (N, F) and 'mask' (N,), as built by penguin_envs.graph.graph_space; "
        "wrap MPE envs with penguin_envs.make_vec_env or penguin_envs.parallel_env"
    )
    if not isinstance(space, spaces.Dict):
        raise ValueError(f"graph policies need a graph observation space, got {space!r}; expected {expected}")
    missing = [key for key in GRAPH_KEYS if key not in space.spaces]
    if missing:
        raise ValueError(
            f"graph observation space is missing keys {missing} (has {list(space.spaces)}); expected {expected}"
        )
    # a sub-space without a shape (a Dict, say) reads as shape () and fails the checks below
    shapes = {key: space.spaces[key].shape or () for key in GRAPH_KEYS}
    n_nodes = shapes[POSITIONS][0] if len(shapes[POSITIONS]) == 2 else -1
    ok = (
        shapes[POSITIONS] == (n_nodes, 2)
        and len(shapes[VECTORS]) == 3
        and shapes[VECTORS][0] == n_nodes
        and shapes[VECTORS][2] == 2
        and len(shapes[FEATURES]) == 2
        and shapes[FEATURES][0] == n_nodes
        and shapes[MASK] == (n_nodes,)
    )
    if not ok:
        raise ValueError(f"graph observation space has shapes {shapes}; expected {expected}")
    return n_nodes, shapes[FEATURES][1], shapes[VECTORS][1]


def transform(obs: Mapping[str, np.ndarray], matrix: np.ndarray) -> dict[str, np.ndarray]:
    """Apply a 2x2 orthogonal matrix ``g`` to every equivariant channel of a graph observation.

    Works on one graph or on any batch of graphs (leading dimensions are kept). Invariant keys
    are copied unchanged, and keys outside the graph format are passed through.

    :param obs: graph observation dict (see module docstring).
    :param matrix: a ``(2, 2)`` orthogonal matrix (rotation or reflection).
    :return: a new dict with ``positions -> positions @ g.T`` and ``vectors -> vectors @ g.T``.
    """
    g = np.asarray(matrix)
    if g.shape != (2, 2):
        raise ValueError(f"transform needs a (2, 2) matrix, got shape {g.shape}")
    if not np.allclose(g @ g.T, np.eye(2), atol=1e-6):
        raise ValueError(f"transform needs an orthogonal matrix (g @ g.T == I), got {g.tolist()}")
    out = {}
    for key, value in obs.items():
        if key in EQUIVARIANT_KEYS:
            value = np.asarray(value)
            out[key] = (value @ g.T.astype(value.dtype)).astype(value.dtype, copy=False)
        else:
            out[key] = np.array(value, copy=True)
    return out


@overload
def stack_space(space: spaces.Dict, n: int) -> spaces.Dict: ...
@overload
def stack_space(space: spaces.Space, n: int) -> spaces.Space: ...
def stack_space(space: spaces.Space, n: int) -> spaces.Space:
    """The space of ``n`` stacked samples of ``space`` (a Box, or a Dict of Boxes)."""
    if isinstance(space, spaces.Dict):
        return spaces.Dict({key: stack_space(sub, n) for key, sub in space.spaces.items()})
    if isinstance(space, spaces.Box):
        low = np.broadcast_to(space.low, (n, *space.shape))
        high = np.broadcast_to(space.high, (n, *space.shape))
        return spaces.Box(low, high, (n, *space.shape), space.dtype)
    raise TypeError(f"can only stack Box or Dict-of-Box spaces, got {space!r}")


def split_by_agent(obs: Mapping[str, np.ndarray], agents: list[str]) -> dict[str, dict[str, np.ndarray]]:
    """Split a team's stacked graph observation (leading axis = agent) into one graph per agent."""
    return {agent: {key: value[i] for key, value in obs.items()} for i, agent in enumerate(agents)}
