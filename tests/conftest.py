"""Shared tolerances and helpers of the test suite, and its markers.

The ``expensive`` marker flags the tests that start a subprocess tool (rl-zoo, Ray, a fresh
interpreter with a compiler) or train for many updates; ``make test-fast`` skips them and
``make test`` runs everything.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import penguin_envs

#: The repository root.
ROOT = Path(__file__).resolve().parent.parent
#: Agreement required in float64: states, float64 observations, rewards, equivariance.
TOL = 1e-9
#: Agreement of float32 observations: at most one float32 rounding step apart.
TOL32 = 1e-6


def random_forces(venv, n_steps: int, seed: int = 0) -> np.ndarray:
    """``(n_steps, num_envs, 2)`` float32 forces, beyond the unit disc too (norm clipping is exercised)."""
    return np.random.default_rng(seed).uniform(-1.5, 1.5, (n_steps, venv.num_envs, 2)).astype(np.float32)


def slot_observations(env_id: str = "Spread-v0", n_envs: int = 2, steps: int = 3, seed: int = 0):
    """Real graph observations from the agent-slots VecEnv after a few random steps."""
    env = penguin_envs.make_vec_env(env_id, n_envs=n_envs, seed=seed)
    obs = env.reset()
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, *_ = env.step(rng.uniform(-1, 1, (env.num_envs, 2)).astype(np.float32))
    return env, obs


def highway_team(env_class: type, seed: int = 0, **kwargs):
    """A highway team env of ``env_class`` built with ``kwargs`` and reset with ``seed``."""
    env = env_class(**kwargs)
    env.reset(seed=seed)
    return env


def pytest_configure(config) -> None:
    config.addinivalue_line(
        "markers", "expensive: starts a subprocess tool or trains for many updates (make test-fast skips it)"
    )
