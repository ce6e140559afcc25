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

from sb3_penguin.experiments.enjoy import latest_run, record
from sb3_penguin.experiments.provenance import LOCK_FILE, lock_record
from sb3_penguin.experiments.train import fresh_run_dir, load_hyperparams, main, train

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
    versions = config["versions"]
    assert versions["git_commit"]
    for name in ("mpe2", "pettingzoo", "highway_env", "supersuit", "numpy", "stable_baselines3", "gymnasium"):
        assert versions[name] == importlib.metadata.version(name.replace("_", "-")), name
    assert versions["torch"] == th.__version__
    assert versions["lock_sha256"] == hashlib.sha256(LOCK_FILE.read_bytes()).hexdigest()
    progress = list(csv.DictReader((run / "progress.csv").open()))
    assert "symmetry_score/mean" in progress[-1]
    # one rollout of 249 agent-steps: its update's statistics are written, not left in the logger
    assert progress[-1]["train/n_updates"] == "10" and progress[-1]["train/loss"]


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
    run = train("Tag-v0", policy, steps=60, n_envs=1, log_root=tmp_path, progress_bar=False, verbose=0)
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
