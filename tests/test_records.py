"""``records.jsonl.gz``: a results folder's runs without their raw logs.

The records hold what aggregation reads from each run folder; with them a folder's tables and
``results.md`` are rebuilt from the committed files alone, a recorded run counts as finished, and its
cell and hyperparameters are checked from its record.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import ROOT, committed_model, data_script

from sb3_penguin.callbacks import ALPHA_SHARES
from sb3_penguin.experiments.reproduce import records
from sb3_penguin.experiments.reproduce.aggregation import (
    Results,
    RunRecord,
    collect,
    discover_runs,
    read_alpha,
)
from sb3_penguin.experiments.reproduce.cli import main
from sb3_penguin.experiments.reproduce.diagnostics import DIAGNOSTICS_VERSION
from sb3_penguin.experiments.reproduce.presets import PRESETS, Run
from sb3_penguin.experiments.reproduce.publish import (
    RECORDED_TABLES,
    WORKING_STATE,
    CompactError,
    aggregate,
    compact,
    compact_copy,
    raw_folder,
    rebuild_report,
)
from sb3_penguin.experiments.reproduce.report import comparison_section
from sb3_penguin.experiments.reproduce.runner import (
    MODEL_RECORD,
    check_plan,
    grid_lock,
    run_grid,
    run_is_finished,
)
from sb3_penguin.experiments.train import CONFIG_DIR

#: The tables that a rebuild writes and that must come out byte for byte as committed: those the
#: records determine, and the two that also count the run folders present.
TABLES = (*RECORDED_TABLES, "results.md", "provenance.json")
#: Every committed results folder with records.
RECORDED = sorted(
    path.parent for path in (ROOT / "results").glob("**/records.jsonl.gz") if "cache" not in path.parts
)


def _committed_copy(folder: Path, target: Path) -> Path:
    """``folder`` as a checkout holds it: without the git-ignored cache and raw run files."""
    raw = shutil.ignore_patterns(*WORKING_STATE, *records.RAW_FILES)
    shutil.copytree(folder, target, ignore=raw)
    return target


def _spread_run(out: Path, seed: int, final: float) -> Run:
    """A finished Spread-v0 GNN run folder with made-up logs (a monitor, a progress file and the
    record of its removed model): what aggregation reads, without training."""
    run = Run("Spread-v0", "gnn", seed, 400)
    folder = run.directory(out)
    folder.mkdir(parents=True)
    entry = yaml.safe_load((CONFIG_DIR / "gnn.yml").read_text())["Spread-v0"]
    config = {
        "env_id": run.env_id,
        "policy": run.policy,
        "seed": seed,
        "n_timesteps": run.steps,
        "env_kwargs": {},
        "hyperparams": {key: value for key, value in entry.items() if key != "policy_kwargs"}
        | {"policy_kwargs": "{'n_layers': 2, 'hidden_dim': 32}"},
        "versions": {"git_commit": "abc", "torch": "2"},
        "num_timesteps": run.steps,
        "finished": "2026-01-01 00:00:00",
        "interrupted": False,
    }
    (folder / "config.yml").write_text(yaml.safe_dump(config))
    (folder / "cell.yml").write_text(yaml.safe_dump({**run.spec(), "host": "test", "git_dirty": False}))
    episodes = [(24, -30.0 + i + seed) for i in range(15)] + [(40, final)]  # the last 10%: one episode
    monitor = '#{"t_start": 0, "env_id": "Spread-v0"}\nr,l,t\n'
    monitor += "".join(f"{r},{length},{i + 1}.0\n" for i, (length, r) in enumerate(episodes))
    (folder / "monitor.csv").write_text(monitor)
    progress = "time/total_timesteps,time/time_elapsed,train/value_loss,train/approx_kl\n"
    progress += "100,1,,\n200,2,50.0,0.01\n300,3,40.0,0.02\n400,4,30.0,0.0\n,,20.0,0.03\n"
    (folder / "progress.csv").write_text(progress)
    diagnostics = {
        "version": DIAGNOSTICS_VERSION,
        "equivariance": {"error": 0.1 + seed, "relative_error": 0.5},
    }
    (folder / MODEL_RECORD).write_text(
        json.dumps({"model_sha256": f"{seed}" * 64, "model_bytes": 10, "diagnostics": diagnostics})
    )
    return run


def test_records_are_reproducible_bytes_and_keep_nan_and_infinity(tmp_path: Path) -> None:
    record = RunRecord(tmp_path / "runs/Spread-v0/gnn/0", "Spread-v0", "gnn", "Spread-v0", "gnn", 0, {}, {})
    record.config = {"hyperparams": {"max_grad_norm": math.inf}, "when": "2026-01-01"}
    record.health = {"max_value_ratio": math.nan, "jumps": 2}
    record.curve = [(10, -1.5), (20, -1.25)]
    row = records.to_record(record, tmp_path, {"file": "model.zip", "sha256": "0" * 64, "bytes": 3}, -25.0)
    path = records.write_records(tmp_path, [row])
    data = path.read_bytes()
    assert data[4:8] == b"\0\0\0\0"  # no timestamp in the gzip header
    assert records.encode([row]) == data  # the same records give the same bytes
    back = RunRecord.from_record(records.read_records(tmp_path)[0], tmp_path)
    assert back.config["hyperparams"]["max_grad_norm"] == math.inf and math.isnan(
        back.health["max_value_ratio"]
    )
    assert back.curve == record.curve and back.health["jumps"] == 2 and back.model_file == "model.zip"
    assert "Infinity" in gzip.decompress(data).decode() and "NaN" in gzip.decompress(data).decode()
    # Read back and written again: the same bytes.
    assert records.encode([records.to_record(back, tmp_path, back.recorded_model, -25.0)]) == data
    (tmp_path / records.RECORDS_FILE).write_bytes(records.encode([{**row, "record_version": 0}]))
    with pytest.raises(records.RecordError, match="version 0"):
        records.read_records(tmp_path)


def test_raw_run_files_can_leave_and_the_tables_stay(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Aggregate from the run folders, move their raw files away, aggregate again from the records:
    the same tables, and a report that differs only in its date and the models it counts."""
    from sb3_penguin.experiments.reproduce import aggregation

    monkeypatch.setattr(aggregation, "random_action_return", lambda env_id, kwargs: -25.0)
    out = tmp_path / "grid"
    for seed, final in ((0, -20.0), (1, -22.0)):
        _spread_run(out, seed, final)
    aggregate(out, "test", "python -m test", diagnostics=True)
    before = {name: (out / name).read_bytes() for name in TABLES}
    rows = records.read_records(out)
    assert [(r["seed"], r["returns"]["final"], r["random_action_return"]) for r in rows] == [
        (0, -20.0, -25.0),
        (1, -22.0, -25.0),
    ]
    assert rows[0]["trained_model"] == {"file": MODEL_RECORD, "sha256": "0" * 64, "bytes": 10}
    assert rows[0]["health"]["updates"] == 4 and rows[0]["diagnostics"]["equivariance"]["error"] == 0.1
    shutil.move(out / "runs", tmp_path / "raw")
    shutil.rmtree(out / "cache")
    monkeypatch.setattr(aggregation, "random_action_return", lambda *a: pytest.fail("an env was stepped"))
    aggregate(out, "test", "python -m test", diagnostics=True)
    for name in TABLES:
        if name not in ("results.md", "provenance.json"):
            assert (out / name).read_bytes() == before[name], name
    from_runs = before["results.md"].decode().splitlines()
    from_records = (out / "results.md").read_text().splitlines()
    # Only the date (when the minute changed) and the line on the run folders differ.
    changed = [
        (a, b) for a, b in zip(from_runs, from_records) if a != b and not a.startswith("Report written by")
    ]
    assert len(from_runs) == len(from_records) and len(changed) == 1, changed
    assert changed[0][0].startswith(
        "- Model files: 0 of the 2 run folders here keep `model.zip`; 2 runs' models"
    )
    assert changed[0][1].startswith("- Run folders: 0 of 2 runs have theirs")


def test_a_recorded_run_is_finished_and_checked_from_its_record(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from sb3_penguin.experiments.reproduce import aggregation

    monkeypatch.setattr(aggregation, "random_action_return", lambda env_id, kwargs: -25.0)
    run = _spread_run(tmp_path, 0, -20.0)
    aggregate(tmp_path, "test", diagnostics=True)
    shutil.rmtree(tmp_path / "runs")
    assert run_is_finished(run, tmp_path) and not run_is_finished(Run("Spread-v0", "gnn", 1, 400), tmp_path)
    assert check_plan([run], tmp_path) == []
    # Not retrained: the grid skips it, with its folder gone.
    assert [r.status for r in run_grid([run], tmp_path, workers=1)] == ["skipped"]
    assert not (tmp_path / "runs").exists()
    # Another budget, or other hyperparameters, are refused as for a run folder.
    problems = check_plan([Run("Spread-v0", "gnn", 0, 800)], tmp_path)
    assert len(problems) == 1 and "records.jsonl.gz" in problems[0] and "steps: 400 != 800" in problems[0]
    rows = records.read_records(tmp_path)
    rows[0]["config"]["hyperparams"]["learning_rate"] = 1.0
    records.write_records(tmp_path, rows)
    problems = check_plan([run], tmp_path)
    assert len(problems) == 1 and "learning_rate: 1.0 there" in problems[0]


def test_the_tests_models_are_the_recorded_ones() -> None:
    module = data_script("committed_models")
    for folder, condition, model, seed in module.MODELS:
        path = committed_model(f"{folder}/{condition}/{model}/{seed}")
        assert path == module.model_path(folder, condition, model, seed) and path.is_file(), path
        recorded = module.recorded_sha256(folder, condition, model, seed)
        if recorded is not None:  # the folder has records: its record states the model's hash
            assert hashlib.sha256(path.read_bytes()).hexdigest() == recorded, path


def test_every_reproduction_folder_without_raw_runs_has_records() -> None:
    for report in sorted((ROOT / "results").glob("**/results.md")):
        folder = report.parent
        if not report.read_text().startswith("# Reproduction results"):
            continue
        if not any((folder / "runs").glob("*/*/*/monitor.csv")):
            assert (folder / records.RECORDS_FILE).is_file(), f"{folder}: no raw runs and no records"


@pytest.mark.parametrize("folder", RECORDED, ids=[str(f.relative_to(ROOT)) for f in RECORDED])
def test_every_committed_report_rebuilds_from_its_committed_tables(folder: Path, tmp_path: Path) -> None:
    """results.md and every table of a folder with records are a function of its committed files:
    rebuilt from a copy of them, they come out byte for byte as committed."""
    copy = _committed_copy(folder, tmp_path / folder.name)
    rebuild_report(copy, figures=False)
    for name in TABLES:
        if (folder / name).is_file():
            assert (copy / name).read_bytes() == (folder / name).read_bytes(), f"{folder.name}/{name}"


def test_a_changed_return_changes_the_rebuilt_report(tmp_path: Path) -> None:
    """The negative control of the rebuild: one return changed in the records, another report."""
    # Without recorded folders the rebuild test above would have no cases and check nothing.
    assert RECORDED, "no committed results folder has records.jsonl.gz"
    folder = min(RECORDED, key=lambda f: (f / records.RECORDS_FILE).stat().st_size)
    copy = _committed_copy(folder, tmp_path / folder.name)
    rows = records.read_records(copy)
    changed = next(i for i, row in enumerate(rows) if np.isfinite(row["returns"]["final"]))
    rows[changed]["returns"]["final"] += 1.0
    records.write_records(copy, rows)
    rebuild_report(copy, figures=False)
    assert (copy / "results.md").read_text() != (folder / "results.md").read_text()
    assert (copy / "runs.csv").read_text() != (folder / "runs.csv").read_text()


def test_aggregate_only_on_a_folder_of_records(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The command line reads a folder that has only records: a dry run counts them as finished."""
    from sb3_penguin.experiments.reproduce import aggregation

    monkeypatch.setattr(aggregation, "random_action_return", lambda env_id, kwargs: -25.0)
    out = tmp_path / "grid"
    _spread_run(out, 0, -20.0)
    aggregate(out, "test", diagnostics=True)
    shutil.rmtree(out / "runs")
    args = ["--preset", "quick", "--envs", "Spread-v0", "--models", "gnn", "--seeds", "0", "--steps", "400"]
    assert main([*args, "--resume", str(out), "--dry-run"]) == 0
    printed = capsys.readouterr().out
    assert f"resuming {out}: 1 of 1 runs already finished" in printed and "(finished)" in printed
    assert main([*args, "--out", str(out), "--aggregate-only", "--no-diagnostics"]) == 0
    assert "1 finished runs aggregated" in capsys.readouterr().out
    assert discover_runs(out)[0].diagnostics["equivariance"]["error"] == 0.1


def _aggregated_spread_grid(out: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Two finished Spread-v0 runs under ``out``, aggregated (random-action return -25, no env)."""
    from sb3_penguin.experiments.reproduce import aggregation

    monkeypatch.setattr(aggregation, "random_action_return", lambda env_id, kwargs: -25.0)
    for seed, final in ((0, -20.0), (1, -22.0)):
        _spread_run(out, seed, final)
    aggregate(out, "test", "python -m test", diagnostics=True)


def test_compact_moves_the_run_folders_and_the_folder_rebuilds_as_it_is(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "grid"
    _aggregated_spread_grid(out, monkeypatch)
    before = {name: (out / name).read_bytes() for name in TABLES}
    moved = compact(out, tmp_path / "raw")
    # Not below the working directory: the run folders go under the folder's name.
    assert moved == [tmp_path / "raw/grid/runs/Spread-v0/gnn/0", tmp_path / "raw/grid/runs/Spread-v0/gnn/1"]
    assert all((path / "monitor.csv").is_file() and (path / "config.yml").is_file() for path in moved)
    assert not (out / "runs").exists()
    for name in TABLES:
        if name not in ("results.md", "provenance.json"):
            assert (out / name).read_bytes() == before[name], name
    report = (out / "results.md").read_text()
    assert report.splitlines()[2] == before["results.md"].decode().splitlines()[2]  # the same header
    assert "- Run folders: 0 of 2 runs have theirs" in report and "- Model files:" not in report
    assert "- Model files: 0 of the 2 run folders here keep `model.zip`; 2 runs' models" in (
        before["results.md"].decode()
    )
    # What is left is a function of itself: rebuilt from a copy, the same bytes.
    copy = compact_copy(out, tmp_path / "copy")
    rebuild_report(copy, figures=False)
    for name in TABLES:
        assert (copy / name).read_bytes() == (out / name).read_bytes(), name
    assert compact(out, tmp_path / "raw") == []  # nothing left to move


def test_compact_moves_nothing_without_records_that_rebuild_the_tables(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "grid"
    _spread_run(out, 0, -20.0)
    with pytest.raises(CompactError, match="no records.jsonl.gz: aggregate it first"):
        compact(out, tmp_path / "raw")
    shutil.rmtree(out)
    _aggregated_spread_grid(out, monkeypatch)
    # A run folder that the records do not hold.
    _spread_run(out, 2, -21.0)
    with pytest.raises(CompactError, match="1 run folders of .* are not in its records.jsonl.gz"):
        compact(out, tmp_path / "raw")
    shutil.rmtree(out / "runs/Spread-v0/gnn/2")
    # A table that the records do not give (say, edited by hand).
    runs_csv = (out / "runs.csv").read_bytes()
    (out / "runs.csv").write_bytes(runs_csv.replace(b"-20.0", b"-19.0"))
    with pytest.raises(CompactError, match="runs.csv differ from the folder's"):
        compact(out, tmp_path / "raw")
    (out / "runs.csv").write_bytes(runs_csv)
    # A grid training into the folder.
    with grid_lock(out), pytest.raises(CompactError, match="another grid is writing to"):
        compact(out, tmp_path / "raw")
    # A run folder already where it would go.
    (tmp_path / "raw/grid/runs/Spread-v0/gnn/1").mkdir(parents=True)
    with pytest.raises(CompactError, match="exists already"):
        compact(out, tmp_path / "raw")
    assert (
        len(list((out / "runs").glob("*/*/*"))) == 2
        and not (tmp_path / "raw/grid/runs/Spread-v0/gnn/0").exists()
    )


def test_the_command_line_compacts_after_aggregating(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "results" / "grid"
    _aggregated_spread_grid(out, monkeypatch)
    monkeypatch.chdir(tmp_path)
    args = ["--preset", "quick", "--envs", "Spread-v0", "--models", "gnn", "--seeds", "0,1", "--steps", "400"]
    assert main([*args, "--out", "results/grid", "--aggregate-only", "--compact", "--no-diagnostics"]) == 2
    assert "--compact needs the aggregation with diagnostics" in capsys.readouterr().err
    assert (out / "runs").is_dir()
    assert raw_folder(Path("results/kernel-check/native")) == Path("logs/raw/kernel-check/native")
    assert raw_folder(Path("results")) == Path("logs/raw/results")
    assert main([*args, "--out", "results/grid", "--aggregate-only", "--compact"]) == 0
    assert "compacted results/grid: 2 run folders moved to logs/raw/grid" in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "logs/raw/grid/runs/Spread-v0/gnn").iterdir()) == [
        "0",
        "1",
    ]
    report = (out / "results.md").read_text()
    assert "--aggregate-only --compact` on" in report.splitlines()[2]
    # A later aggregation reads the records: the same tables.
    before = (out / "runs.csv").read_bytes()
    assert main([*args, "--out", "results/grid", "--aggregate-only"]) == 0
    assert (out / "runs.csv").read_bytes() == before


def _grid_of_finals(out: Path, finals: tuple[float, ...], monkeypatch: pytest.MonkeyPatch) -> Results:
    from sb3_penguin.experiments.reproduce import aggregation

    monkeypatch.setattr(aggregation, "random_action_return", lambda env_id, kwargs: -25.0)
    for seed, final in enumerate(finals):
        _spread_run(out, seed, final)
    return collect(out)


def test_the_comparison_counts_each_grids_collapsed_runs_and_sets_the_verdicts_side_by_side(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Random actions -25; the old cell's median is -23, so -40 collapsed (below -24) and -24 did not.
    old = _grid_of_finals(tmp_path / "old", (-20.0, -22.0, -24.0, -40.0), monkeypatch)
    new = _grid_of_finals(tmp_path / "new", (-20.0, -21.0, -22.0, -23.0), monkeypatch)
    text = "\n".join(comparison_section(new, old, "results/old"))
    assert "| Spread-v0 | GNN | -26.50 ± 4.57 -> -21.50 ± 0.65 |" in text
    assert "| 1/4 -> 0/4 | 0/4 -> 0/4 |" in text
    assert (
        "1 collapsed and 0 diverged value networks of 4 runs in results/old, against 0 and 0 of 4 runs here"
        in text
    )
    assert "400 agent-steps per MPE run, 4 seeds per cell" in text
    claims = [line for line in text.splitlines() if line.startswith("| C") or line.startswith("| A")]
    assert [line.split(":")[0] for line in claims] == [f"| C{i}" for i in range(1, 11)] + ["| A1", "| A2"]
    # Negative control: a grid against itself has the same counts on both sides.
    assert "| 1/4 -> 1/4 | 0/4 -> 0/4 |" in "\n".join(comparison_section(old, old, "results/old"))


def test_alphas_shares_are_read_where_logged_and_summarised_first_and_final(tmp_path: Path) -> None:
    header = "time/total_timesteps,symmetry_score/mean,symmetry_score/min,symmetry_score/max"
    shares = ",".join(f"symmetry_score/{k}" for k in ALPHA_SHARES)
    rows = [f"{100 * i},0.5,0.2,0.8,{0.1 * i},{0.05 * i}" for i in range(1, 11)]
    (tmp_path / "progress.csv").write_text("\n".join([f"{header},{shares}", *rows]) + "\n")
    alpha = read_alpha(tmp_path / "progress.csv")
    record = RunRecord(tmp_path, "Tag-v0", "penguin", "Tag-v0", "penguin", 0, {}, {}, alpha=alpha)
    summary = record.alpha_summary()
    assert summary[f"alpha_first_{ALPHA_SHARES[0]}"] == pytest.approx(0.1)
    assert summary[f"alpha_final_{ALPHA_SHARES[1]}"] == pytest.approx(0.5)  # the last 10%: the last row
    # Negative control: a run that logged no shares has none, and its summary keeps the three statistics.
    (tmp_path / "progress.csv").write_text("\n".join([header, *(r.rsplit(",", 2)[0] for r in rows)]) + "\n")
    old = RunRecord(
        tmp_path,
        "Tag-v0",
        "penguin",
        "Tag-v0",
        "penguin",
        0,
        {},
        {},
        alpha=read_alpha(tmp_path / "progress.csv"),
    )
    assert set(old.alpha_summary()) == {
        f"alpha_{w}_{k}" for w in ("first", "final") for k in ("mean", "min", "max")
    }


def test_a_presets_report_sets_it_against_its_baseline_and_says_what_it_leaves_out(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sb3_penguin.experiments.reproduce import aggregation

    monkeypatch.setattr(aggregation, "random_action_return", lambda env_id, kwargs: -25.0)
    for seed, final in enumerate((-20.0, -22.0, -24.0, -40.0)):
        _spread_run(tmp_path / "old", seed, final)
    aggregate(tmp_path / "old", "test", diagnostics=True)
    for seed, final in enumerate((-20.0, -21.0, -22.0, -23.0)):
        _spread_run(tmp_path / "new", seed, final)
    large = replace(PRESETS["large"], compare_with=str(tmp_path / "old"))
    monkeypatch.setitem(PRESETS, "large", large)
    aggregate(tmp_path / "new", "large", diagnostics=True)
    report = (tmp_path / "new" / "results.md").read_text()
    assert f"## Against {tmp_path / 'old'}" in report and "| 1/4 -> 0/4 | 0/4 -> 0/4 |" in report
    assert "## Conditions not trained here" in report and "- **Racetrack-v0**: a PPO update" in report
    assert report.index("![") < report.index("- Git commits of the runs")  # the figure comes first
    # Negative control: without a baseline or a left-out condition, neither section.
    monkeypatch.setitem(PRESETS, "large", replace(large, compare_with="", left_out={}))
    aggregate(tmp_path / "new", "large", diagnostics=True)
    report = (tmp_path / "new" / "results.md").read_text()
    assert "## Against" not in report and "## Conditions not trained here" not in report
