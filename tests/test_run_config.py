"""One run configuration: resolved once from the command line, the zoo YAML and the defaults,
recorded as config.yml and read back; every YAML key honoured as rl-zoo honours it, or refused."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from conftest import DELETE, ROOT, CountingCallback

import penguin_envs
from sb3_penguin.experiments.reproduce.presets import HAND_ALPHA_MODEL, Run
from sb3_penguin.experiments.run_config import (
    AGENT_SLOTS,
    CONFIG_KEYS,
    NON_ALGO_KEYS,
    UNSUPPORTED_ZOO_KEYS,
    RunConfig,
)
from sb3_penguin.experiments.train import train
from sb3_penguin.registry import MODELS

#: The rl-zoo keys that make train reads as rl-zoo does (the others it refuses unless empty).
HONOURED_ZOO_KEYS = {"n_timesteps", "n_envs", "policy", "env_kwargs", "vec_env_wrapper", "callback"}
#: The config.yml keys that the other tools read (runner, aggregation, report, enjoy, provenance).
READ_KEYS = ("env_id", "policy", "seed", "n_timesteps", "planned_timesteps", "n_envs", "env_kwargs")
READ_KEYS += ("simulator", "vec_env", "algo", "hyperparams", "torch_threads")


@pytest.mark.parametrize(
    ("env_id", "options", "simulator", "copies", "agents"),
    [
        ("Spread-v0", {}, "batched", 8, 3),
        ("Spread-v0", {"simulator": "mpe2", "copies": 2}, "mpe2", 2, 3),
        ("TagBias-v0", {"env_kwargs": {"n_agents": 2}, "copies": 1}, "batched", 1, 2),
        ("Racetrack-v0", {}, "highway-env", 8, 2),
        ("Roundabout-v0", {"env_kwargs": {"controlled_vehicles": 3}, "copies": 1}, "highway-env", 1, 3),
    ],
)
def test_simulator_copies_agents_and_slots_are_resolved_once(
    env_id: str, options: dict, simulator: str, copies: int, agents: int
) -> None:
    config = RunConfig.resolve(env_id=env_id, policy="penguin", steps=1000, **options)
    assert (config.simulator, config.copies, config.agents) == (simulator, copies, agents)
    assert config.slots == copies * agents
    # the env that make_vec_env builds from the configuration has exactly those slots
    venv = penguin_envs.make_vec_env(env_id, n_envs=1, simulator=config.simulator, **config.env_kwargs)
    try:
        assert venv.num_envs == config.agents
    finally:
        venv.close()


def test_a_config_yml_that_records_the_simulator_as_backend_reads_back(tmp_path: Path) -> None:
    config = RunConfig.resolve(env_id="Spread-v0", policy="gnn", steps=100, copies=1, simulator="mpe2")
    path = tmp_path / "config.yml"
    config.write(path)
    record = yaml.safe_load(path.read_text())
    path.write_text(yaml.safe_dump({("backend" if k == "simulator" else k): v for k, v in record.items()}))
    assert RunConfig.read(path) == config


def test_the_simulator_is_checked_before_anything_is_built() -> None:
    with pytest.raises(
        ValueError, match="unknown simulator 'mpe3' for Spread-v0; its simulators: mpe2, batched"
    ):
        RunConfig.resolve(env_id="Spread-v0", policy="gnn", simulator="mpe3")
    with pytest.raises(ValueError, match="steps every copy in one process.*vec_env='subproc'"):
        RunConfig.resolve(env_id="Spread-v0", policy="gnn", vec_env="subproc")
    config = RunConfig.resolve(env_id="Spread-v0", policy="gnn", simulator="mpe2", vec_env="subproc")
    assert config.vec_env == "subproc"  # the reference simulator's team envs step in subprocesses


@pytest.mark.parametrize(
    ("env_id", "policy", "options"),
    [
        ("Spread-v0", "penguin", {}),
        ("SpreadBias-v0", "gnn", {"env_kwargs": {"obs_bias": (0.6, 0.0)}, "steps": 100, "copies": 1}),
        ("Tag-v0", "mlp", {"algo": "rllib_ppo", "n_steps": 16, "hyperparams": {"gamma": 0.9}}),
        ("Roundabout-v0", "e2gn2", {"policy_kwargs": {"action_bound": 3.0}, "threads": 2}),
    ],
)
def test_config_yml_round_trips(tmp_path: Path, env_id: str, policy: str, options: dict) -> None:
    config = RunConfig.resolve(env_id=env_id, policy=policy, **options)
    path = tmp_path / "config.yml"
    config.write(path, versions={"torch": "x"}, finished="2026-01-01 00:00:00", num_timesteps=3)
    assert RunConfig.read(path) == config
    record = yaml.safe_load(path.read_text())
    for key in READ_KEYS:
        assert key in record, key
    assert record["slots"] == record["n_envs"] * record["agents"] == config.slots
    assert isinstance(record["hyperparams"]["policy_kwargs"], str)  # a repr, as the runner compares it
    # negative control: a changed record reads back as another configuration
    path.write_text(yaml.safe_dump({**record, "seed": record["seed"] + 1}))
    assert RunConfig.read(path) != config


def test_a_saved_older_config_yml_gives_a_clear_error(tmp_path: Path) -> None:
    """An older train.py recorded no agent count, YAML wrappers, callbacks or budget note: its
    config.yml stays readable as YAML (what the runner and the aggregation read), and
    RunConfig.read says why it cannot rebuild the configuration from it."""
    record = RunConfig.resolve(env_id="Spread-v0", policy="gnn").to_dict()
    older = {
        k: v
        for k, v in record.items()
        if k not in ("agents", "slots", "vec_env_wrapper", "callback", "budget")
    }
    path = tmp_path / "config.yml"
    path.write_text(yaml.safe_dump({**older, "finished": "2026-01-01 00:00:00", "num_timesteps": 3}))
    with pytest.raises(
        ValueError, match=r"has no budget, agents, vec_env_wrapper, callback: an older train\.py"
    ):
        RunConfig.read(path)
    from sb3_penguin.experiments.reproduce.runner import finished_spec_mismatch

    (tmp_path / "model.zip").write_bytes(b"")
    run = Run("Spread-v0", "gnn", 0, int(older["n_timesteps"]))
    assert finished_spec_mismatch(run, tmp_path) is None


def committed_config(folder: str) -> dict:
    """A committed run's ``config.yml`` record: from the folder's records, or a run folder's file."""
    from sb3_penguin.experiments.reproduce.records import read_records

    rows = read_records(ROOT / "results" / folder)
    if rows:
        return dict(rows[0]["config"])
    return yaml.safe_load(next((ROOT / "results" / folder / "runs").glob("*/*/*/config.yml")).read_text())


@pytest.mark.parametrize("folder", ["edge-mlp-check", "medium", "highway-check"])
def test_committed_config_yml_files_stay_readable_and_name_what_they_lack(folder: str) -> None:
    record = committed_config(folder)
    assert record["env_id"] and record["n_envs"] >= 1 and "hyperparams" in record  # what the tools read
    with pytest.raises(ValueError, match=r"has no .*agents.*: an older train\.py wrote it"):
        RunConfig.from_dict(record)


@pytest.mark.parametrize(
    ("record", "message"),
    [
        ({"slots": 5}, r"slots 5 != n_envs 8 x agents 3"),
        ({"shots": 5}, r"keys that a run configuration does not know: \['shots'\]"),
    ],
)
def test_an_inconsistent_config_yml_is_refused(tmp_path: Path, record: dict, message: str) -> None:
    path = tmp_path / "config.yml"
    path.write_text(
        yaml.safe_dump({**RunConfig.resolve(env_id="Spread-v0", policy="gnn").to_dict(), **record})
    )
    with pytest.raises(ValueError, match=message):
        RunConfig.read(path)


def test_policy_kwargs_that_yaml_cannot_record_are_named(tmp_path: Path) -> None:
    from penguin_envs.mpe.asymmetries import safety_region_score

    path = tmp_path / "config.yml"
    as_function = RunConfig.resolve(
        env_id="TagSafety-v0", policy="penguin", policy_kwargs={"symmetry_score": safety_region_score}
    )
    as_function.write(path)
    with pytest.raises(ValueError, match="policy_kwargs .*safety_region_score.* repr"):
        RunConfig.read(path)
    # the runner's form, a dotted path, is imported only when the model is built: it round-trips
    dotted = "penguin_envs.mpe.asymmetries.safety_region_score"
    as_path = RunConfig.resolve(
        env_id="TagSafety-v0", policy="penguin", policy_kwargs={"symmetry_score": dotted}
    )
    as_path.write(path)
    assert RunConfig.read(path) == as_path
    assert as_path.model_policy_kwargs()["symmetry_score"] is safety_region_score
    with pytest.raises(ValueError, match="symmetry_score 'penguin_envs.nowhere.score' does not import"):
        RunConfig.resolve(
            env_id="TagSafety-v0",
            policy="penguin",
            policy_kwargs={"symmetry_score": "penguin_envs.nowhere.score"},
        )


def test_every_rl_zoo_key_is_honoured_or_refused() -> None:
    assert set(NON_ALGO_KEYS) == HONOURED_ZOO_KEYS | set(UNSUPPORTED_ZOO_KEYS)
    assert not HONOURED_ZOO_KEYS & set(UNSUPPORTED_ZOO_KEYS)
    config = RunConfig.resolve(env_id="Spread-v0", policy="penguin")
    assert config.vec_env_wrapper == ((AGENT_SLOTS, {}),)
    assert config.callback == (("penguin_envs.zoo.TeamEvaluation", {}),)
    assert set(CONFIG_KEYS) | {"policy_kwargs"} == set(RunConfig.__dataclass_fields__)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"normalize": True}, r"normalize=True is not supported: .*VecNormalize.*set it to false"),
        (
            {"env_wrapper": "gymnasium.wrappers.TimeAwareObservation"},
            r"env_wrapper=.* is not supported: .*vec_env_wrapper",
        ),
        ({"frame_stack": 4}, r"frame_stack=4 is not supported: .*remove the key"),
        ({"monitor_kwargs": {"info_keywords": ["x"]}}, r"monitor_kwargs=.* is not supported"),
        ({"seed": 3}, r"seed does not belong in the YAML entry: --seed sets it"),
        ({"device": "cpu"}, r"device does not belong in the YAML entry: rl-zoo sets it from --device"),
        (
            {"learning_rate": "lin_3e-4"},
            r"learning_rate='lin_3e-4' is one of rl-zoo's schedule strings.*number",
        ),
        (
            {"vec_env_wrapper": DELETE},
            r"vec_env_wrapper must begin with penguin_envs.vec_env.AgentSlotsVecEnv \(got None\)",
        ),
        (
            {"vec_env_wrapper": "stable_baselines3.common.vec_env.VecNormalize"},
            r"vec_env_wrapper must begin with penguin_envs\.vec_env\.AgentSlotsVecEnv",
        ),
        (
            {"vec_env_wrapper": {AGENT_SLOTS: {"flaten": True}}},
            r"vec_env_wrapper penguin_envs\.vec_env\.AgentSlotsVecEnv takes only flatten, got \['flaten'\]",
        ),
        (
            {"vec_env_wrapper": [AGENT_SLOTS, "penguin_envs.nowhere.Wrapper"]},
            r"vec_env_wrapper 'penguin_envs\.nowhere\.Wrapper' does not import",
        ),
        (
            {"callback": "stable_baselines3.PPO"},
            r"callback 'stable_baselines3\.PPO' is not an SB3 BaseCallback",
        ),
        (
            {"callback": {"penguin_envs.zoo.TeamEvaluation": {"verbos": 1}}},
            r"callback 'penguin_envs\.zoo\.TeamEvaluation' does not take",
        ),
        ({"callback": 3}, r"callback entries are 'package\.module\.Class'"),
    ],
)
def test_a_yaml_key_that_make_train_would_read_otherwise_is_refused(
    zoo_dir, changes: dict, message: str
) -> None:
    folder = zoo_dir(**changes)
    with pytest.raises(ValueError, match=r"gnn\.yml \(Spread-v0\): " + message):
        RunConfig.resolve(env_id="Spread-v0", policy="gnn", config_dir=folder)
    # negative control: the entry without the change resolves
    assert RunConfig.resolve(env_id="Spread-v0", policy="gnn", config_dir=zoo_dir()).policy == "gnn"


@pytest.mark.parametrize("key", ["normalize", "env_wrapper", "frame_stack", "monitor_kwargs", "callback"])
def test_empty_zoo_keys_mean_nothing_as_in_rl_zoo(zoo_dir, key: str) -> None:
    config = RunConfig.resolve(env_id="Spread-v0", policy="gnn", config_dir=zoo_dir(**{key: None}))
    assert config.callback == (() if key == "callback" else (("penguin_envs.zoo.TeamEvaluation", {}),))


def test_vec_env_wrapper_and_callback_are_applied_as_rl_zoo_applies_them(zoo_dir, tmp_path: Path) -> None:
    """The YAML's wrappers wrap the slots in order (flatten from AgentSlotsVecEnv's keywords) and
    its callbacks are built with their keywords and called during training."""
    from stable_baselines3 import PPO

    folder = zoo_dir(
        "mlp",
        policy="MlpPolicy",
        vec_env_wrapper=[
            {AGENT_SLOTS: {"flatten": True}},
            {"stable_baselines3.common.vec_env.VecFrameStack": {"n_stack": 2}},
        ],
        callback=["penguin_envs.zoo.TeamEvaluation", {"conftest.CountingCallback": {"tag": "yaml"}}],
    )
    config = RunConfig.resolve(
        env_id="Spread-v0",
        policy="mlp",
        steps=30,
        copies=1,
        hyperparams={"batch_size": 30},
        config_dir=folder,
    )
    assert config.flatten
    CountingCallback.steps.clear()
    run = train(config=config, log_root=tmp_path / "logs", progress_bar=False, verbose=0)
    assert CountingCallback.steps["yaml"] == 10  # one call per VecEnv step: 30 agent-steps / 3 slots
    model = PPO.load(run / "model.zip")
    flat = penguin_envs.make_vec_env("Spread-v0", flatten_obs=True).observation_space.shape
    assert model.observation_space.shape == (2 * flat[0],)  # flat vectors, two frames stacked


def test_train_and_resolve_take_keyword_arguments_only(tmp_path: Path) -> None:
    config = RunConfig.resolve(env_id="Spread-v0", policy="gnn", steps=30, copies=1)
    with pytest.raises(TypeError):
        train(config, tmp_path)  # type: ignore[misc]
    with pytest.raises(TypeError):
        train("Spread-v0", "gnn", 30)  # type: ignore[misc]
    with pytest.raises(TypeError):
        RunConfig.resolve("Spread-v0", "gnn")  # type: ignore[misc]
    assert not list(tmp_path.iterdir())


def test_the_runner_trains_the_run_configuration_of_its_cell() -> None:
    hand_alpha = MODELS[HAND_ALPHA_MODEL]
    run = Run(
        "TagSafety-v0", hand_alpha.zoo, 0, 200, model=HAND_ALPHA_MODEL, policy_kwargs=hand_alpha.policy_kwargs
    )
    config = run.run_config(threads=1)
    assert config == RunConfig.resolve(
        env_id="TagSafety-v0",
        policy=hand_alpha.zoo,
        steps=200,
        policy_kwargs={"bounded": True, **hand_alpha.policy_kwargs},
        threads=1,
    )
    assert config.policy_kwargs["symmetry_score"] == hand_alpha.policy_kwargs["symmetry_score"]
    assert callable(config.model_policy_kwargs()["symmetry_score"])
