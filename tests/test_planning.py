"""Measured planning speeds: the measurement through the grid runner, the estimate they give, and
the large preset sized with them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from sb3_penguin.experiments.reproduce import cli
from sb3_penguin.experiments.reproduce.planning import measure, measured_runs, representatives, run_speed
from sb3_penguin.experiments.reproduce.presets import (
    LARGE_CAP_HOURS,
    LARGE_MPE_STEPS,
    LARGE_SEEDS,
    LARGE_WORKERS,
    PRESETS,
    SPEEDS_DIR,
    PlanningSpeeds,
    Preset,
    Run,
    estimate_minutes,
    large_preset,
)


def _speeds(tmp_path: Path, **changes: object) -> PlanningSpeeds:
    record = {
        "speeds": {"penguin": {"Spread-v0": 800.0, "SpreadDecoy-v0": 500.0}, "gnn": {"Spread-v0": 2000.0}},
        "planned_as": {
            "Spread-v0": "Spread-v0",
            "SpreadBias-v0": "Spread-v0",
            "SpreadDecoy-v0": "SpreadDecoy-v0",
        },
        "workers": 2,
        "overhead_s": 10.0,
        "cpu": "test CPU",
        **changes,
    }
    path = tmp_path / "speeds.json"
    path.write_text(json.dumps(record))
    return PlanningSpeeds.load(path)


def test_measured_speeds_plan_each_run_at_its_representative_condition(tmp_path: Path) -> None:
    speeds = _speeds(tmp_path)
    runs = [
        Run("SpreadBias-v0", "penguin", 0, 80_000),  # planned at Spread-v0's 800/s
        Run("SpreadDecoy-v0", "penguin", 0, 50_000),  # its own 500/s
        Run("Spread-v0", "gnn", 0, 200_000),
    ]
    expected = (100 + 100 + 100 + 3 * 10.0) / 2 / 60
    assert estimate_minutes(runs, 2, speeds) == pytest.approx(expected)
    # Negative control: the bench's speeds give another estimate for the same runs.
    assert estimate_minutes(runs, 2) != pytest.approx(expected)


@pytest.mark.parametrize(
    ("run", "missing"),
    [(Run("Tag-v0", "penguin", 0, 1000), "Tag-v0"), (Run("SpreadDecoy-v0", "gnn", 0, 1000), "gnn")],
)
def test_a_run_without_a_measured_speed_is_an_error_that_names_it(
    tmp_path: Path, run: Run, missing: str
) -> None:
    with pytest.raises(KeyError, match=missing):
        _speeds(tmp_path).seconds(run)


def test_a_missing_speeds_file_names_the_command_that_measures_it(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="reproduce.planning --preset large"):
        PlanningSpeeds.load(tmp_path / "large.json")


def test_representatives_follow_the_scenario_and_the_graph_size() -> None:
    runs = [Run(env_id, "gnn", 0, 1000) for env_id in PRESETS["large"].envs]
    assert representatives(runs) == {
        "Spread-v0": "Spread-v0",
        "SpreadBias-v0": "Spread-v0",
        "SpreadSafety-v0": "Spread-v0",
        "SpreadDecoy-v0": "SpreadDecoy-v0",  # 9 nodes
        "Tag-v0": "Tag-v0",
        "TagBias-v0": "Tag-v0",
        "TagSafety-v0": "Tag-v0",
        "TagDecoy-v0": "TagDecoy-v0",  # 7 nodes
    }


def test_the_large_preset_is_measured_on_every_model_and_representative_it_trains() -> None:
    measured, planned_as = measured_runs(PRESETS["large"], workers=2, updates=4)
    cells = {(run.model, condition) for run, condition in measured}
    assert len(measured) == 2 * len(cells)
    # The hand-designed alpha trains on TagSafety-v0 alone, and is measured there for Tag-v0.
    hand = [(run.condition, condition) for run, condition in measured if run.model == "penguin_hand"]
    assert hand == [("TagSafety-v0", "Tag-v0")] * 2
    assert {c for m, c in cells if m == "egnn"} == {"Spread-v0", "Tag-v0"}
    # Every one-CPU run of the preset has a measured cell.
    for run in PRESETS["large"].runs():
        if run.cpus == 1:
            assert (run.model, planned_as[run.condition]) in cells, run
    # The two seeds of a cell are next to each other, so that they train together.
    assert all(measured[i][0].model == measured[i + 1][0].model for i in range(0, len(measured), 2))


def test_run_speed_leaves_out_the_first_rollout(tmp_path: Path) -> None:
    rows = ["time/total_timesteps,time/time_elapsed", "1000,30", "2000,31", "3000,33"]
    (tmp_path / "progress.csv").write_text("\n".join(rows) + "\n")
    assert run_speed(tmp_path) == pytest.approx(2000 / 3)
    (tmp_path / "progress.csv").write_text("\n".join(rows[:2]) + "\n")
    with pytest.raises(ValueError, match="fewer than two"):
        run_speed(tmp_path)


def test_measure_trains_through_the_grid_runner_and_records_the_machine(tmp_path: Path) -> None:
    preset = Preset(
        name="planning-test", description="", envs=("Spread-v0",), models=("gnn",), seeds=(0,), steps=1
    )
    # 5 updates: SB3 logs the elapsed time in whole seconds, so 4 timed updates span at least one.
    record = measure(preset, workers=2, updates=5, folder=tmp_path)
    assert set(record["speeds"]) == {"gnn"} and record["speeds"]["gnn"]["Spread-v0"] > 0
    assert record["workers"] == 2 and record["planned_as"] == {"Spread-v0": "Spread-v0"}
    assert len(record["runs"]) == 2 and all(row["agent_steps"] == 5 * 1992 for row in record["runs"])
    run_dir = tmp_path / "runs" / "Spread-v0" / "gnn" / "1"
    cell = yaml.safe_load((run_dir / "cell.yml").read_text())
    config = yaml.safe_load((run_dir / "config.yml").read_text())
    assert cell["workers"] == 2 and config["cpu"] and record["cpu"].startswith(config["cpu"])


def test_the_large_preset_fits_its_cap_at_its_measured_speeds(capsys: pytest.CaptureFixture[str]) -> None:
    """Fails when the budget, the seeds or the committed speeds make the large grid overrun its cap,
    and when it has fewer than 8 seeds although 8 would fit."""
    preset = PRESETS["large"]
    speeds = preset.planning_speeds()
    assert speeds is not None and speeds.workers == LARGE_WORKERS
    hours = estimate_minutes(preset.runs(), LARGE_WORKERS, speeds) / 60
    assert hours <= LARGE_CAP_HOURS, f"large preset: {hours:.2f} h > {LARGE_CAP_HOURS} h"
    assert 6 <= LARGE_SEEDS <= 8 and LARGE_MPE_STEPS >= 500_000
    if LARGE_SEEDS < 8:
        more = large_preset(LARGE_SEEDS + 1).runs()
        assert estimate_minutes(more, LARGE_WORKERS, speeds) / 60 > LARGE_CAP_HOURS
    assert cli.main(["--preset", "large", "--dry-run", "--workers", str(LARGE_WORKERS)]) == 0
    out = capsys.readouterr().out
    assert f"cap: {LARGE_CAP_HOURS:g} h on {LARGE_WORKERS} workers: fits" in out
    assert f"measured with {speeds.workers} runs at a time on {speeds.cpu}" in out
    assert (
        "(sb3_penguin/experiments/reproduce/speeds/large.json)" in out
        and (SPEEDS_DIR / "large.json").is_file()
    )
