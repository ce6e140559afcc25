"""The train entry point, the train driver, the enjoy recorder and the rl_zoo3 path, as smoke runs."""

from __future__ import annotations

import csv
import hashlib
import importlib.metadata
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch as th
import yaml
from conftest import ROOT
from stable_baselines3 import PPO

from sb3_penguin import edge_kernel, network_kernel
from sb3_penguin.experiments.enjoy import latest_run, record
from sb3_penguin.experiments.provenance import LOCK_FILE, cpu_model, lock_record
from sb3_penguin.experiments.run_config import (
    AGENT_SLOTS,
    RunConfig,
    load_hyperparams,
    parse_hyperparams,
    plan_budget,
)
from sb3_penguin.experiments.train import build_parser, fresh_run_dir, main, train

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def test_train_entry_point_writes_every_artifact(tmp_path, capsys) -> None:
    """The command line that ``make train`` runs, called in-process with make's default env."""
    main(
        ["--steps", "100", "--n-envs", "1", "--threads", "1", "--log-dir", str(tmp_path), "--no-progress-bar"]
    )
    run = tmp_path / "SpreadBias-v0" / "penguin" / "0"
    assert str(run) in capsys.readouterr().out
    for name in ("model.zip", "config.yml", "monitor.csv", "progress.csv"):
        assert (run / name).is_file(), name
    assert list(run.glob("events.out.tfevents.*"))
    config = yaml.safe_load((run / "config.yml").read_text())
    assert config["env_id"] == "SpreadBias-v0" and config["seed"] == 0 and config["num_timesteps"] >= 100
    assert config["hyperparams"]["learning_rate"] == pytest.approx(3e-4)
    assert config["native_kernel"] is edge_kernel.native_available()
    assert config["compute_path"] == network_kernel.compute_path() and config["cpu"] == cpu_model()
    versions = config["versions"]
    assert versions["git_commit"]
    for name in ("mpe2", "pettingzoo", "highway_env", "supersuit", "numpy", "stable_baselines3", "gymnasium"):
        assert versions[name] == importlib.metadata.version(name.replace("_", "-")), name
    assert versions["torch"] == th.__version__
    assert versions["lock_sha256"] == hashlib.sha256(LOCK_FILE.read_bytes()).hexdigest()
    progress = list(csv.DictReader((run / "progress.csv").open()))
    assert "symmetry_score/mean" in progress[-1]
    # 100 < one rollout of 249: one rollout of n_steps=34 (102 agent-steps); its update's
    # statistics are written, not left in the logger
    assert config["num_timesteps"] == 102 and config["hyperparams"]["n_steps"] == 34
    assert progress[-1]["train/n_updates"] == "10" and progress[-1]["train/loss"]


def test_the_deprecated_backend_option_warns_and_sets_the_simulator() -> None:
    parser = build_parser()
    with pytest.warns(DeprecationWarning, match="--backend is deprecated; use --simulator"):
        old = parser.parse_args(["--backend", "mpe2"])
    assert vars(old) == vars(parser.parse_args(["--simulator", "mpe2"]))
    assert "--backend" not in parser.format_help()


def test_lock_record_names_packages_that_differ_from_the_lock(tmp_path) -> None:
    lock = tmp_path / "lock.txt"
    lock.write_text(
        "# a comment\nmpe2==0.9.0\n    # via sb3-penguin\ntorch==" + th.__version__.split("+")[0] + "\n"
    )
    record = lock_record(lock)
    assert record["lock_sha256"] == hashlib.sha256(lock.read_bytes()).hexdigest()
    differs = record["differs_from_lock"]
    assert differs["mpe2"] == {"installed": importlib.metadata.version("mpe2"), "locked": "0.9.0"}
    assert "torch" not in differs  # the local label (+cpu) is not a difference
    assert differs["numpy"]["locked"] is None  # not in this lock at all
    assert lock_record(tmp_path / "missing.txt")["lock_sha256"] is None


def test_runs_are_never_overwritten(tmp_path) -> None:
    first = fresh_run_dir(tmp_path, "Spread-v0", "gnn", 3)
    second = fresh_run_dir(tmp_path, "Spread-v0", "gnn", 3)
    assert first.name == "3" and second.name == "3_2" and first.is_dir() and second.is_dir()


@pytest.mark.parametrize("policy", ["gnn", "mlp"])
def test_train_on_tag_and_enjoy_renders_a_gif(policy: str, tmp_path) -> None:
    config = RunConfig.resolve(env_id="Tag-v0", policy=policy, steps=60, copies=1)
    run = train(config=config, log_root=tmp_path, progress_bar=False, verbose=0)
    assert latest_run(tmp_path, "Tag-v0", policy) == run
    gif, returns = record(run)
    assert gif.stat().st_size > 1000 and len(returns) == 1
    from PIL import Image

    # 26 rendered frames (reset + max_cycles = 25); PIL merges identical consecutive ones.
    assert Image.open(gif).n_frames >= 20


@pytest.mark.expensive
def test_ctrl_c_saves_the_model_and_logs(tmp_path) -> None:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sb3_penguin.experiments.train",
            "--env",
            "Spread-v0",
            "--policy",
            "gnn",
            "--steps",
            "10000000",
        ]
        + ["--n-envs", "1", "--log-dir", str(tmp_path), "--no-progress-bar"],
        cwd=ROOT,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    run = tmp_path / "Spread-v0" / "gnn" / "0"
    deadline = time.time() + 120
    while not (run / "progress.csv").exists() or (run / "progress.csv").stat().st_size == 0:
        assert time.time() < deadline and proc.poll() is None, "training did not start"
        time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, output[-2000:]
    assert (run / "model.zip").is_file()
    config = yaml.safe_load((run / "config.yml").read_text())
    assert config["interrupted"] is True and config["num_timesteps"] > 0


def test_unknown_policy_and_env_errors() -> None:
    with pytest.raises(ValueError, match="valid policies are"):
        load_hyperparams("e3nn", "Spread-v0")
    with pytest.raises(ValueError, match="has no entry for 'Sprad-v0'"):
        load_hyperparams("penguin", "Sprad-v0")
    with pytest.raises(FileNotFoundError, match="pass --conf-dir"):
        load_hyperparams("penguin", "Spread-v0", config_dir=Path("/nonexistent"))


@pytest.mark.expensive
def test_rl_zoo3_trains_and_enjoys(tmp_path) -> None:
    train_cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "Spread-v0"]
    train_cmd += ["--gym-packages", "penguin_envs", "--conf-file", str(ROOT / "zoo_configs" / "gnn.yml")]
    train_cmd += ["-n", "200", "-f", str(tmp_path), "--seed", "0", "--hyperparams", "n_envs:1", "n_steps:16"]
    train_cmd += ["batch_size:48", "n_epochs:1"]
    out = subprocess.run(train_cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    assert list((tmp_path / "ppo").glob("Spread-v0_1/Spread-v0.zip"))
    enjoy_cmd = [sys.executable, "-m", "rl_zoo3.enjoy", "--algo", "ppo", "--env", "Spread-v0"]
    # rl_zoo3.enjoy's per-episode printing assumes one VecEnv slot (`if done:` on an array);
    # the agent-slots env always has several, so replay with --n-envs 2 skips that block.
    enjoy_cmd += [
        "--gym-packages",
        "penguin_envs",
        "-f",
        str(tmp_path),
        "-n",
        "60",
        "--no-render",
        "--n-envs",
        "2",
    ]
    out = subprocess.run(enjoy_cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]


def test_budget_is_rounded_to_whole_rollouts() -> None:
    assert plan_budget(steps=10_000, n_steps=83, copies=8, agents=3, fixed_n_steps=False) == (
        83,
        11_952,
        "10,000 agent-steps requested = 5.02 rollouts of 1,992; training 6 rollouts = 11,952 agent-steps",
    )
    assert plan_budget(steps=1_992, n_steps=83, copies=8, agents=3, fixed_n_steps=False)[1:] == (
        1_992,
        "1,992 agent-steps requested = 1.00 rollouts of 1,992; training 1 rollout = 1,992 agent-steps",
    )
    # Racetrack-v0: 8 copies x 2 vehicles x 1500 steps = 24,000 agent-steps per rollout
    n_steps, total, message = plan_budget(steps=2_000, n_steps=1_500, copies=8, agents=2, fixed_n_steps=False)
    assert (n_steps, total) == (125, 2_000)
    assert message.startswith("2,000 agent-steps requested < one rollout of 24,000 (n_steps 1,500 x 8 copies")
    with pytest.raises(
        ValueError, match=r"one rollout of 24,000 agent-steps .*x 2 agents.*--n-steps or --n-envs"
    ):
        plan_budget(steps=2_000, n_steps=1_500, copies=8, agents=2, fixed_n_steps=True)
    with pytest.raises(ValueError, match="positive"):
        plan_budget(steps=0, n_steps=83, copies=1, agents=3, fixed_n_steps=False)


def test_training_runs_the_rounded_budget_and_names_the_env_in_monitor_csv(tmp_path, capsys) -> None:
    main(
        ["--env", "Spread-v0", "--policy", "mlp", "--steps", "100", "--n-steps", "10", "--n-envs", "1"]
        + ["--threads", "1", "--log-dir", str(tmp_path), "--no-progress-bar"]
    )
    out = capsys.readouterr().out
    assert "100 agent-steps requested = 3.33 rollouts of 30; training 4 rollouts = 120 agent-steps" in out
    run = tmp_path / "Spread-v0" / "mlp" / "0"
    config = yaml.safe_load((run / "config.yml").read_text())
    assert config["num_timesteps"] == config["planned_timesteps"] == 120 and config["n_timesteps"] == 100
    assert config["hyperparams"]["n_steps"] == 10
    # statistics of every update: rows after rollouts 2-4 and the final dump
    updates = [row["train/n_updates"] for row in csv.DictReader((run / "progress.csv").open())]
    assert [value for value in updates if value] == ["10", "20", "30", "40"]
    header = (run / "monitor.csv").open().readline()
    assert header.startswith("#") and '"env_id": "Spread-v0"' in header


def test_malformed_yaml_names_the_file_and_line(tmp_path) -> None:
    (tmp_path / "gnn.yml").write_text("Spread-v0:\n  n_steps: 8\n  gamma: 0.9: 1\n")
    with pytest.raises(ValueError, match=r"gnn\.yml is not valid YAML at line 3, column 13") as error:
        load_hyperparams("gnn", "Spread-v0", config_dir=tmp_path)
    assert str(tmp_path) in str(error.value)
    (tmp_path / "gnn.yml").write_text("Spread-v0:\n  n_steps: 8\n  policy: [unclosed\n  gamma: 0.9\n")
    with pytest.raises(
        ValueError, match=r"at line 4, column 8: .*\(while parsing a flow sequence from line 3\)"
    ):
        load_hyperparams("gnn", "Spread-v0", config_dir=tmp_path)


def test_hyperparameter_typo_names_the_file_key_and_closest_key(tmp_path) -> None:
    (tmp_path / "gnn.yml").write_text("Spread-v0:\n  policy: GNNPolicy\n  n_epoch: 10\n")
    logs = tmp_path / "logs"
    with pytest.raises(
        ValueError,
        match=r"gnn\.yml \(Spread-v0\): unknown hyperparameter 'n_epoch'; did you mean 'n_epochs'\?",
    ) as error:
        main(["--env", "Spread-v0", "--policy", "gnn", "--conf-dir", str(tmp_path), "--log-dir", str(logs)])
    assert "Valid keys:" in str(error.value) and "batch_size" in str(error.value)
    assert not logs.exists()


def test_unknown_policy_kwarg_names_the_closest_and_the_valid_ones(tmp_path) -> None:
    logs = tmp_path / "logs"
    with pytest.raises(
        ValueError, match=r"the policy_kwargs argument: .*'n_layer'; did you mean 'n_layers'\?"
    ) as error:
        RunConfig.resolve(env_id="Spread-v0", policy="gnn", steps=100, policy_kwargs={"n_layer": 2})
    assert "hidden_dim" in str(error.value) and "ortho_init" in str(error.value)
    (tmp_path / "gnn.yml").write_text(
        f'Spread-v0:\n  policy: GNNPolicy\n  vec_env_wrapper: {AGENT_SLOTS}\n  policy_kwargs: "dict(hiden_dim=8)"\n'
    )
    with pytest.raises(
        ValueError, match=r"gnn\.yml \(Spread-v0\): .*'hiden_dim'; did you mean 'hidden_dim'\?"
    ):
        main(["--env", "Spread-v0", "--policy", "gnn", "--conf-dir", str(tmp_path), "--log-dir", str(logs)])
    assert not logs.exists()


def test_a_misspelt_env_id_is_named_before_the_yaml(tmp_path) -> None:
    with pytest.raises(ValueError, match="Did you mean 'SpreadBias-v0'"):
        main(["--env", "SpreadBais-v0", "--log-dir", str(tmp_path), "--no-progress-bar"])
    assert list(tmp_path.iterdir()) == []


def test_a_run_that_fails_before_its_first_update_leaves_no_folder(tmp_path, monkeypatch) -> None:
    from stable_baselines3 import PPO

    def fail(*args: object, **kwargs: object) -> bool:
        raise RuntimeError("the first rollout failed")

    monkeypatch.setattr(PPO, "collect_rollouts", fail)
    config = RunConfig.resolve(env_id="Spread-v0", policy="mlp", steps=30, copies=1)
    with pytest.raises(RuntimeError, match="the first rollout failed"):
        train(config=config, log_root=tmp_path, progress_bar=False, verbose=0)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="smaller than one rollout"):  # an explicit n_steps too large
        main(
            ["--env", "Spread-v0", "--policy", "mlp", "--steps", "30", "--n-envs", "1", "--n-steps", "83"]
            + ["--log-dir", str(tmp_path)]
        )
    assert list(tmp_path.iterdir()) == []


def test_hyperparams_replace_yaml_entries_as_rl_zoo_does(tmp_path) -> None:
    overrides = parse_hyperparams(
        ["policy_kwargs:dict(action_bound=3.0, value_position_bound=2.0)", "gamma:0.9"]
    )
    assert overrides == {"policy_kwargs": "dict(action_bound=3.0, value_position_bound=2.0)", "gamma": 0.9}
    config = RunConfig.resolve(
        env_id="Spread-v0", policy="penguin", steps=60, copies=1, hyperparams=overrides
    )
    run = train(config=config, log_root=tmp_path, progress_bar=False, verbose=0)
    config = yaml.safe_load((run / "config.yml").read_text())
    assert config["hyperparams"]["gamma"] == 0.9
    assert "'action_bound': 3.0" in config["hyperparams"]["policy_kwargs"]
    model = PPO.load(run / "model.zip")
    bounds = {"action_bound": 3.0, "value_position_bound": 2.0, "distance_bound": 3.0}
    assert model.policy.mlp_extractor.bounds == config["bounds"] == bounds


@pytest.mark.parametrize(
    ("items", "message"),
    [(["gamma0.9"], "KEY:VALUE"), (["gamma:zero"], "is not a Python value")],
)
def test_malformed_hyperparams_are_named(items, message) -> None:
    with pytest.raises(ValueError, match=message):
        parse_hyperparams(items)


def test_an_unknown_hyperparam_is_named_with_its_source(tmp_path) -> None:
    with pytest.raises(
        ValueError, match=r"--hyperparams.*unknown hyperparameter 'gama'; did you mean 'gamma'"
    ):
        RunConfig.resolve(env_id="Spread-v0", policy="gnn", steps=100, hyperparams={"gama": 0.9})
