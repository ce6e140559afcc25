"""The ID table: registration, defaults, composition by keyword arguments, and bad input."""

from __future__ import annotations

import importlib

import gymnasium as gym
import numpy as np
import pytest

import penguin_envs
from penguin_envs.mpe import config as mpe_config

PAPER_IDS = (
    "Spread-v0",
    "SpreadBias-v0",
    "SpreadSafety-v0",
    "SpreadDecoy-v0",
    "Tag-v0",
    "TagBias-v0",
    "TagSafety-v0",
    "TagDecoy-v0",
)


def test_mpe_ids_are_the_papers_eight():
    assert penguin_envs.MPE_IDS == PAPER_IDS
    assert penguin_envs.ENV_IDS == PAPER_IDS + ("Racetrack-v0", "Roundabout-v0")


def test_every_id_belongs_to_exactly_one_family():
    ids = [env_id for family in penguin_envs.FAMILIES for env_id in family.ids]
    assert sorted(ids) == sorted(penguin_envs.ENV_IDS) and len(ids) == len(set(ids))
    for family in penguin_envs.FAMILIES:
        assert set(family.team_envs) == set(family.ids)
        assert family.default_simulator in family.simulators and family.train_simulator in family.simulators


@pytest.mark.parametrize("env_id", PAPER_IDS)
def test_registered_with_gymnasium(env_id):
    spec = gym.spec(env_id)
    assert spec.entry_point == "penguin_envs.mpe.team:MPETeamEnv"
    assert spec.kwargs == {"env_id": env_id}


@pytest.mark.parametrize("env_id", ["Spread-v0", "TagDecoy-v0", "Racetrack-v0", "Roundabout-v0"])
def test_default_config_is_what_the_env_is_built_with(env_id):
    """One config style for every family: ``default_config(ID)`` holds every knob and its default."""
    config = penguin_envs.default_config(env_id)
    env = gym.make(env_id).unwrapped
    built = env.core.config if hasattr(env, "core") else env.config
    # a default of None is resolved at construction (highway-env's offscreen_rendering)
    assert {key: built[key] for key, value in config.items() if value is not None} == {
        key: value for key, value in config.items() if value is not None
    }
    env.close()


def test_registration_is_idempotent():
    before = {env_id: gym.spec(env_id) for env_id in PAPER_IDS}
    importlib.reload(penguin_envs)
    penguin_envs.register_envs()
    assert all(gym.spec(env_id) is before[env_id] for env_id in PAPER_IDS)


@pytest.mark.parametrize(
    ("env_id", "expected"),
    [
        (
            "Spread-v0",
            {"obs_bias": (0.0, 0.0), "safety_penalty": 0.0, "n_decoys": 0, "objective_positions": None},
        ),
        ("SpreadBias-v0", {"obs_bias": (0.3, 0.0), "safety_penalty": 0.0, "n_decoys": 0}),
        ("SpreadSafety-v0", {"safety_penalty": -5.0, "spawn_outside_region": True, "obs_bias": (0.0, 0.0)}),
        (
            "SpreadDecoy-v0",
            {
                "n_decoys": 3,
                "objective_positions": ((1.5, 0.9), (-0.9, 0.0), (-0.5, -0.5)),
                "safety_penalty": 0.0,
            },
        ),
        ("Tag-v0", {"obs_bias": (0.0, 0.0), "safety_penalty": 0.0, "n_decoys": 0, "n_obstacles": 2}),
        ("TagBias-v0", {"obs_bias": (0.3, 0.0)}),
        ("TagSafety-v0", {"safety_penalty": -15.0, "spawn_outside_region": False}),
        ("TagDecoy-v0", {"n_decoys": 1, "objective_positions": ((0.75, 0.75),)}),
    ],
)
def test_default_config_has_the_papers_values(env_id, expected):
    config = penguin_envs.default_config(env_id)
    for key, value in expected.items():
        assert config[key] == value, key
    assert config["n_agents"] == 3
    assert config["max_cycles"] == 25
    assert config["safety_region"] == (0.0, 0.0, np.inf, np.inf)


def test_default_config_is_a_fresh_copy():
    config = penguin_envs.default_config("SpreadDecoy-v0")
    config["n_decoys"] = 99
    assert penguin_envs.default_config("SpreadDecoy-v0")["n_decoys"] == 3


def test_tag_evader_defaults():
    config = penguin_envs.default_config("Tag-v0")
    assert config["evader_force_norm"] == pytest.approx(1.0 / 3.0)
    assert config["evader_repulsion"] == 0.3
    assert config["evader_repulsion_cap"] == 2.0
    assert config["evader_force_scale"] == 4.0
    assert "local_ratio" not in config
    assert "evader_force_scale" not in penguin_envs.default_config("Spread-v0")


@pytest.mark.parametrize(
    ("bad_id", "closest"),
    [
        ("SpreadBais-v0", "SpreadBias-v0"),
        ("tag-v0", "Tag-v0"),
        ("TagDecoy", "TagDecoy-v0"),
        ("Spread-v1", "Spread-v0"),
    ],
)
@pytest.mark.parametrize(
    "make",
    [penguin_envs.parallel_env, penguin_envs.make_vec_env, penguin_envs.default_config],
    ids=lambda f: f.__name__,
)
def test_unknown_id_lists_valid_ids_and_closest_match(make, bad_id, closest):
    with pytest.raises(ValueError) as error:
        make(bad_id)
    message = str(error.value)
    assert f"Did you mean {closest!r}" in message
    assert all(env_id in message for env_id in PAPER_IDS)


@pytest.mark.parametrize(
    ("env_id", "kwargs", "suggestion"),
    [
        ("Spread-v0", {"bias": (0.3, 0.0)}, None),
        ("Spread-v0", {"obs_bais": (0.3, 0.0)}, "obs_bias"),
        ("Spread-v0", {"evader_force_scale": 1.0}, None),  # a tag knob on spread
        ("Tag-v0", {"local_ratio": 0.5}, None),  # a spread knob on tag
        ("TagSafety-v0", {"safety_penalt": -1.0}, "safety_penalty"),
    ],
)
@pytest.mark.parametrize(
    "make",
    [penguin_envs.parallel_env, penguin_envs.make_vec_env, gym.make],
    ids=["parallel_env", "make_vec_env", "gym.make"],
)
def test_unknown_kwarg_names_the_valid_ones(make, env_id, kwargs, suggestion):
    with pytest.raises(TypeError) as error:
        make(env_id, **kwargs)
    message = str(error.value)
    assert repr(next(iter(kwargs))) in message
    assert all(name in message for name in penguin_envs.default_config(env_id))
    if suggestion is not None:
        assert f"did you mean {suggestion!r}" in message


@pytest.mark.parametrize(
    ("env_id", "kwargs", "fragment"),
    [
        ("Spread-v0", {"obs_bias": (0.3,)}, "obs_bias"),
        ("Spread-v0", {"obs_bias": (np.nan, 0.0)}, "obs_bias"),
        ("Spread-v0", {"n_agents": 0}, "n_agents"),
        ("Spread-v0", {"n_agents": 2.5}, "n_agents"),
        ("Spread-v0", {"max_cycles": 0}, "max_cycles"),
        ("Spread-v0", {"safety_region": (1.0, 0.0, 0.0, 1.0)}, "safety_region"),
        ("Spread-v0", {"objective_positions": ((0.0, 0.0),)}, "objective_positions"),
        ("Tag-v0", {"objective_positions": ((0.0, 0.0), (1.0, 1.0))}, "objective_positions"),
        ("Spread-v0", {"local_ratio": 1.5}, "local_ratio"),
        ("Spread-v0", {"n_decoys": -1}, "n_decoys"),
        ("Tag-v0", {"evader_force_scale": -1.0}, "evader_force_scale"),
        ("Tag-v0", {"decoy_bound": 0.0}, "decoy_bound"),
    ],
)
def test_bad_values_name_the_kwarg(env_id, kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        mpe_config.make_config(env_id, **kwargs)


@pytest.mark.parametrize("simulator", ["jax", "vmas", ""])
def test_unknown_simulator(simulator):
    with pytest.raises(ValueError, match="simulator.*mpe2"):
        penguin_envs.make_vec_env("Spread-v0", simulator=simulator)


def test_the_deprecated_backend_keyword_warns_and_picks_the_same_simulator():
    with pytest.warns(DeprecationWarning, match="the keyword backend is deprecated; use simulator"):
        old = penguin_envs.make_vec_env("Spread-v0", n_envs=2, seed=0, backend="batched")
    new = penguin_envs.make_vec_env("Spread-v0", n_envs=2, seed=0, simulator="batched")
    try:
        assert type(old) is type(new) and old.num_envs == new.num_envs
        old_obs, new_obs = old.reset(), new.reset()
        for key in new_obs:
            np.testing.assert_array_equal(old_obs[key], new_obs[key])
    finally:
        old.close()
        new.close()
    with pytest.raises(TypeError, match="backend is deprecated, pass simulator only"):
        penguin_envs.make_vec_env("Spread-v0", simulator="mpe2", backend="batched")


@pytest.mark.parametrize("n_envs", [0, -1, 1.5, True])
def test_bad_n_envs(n_envs):
    with pytest.raises(ValueError, match="n_envs"):
        penguin_envs.make_vec_env("Spread-v0", n_envs=n_envs)


@pytest.mark.parametrize(
    ("env_id", "kwargs", "n_agents", "n_nodes"),
    [
        ("Spread-v0", {}, 3, 6),
        ("Spread-v0", {"n_agents": 4}, 4, 8),
        ("SpreadDecoy-v0", {}, 3, 9),
        ("Spread-v0", {"n_decoys": 2}, 3, 8),
        ("Tag-v0", {}, 3, 6),
        ("Tag-v0", {"n_agents": 2, "n_obstacles": 0}, 2, 3),
        ("TagDecoy-v0", {}, 3, 7),
        ("TagBias-v0", {"n_decoys": 2}, 3, 8),
    ],
)
def test_kwargs_compose_variants(env_id, kwargs, n_agents, n_nodes):
    env = penguin_envs.parallel_env(env_id, **kwargs)
    assert len(env.possible_agents) == n_agents
    assert env.observation_space(env.possible_agents[0])["positions"].shape == (n_nodes, 2)
    obs, _ = env.reset(seed=0)
    assert obs[env.possible_agents[0]]["features"].shape == (n_nodes, 4)


def test_every_knob_reaches_the_scenario():
    env = penguin_envs.parallel_env(
        "Tag-v0",
        obs_bias=(0.6, -0.1),
        safety_penalty=-2.0,
        safety_region=(-1.0, -1.0, 0.0, 0.0),
        evader_force_scale=1.5,
        max_cycles=7,
    )
    scenario = env.core.scenario
    assert scenario.bias.shift == (0.6, -0.1)
    assert scenario.region.penalty == -2.0
    assert scenario.region.bounds == (-1.0, -1.0, 0.0, 0.0)
    assert scenario.evader_policy.force_scale == 1.5
    assert env.max_cycles == 7
