"""The KL early stop check (:mod:`sb3_penguin.experiments.kl_check`): its parsing of the raw logs,
its table and report, a tiny run of its training and summary, and its probe."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest
from conftest import ROOT
from stable_baselines3 import PPO

from sb3_penguin.experiments import kl_check

COMMITTED = ROOT / "results" / "kl-check"


def test_early_stops_are_counted_with_those_after_one_optimizer_step() -> None:
    log = "\n".join(
        [
            "| train/approx_kl | 0.02 |",
            "Early stopping at step 0 due to reaching max kl: 2.5e+03",
            "Early stopping at step 3 due to reaching max kl: 0.02",
            "Early stopping at step 0 due to reaching max kl: 41.00",
        ]
    )
    assert kl_check.early_stops(log) == (3, 2, 2500.0)
    stops, first, largest = kl_check.early_stops("Early stopping at step 1 due to reaching max kl: 0.02\n")
    assert (stops, first) == (1, 0) and math.isnan(largest)
    assert kl_check.early_stops("") == (0, 0, pytest.approx(math.nan, nan_ok=True))


def test_the_first_update_that_differs_is_read_from_the_value_losses(tmp_path: Path) -> None:
    header = "time/total_timesteps,train/value_loss\n"
    for name, losses in (
        ("a", ["", "5.0", "4.0", "3.0"]),
        ("b", ["", "5.0", "4.5", "3.0"]),
        ("c", ["", "5.0"]),
    ):
        (tmp_path / name).mkdir()
        rows = "".join(f"{100 * (i + 1)},{loss}\n" for i, loss in enumerate(losses))
        (tmp_path / name / "progress.csv").write_text(header + rows)
    assert kl_check.first_difference(tmp_path / "a", tmp_path / "b") == 2
    assert kl_check.first_difference(tmp_path / "a", tmp_path / "a") is None
    assert kl_check.first_difference(tmp_path / "a", tmp_path / "c") is None  # no update to compare


def _row(**changes: object) -> dict[str, object]:
    row: dict[str, object] = {
        "condition": "SpreadBias-v0",
        "model": "penguin",
        "seed": 1,
        "target_kl": 0.01,
        "final_return": -84.03125,
        "max_approx_kl": 5.1e17,
        "jumps": 78,
        "updates": 170,
        "diverged": True,
        "diverged_at_end": True,
        "kl_final_return": -14.90625,
        "kl_max_approx_kl": 0.06,
        "kl_jumps": 0,
        "kl_updates": 170,
        "kl_diverged": False,
        "kl_diverged_at_end": False,
        "early_stops": 5,
        "first_epoch_stops": 0,
        "max_first_epoch_kl": math.nan,
        "first_difference": 52,
    }
    return {**row, **changes}


def test_the_table_reads_back_as_written_and_gives_the_report(tmp_path: Path) -> None:
    rows = [_row(), _row(model="blend", first_epoch_stops=2, max_first_epoch_kl=2.1e6, first_difference=None)]
    kl_check.write_table(tmp_path, rows)
    back = kl_check.read_table(tmp_path)
    assert math.isnan(back[0].pop("max_first_epoch_kl")) and math.isnan(rows[0].pop("max_first_epoch_kl"))
    assert back == rows
    text = kl_check.write_report(tmp_path).read_text()
    assert (
        "| SpreadBias-v0 | PEnGUiN | 1 | -84.03 | 5.1e+17 | 78/170 | yes, still at the end | -14.91 | 0.06 | "
        "0/170 | no | 5 | 0 | 52 |" in text
    )
    assert "| 5 | 2 (2.1e+06) | none |" in text and "`target_kl: 0.01`" in text
    assert "Final return with target_kl minus without: mean +69.12, per run +69.12, +69.12." in text
    assert "Runs with a diverged value network: 2 of 2 without target_kl, 0 with it" in text


def test_the_committed_report_is_rebuilt_from_its_table(tmp_path: Path) -> None:
    shutil.copy(COMMITTED / kl_check.TABLE, tmp_path / kl_check.TABLE)
    assert kl_check.write_report(tmp_path).read_bytes() == (COMMITTED / "results.md").read_bytes()
    # The negative control: one changed return, another report.
    rows = kl_check.read_table(tmp_path)
    rows[0]["kl_final_return"] = float(rows[0]["kl_final_return"]) + 1.0
    kl_check.write_table(tmp_path, rows)
    assert kl_check.write_report(tmp_path).read_bytes() != (COMMITTED / "results.md").read_bytes()


@pytest.mark.expensive  # two training subprocesses
def test_train_and_summarise_a_tiny_cell(tmp_path: Path) -> None:
    """Two one-rollout runs of one cell, without target_kl and with a tiny one: the second stops
    early, and the summary says so."""
    cell = [("Spread-v0", "gnn")]
    (base,) = kl_check.train_cells(tmp_path / "base", cell, seed=0, steps=200, target_kl=None, workers=1)
    (run,) = kl_check.train_cells(tmp_path / "kl", cell, seed=0, steps=200, target_kl=1e-9, workers=1)
    assert run == tmp_path / "kl/runs/Spread-v0/gnn/0" and kl_check.finished(run)
    assert (run / "train.log").is_file() and not (tmp_path / "kl/staging").exists()
    assert "--hyperparams" not in kl_check.train_command("Spread-v0", "gnn", 0, 200, None, tmp_path)
    # A finished run is kept, not trained again.
    mtime = (run / "config.yml").stat().st_mtime_ns
    assert kl_check.train_cells(tmp_path / "kl", cell, seed=0, steps=200, target_kl=1e-9) == [run]
    assert (run / "config.yml").stat().st_mtime_ns == mtime
    (row,) = kl_check.summarise(tmp_path / "kl", tmp_path / "base")
    # One update, stopped once (at the first minibatch past the first optimizer step).
    assert row["target_kl"] == 1e-9 and row["early_stops"] == 1
    log = (run / "train.log").read_text()
    stops = kl_check.early_stops(log)
    assert (row["early_stops"], row["first_epoch_stops"]) == stops[:2] and "Early stopping at step" in log
    assert row["first_difference"] == 1 and row["updates"] == row["kl_updates"] == 1
    with pytest.raises(FileNotFoundError, match="the medium grid's run of that cell"):
        kl_check.summarise(tmp_path / "kl", tmp_path / "nowhere")
    assert base == tmp_path / "base/runs/Spread-v0/gnn/0"
    with pytest.raises(RuntimeError, match="failed .*train.log"):
        kl_check.train_cells(tmp_path / "bad", [("Spread-v0", "no-such-policy")], seed=0, steps=200)


def test_the_probe_reports_one_optimizer_step_and_restores_ppo() -> None:
    original = PPO.train
    text = kl_check.probe("Spread-v0", "gnn", seed=0, update=1, top=3, steps=200)
    assert PPO.train is original
    lines = text.splitlines()
    assert lines[0] == "# One optimizer step of update 1: Spread-v0, gnn, seed 0"
    assert lines[2].startswith("Rollout of ") and "SB3's approx_kl over the rollout" in lines[2]
    samples = [line for line in lines if line.startswith("| ") and "[" in line]
    parameters = [line for line in lines if line.startswith("| `")]
    assert len(samples) == 3 and 1 <= len(parameters) <= 8
    with pytest.raises(RuntimeError, match="training ended before update 3"):
        kl_check.probe("Spread-v0", "gnn", seed=0, update=3, steps=200)
    assert PPO.train is original
