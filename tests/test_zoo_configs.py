"""The zoo YAML files encode the paper's hyperparameter tables (appendix "Additional Training Details")
and are their one source, sb3_penguin.experiments.zoo_yaml, rendered."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
import yaml

from penguin_envs import MPE_IDS
from sb3_penguin.experiments import zoo_yaml
from sb3_penguin.experiments.run_config import POLICY_CHOICES, parse_policy_kwargs, resolve_class

CONFIG_DIR = Path(__file__).resolve().parent.parent / "zoo_configs"
#: The ablations: PEnGUiN's YAML with another policy.
ABLATIONS = ("blend", "rpp")
MODELS = ("penguin", "e2gn2", "egnn", "gnn", "mlp", *ABLATIONS)
#: The paper's Table "hyperparameters for MPE".
PAPER_MPE = {
    "train_batch": 2000,
    "minibatch": 1000,
    "clip_range": 0.2,
    "learning_rate": 30e-5,
    "n_epochs": 10,
    "gamma": 0.99,
    "gae_lambda": 0.95,
}
#: Learning agents per MPE env in the paper (3 spread agents, 3 tag pursuers).
MPE_AGENTS = 3
HIGHWAY_IDS = ("Racetrack-v0", "Roundabout-v0")
#: The paper's Table "PPO Common Hyperparameters for Highway-env" (batch sizes in EpisodeLength).
PAPER_HIGHWAY = {
    "train_batch_episodes": 16,
    "minibatch_episodes": 4,
    "clip_range": 0.2,
    "learning_rate": 45e-5,
    "n_epochs": 10,
    "gamma": 0.99,
    "gae_lambda": 0.95,
}
#: PPO settings that the tables leave out, from the paper's PPO (RLlib): no gradient clipping
#: (RLlib's ``grad_clip=None``; SB3's default ``max_grad_norm=0.5`` would clip the separate policy
#: and value networks' gradients together).
RLLIB_DEFAULTS = {"max_grad_norm": math.inf}
#: Episode lengths in policy steps (highway-env's durations: 300 s at 5 Hz, 11 s at 1 Hz).
HIGHWAY_EPISODE_LENGTH = {"Racetrack-v0": 1500, "Roundabout-v0": 11}
POLICY_CLASSES = {
    "penguin": "PenguinPolicy",
    "e2gn2": "E2GN2Policy",
    "egnn": "EGNNPolicy",
    "gnn": "GNNPolicy",
    "mlp": "MultiInputPolicy",
    "blend": "BlendPolicy",
    "rpp": "RPPPolicy",
}


def load(model: str) -> dict:
    return yaml.safe_load((CONFIG_DIR / f"{model}.yml").read_text())


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("env_id", MPE_IDS)
def test_mpe_entries_match_the_paper(model: str, env_id: str) -> None:
    entry = load(model)[env_id]
    slots = entry["n_envs"] * MPE_AGENTS
    rollout = slots * entry["n_steps"]
    # 2000 is not a multiple of 3 agents: the largest whole rollout not above it.
    assert rollout == (PAPER_MPE["train_batch"] // slots) * slots
    assert abs(rollout - PAPER_MPE["train_batch"]) / PAPER_MPE["train_batch"] < 0.005
    assert rollout % entry["batch_size"] == 0
    assert rollout // entry["batch_size"] == PAPER_MPE["train_batch"] // PAPER_MPE["minibatch"]
    assert abs(entry["batch_size"] - PAPER_MPE["minibatch"]) / PAPER_MPE["minibatch"] < 0.005
    for key in ("clip_range", "learning_rate", "n_epochs", "gamma", "gae_lambda"):
        assert entry[key] == pytest.approx(PAPER_MPE[key], rel=1e-12), key
    for key, value in RLLIB_DEFAULTS.items():
        assert entry[key] == value, key
    assert isinstance(entry["n_timesteps"], float) and entry["n_timesteps"] >= 1e5
    assert entry["policy"].rsplit(".", 1)[-1] == POLICY_CLASSES[model]


@pytest.mark.parametrize("model", MODELS)
def test_policy_kwargs_give_two_by_32_mlps(model: str) -> None:
    entry = load(model)["SpreadBias-v0"]
    kwargs = parse_policy_kwargs(entry["policy_kwargs"])
    if model == "mlp":
        assert kwargs == {"net_arch": [32, 32]}
    else:
        assert kwargs["hidden_dim"] == 32 and kwargs["n_layers"] >= 1


@pytest.mark.parametrize("model", MODELS)
def test_classes_named_in_the_yaml_import(model: str) -> None:
    entry = load(model)["Tag-v0"]
    if "." in entry["policy"]:
        assert resolve_class(entry["policy"]).__name__ == POLICY_CLASSES[model]
    assert callable(resolve_class(entry["vec_env_wrapper"]))


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
def test_highway_entries_match_the_paper(model: str, env_id: str) -> None:
    from penguin_envs.highway.config import env_class
    from penguin_envs.highway.envs import episode_length

    entry = load(model)[env_id]
    config = env_class(env_id).make_config(**entry.get("env_kwargs", {}))
    length = episode_length(config)
    assert length == HIGHWAY_EPISODE_LENGTH[env_id]
    slots = entry["n_envs"] * config["controlled_vehicles"]
    assert slots * entry["n_steps"] == length * PAPER_HIGHWAY["train_batch_episodes"]
    assert entry["batch_size"] == length * PAPER_HIGHWAY["minibatch_episodes"]
    for key in ("clip_range", "learning_rate", "n_epochs", "gamma", "gae_lambda"):
        assert entry[key] == pytest.approx(PAPER_HIGHWAY[key], rel=1e-12), key
    for key, value in RLLIB_DEFAULTS.items():
        assert entry[key] == value, key
    assert isinstance(entry["n_timesteps"], float) and entry["n_timesteps"] >= 1e5
    assert entry["policy"].rsplit(".", 1)[-1] == POLICY_CLASSES[model]
    assert entry["policy_kwargs"] == load(model)["SpreadBias-v0"]["policy_kwargs"]
    assert resolve_class(entry["vec_env_wrapper"]).__name__ == "AgentSlotsVecEnv"
    # the YAML comment states the EpisodeLength it encodes
    text = (CONFIG_DIR / f"{model}.yml").read_text()
    assert re.search(rf"#\s+{env_id}:\s+EpisodeLength = {length}\b", text)


def test_every_yaml_is_a_policy_choice_of_make_train() -> None:
    assert {path.stem for path in CONFIG_DIR.glob("*.yml")} == set(POLICY_CHOICES) == set(MODELS)


@pytest.mark.parametrize("model", ABLATIONS)
def test_ablation_entries_are_penguins_but_for_the_policy(model: str) -> None:
    penguin, table = load("penguin"), load(model)
    assert set(table) == set(penguin)
    for env_id, entry in penguin.items():
        assert table[env_id] == {**entry, "policy": f"sb3_penguin.policies.{POLICY_CLASSES[model]}"}, env_id


@pytest.mark.parametrize("model", MODELS)
def test_every_file_is_the_shared_source_rendered(model: str) -> None:
    """Each committed file is what ``python -m sb3_penguin.experiments.zoo_yaml`` writes."""
    assert (CONFIG_DIR / f"{model}.yml").read_text() == zoo_yaml.render(model)
    assert yaml.safe_load(zoo_yaml.render(model)) == load(model)


def test_the_shared_source_check_sees_a_changed_or_missing_file(tmp_path: Path) -> None:
    """Negative control of the test above: a copy with one hyperparameter changed (or a file
    gone) is reported, and writing the files makes the copy agree again."""
    for model in MODELS:
        (tmp_path / f"{model}.yml").write_text((CONFIG_DIR / f"{model}.yml").read_text())
    assert zoo_yaml.stale(tmp_path) == [] == zoo_yaml.stale(CONFIG_DIR)
    text = (tmp_path / "gnn.yml").read_text()
    assert text.count("  n_steps: 83\n") == 1
    (tmp_path / "gnn.yml").write_text(text.replace("  n_steps: 83\n", "  n_steps: 84\n"))
    (tmp_path / "rpp.yml").unlink()
    assert zoo_yaml.stale(tmp_path) == ["gnn.yml", "rpp.yml"]
    assert zoo_yaml.main(["--check", "--out", str(tmp_path)]) == 1
    assert zoo_yaml.write(tmp_path) == [tmp_path / "gnn.yml", tmp_path / "rpp.yml"]
    assert zoo_yaml.stale(tmp_path) == [] and zoo_yaml.main(["--check", "--out", str(tmp_path)]) == 0
