"""Shared tolerances and helpers of the test suite, and its markers.

The ``expensive`` marker flags the tests that start a subprocess tool (rl-zoo, Ray, a fresh
interpreter with a compiler) or train for many updates; ``make test-fast`` skips them and
``make test`` runs everything.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import yaml
from stable_baselines3.common.callbacks import BaseCallback

import penguin_envs

# The tests hold the network kernel to the layers, so they run it wherever it applies rather than
# the path that this machine would choose (tests/test_path_choice.py tests the choice).
os.environ.setdefault("SB3_PENGUIN_NETWORK_KERNEL", "1")

#: The repository root.
ROOT = Path(__file__).resolve().parent.parent
#: Copies of the trained models that the tests load (``tests/data/committed_models.py`` wrote them).
COMMITTED_MODELS = ROOT / "tests" / "data" / "models"


def data_script(name: str) -> ModuleType:
    """``tests/data/<name>.py``, a script that writes fixtures of ``tests/data/``, imported."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "tests" / "data" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def committed_model(run: str) -> Path:
    """The copy of ``results/<folder>/runs/<condition>/<model>/<seed>/model.zip`` for ``run`` =
    ``"<folder>/<condition>/<model>/<seed>"`` (listed in ``tests/data/committed_models.py``)."""
    return COMMITTED_MODELS / f"{run}.zip"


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


#: A few cheap PPO updates (smoke training, not learning).
FAST_PPO = {"n_steps": 16, "batch_size": 48, "n_epochs": 2, "verbose": 0}


def learn_save_load(policy: str, env_id: str, path: Path, with_env: bool = False):
    """Train ``policy`` for 300 agent-steps, save it to ``path`` and load it back.

    Asserts that training changed the parameters and that the loaded model is of the same policy
    class and predicts the same deterministic actions. ``with_env`` loads it with the training env,
    so that it can train on. Returns ``(env, model, loaded)``.
    """
    import torch as th
    from stable_baselines3 import PPO

    env = penguin_envs.make_vec_env(env_id, n_envs=1, seed=0)
    model = PPO(policy, env, seed=0, **FAST_PPO)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(300)
    assert model.num_timesteps >= 300
    assert any(not th.equal(a, b) for a, b in zip(before, model.policy.parameters()))
    model.save(path)
    loaded = PPO.load(path, env=env if with_env else None)
    assert type(loaded.policy) is type(model.policy)
    obs = env.reset()
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
    )
    return env, model, loaded


def highway_team(env_class: type, seed: int = 0, **kwargs):
    """A highway team env of ``env_class`` built with ``kwargs`` and reset with ``seed``."""
    env = env_class(**kwargs)
    env.reset(seed=seed)
    return env


def pytest_configure(config) -> None:
    config.addinivalue_line(
        "markers", "expensive: starts a subprocess tool or trains for many updates (make test-fast skips it)"
    )


class CountingCallback(BaseCallback):
    """A callback that a zoo YAML can name (``conftest.CountingCallback``): it counts its steps
    under ``tag`` in :attr:`steps`, so that a test sees that training built and called it."""

    steps: dict[str, int] = {}

    def __init__(self, tag: str = "default", verbose: int = 0) -> None:
        super().__init__(verbose)
        self.tag = tag

    def _on_step(self) -> bool:
        CountingCallback.steps[self.tag] = CountingCallback.steps.get(self.tag, 0) + 1
        return True


@pytest.fixture
def zoo_dir(tmp_path: Path):
    """Write ``<tmp>/zoo/<model>.yml``: the committed entry of ``env_id`` with ``changes`` over it
    (a value of :data:`DELETE` removes the key); returns the folder."""

    def write(model: str = "gnn", env_id: str = "Spread-v0", **changes: object) -> Path:
        folder = tmp_path / "zoo"
        folder.mkdir(exist_ok=True)
        entry = yaml.safe_load((ROOT / "zoo_configs" / f"{model}.yml").read_text())[env_id]
        for key, value in changes.items():
            if value is DELETE:
                entry.pop(key, None)
            else:
                entry[key] = value
        (folder / f"{model}.yml").write_text(yaml.safe_dump({env_id: entry}))
        return folder

    return write


#: ``zoo_dir(key=DELETE)`` removes ``key`` from the entry.
DELETE = object()


#: Random-action returns of the conditions of :func:`hand_made_returns`.
HAND_MADE_RANDOM = {"Spread-v0": -25.0, "Tag-v0": 2.6}


@pytest.fixture
def hand_made_returns() -> dict[tuple[str, str], dict[int, float]]:
    """Final returns of PEnGUiN and the GNN over 5 seeds on Spread-v0 and Tag-v0 (random actions at
    :data:`HAND_MADE_RANDOM`): PEnGUiN's seed 4 collapsed on Spread-v0 (-60, below random), the
    GNN's seed 2 on Tag-v0 ends below random (2.0); every Spread-v0 return is below 0."""
    return {
        ("Spread-v0", "penguin"): {0: -18.0, 1: -19.0, 2: -20.0, 3: -17.0, 4: -60.0},
        ("Spread-v0", "gnn"): {0: -21.0, 1: -22.0, 2: -23.0, 3: -24.0, 4: -22.5},
        ("Tag-v0", "penguin"): {0: 70.0, 1: 68.0, 2: 72.0, 3: 71.0, 4: 69.0},
        ("Tag-v0", "gnn"): {0: 3.0, 1: 4.0, 2: 2.0, 3: 5.0, 4: 3.5},
    }
