"""The stability screen (:mod:`sb3_penguin.experiments.stability`): its plan, its compact run
summaries and its report."""

from __future__ import annotations

import dataclasses
import json

import pytest
from conftest import ROOT

from sb3_penguin.experiments import stability
from sb3_penguin.experiments.reproduce.runner import run_grid

MEDIUM_RUNS = ROOT / "results" / "medium" / "runs.csv"


def test_every_screen_run_trains_under_every_setting_run_by_run() -> None:
    runs = stability.screen_runs()
    assert len(runs) == len(stability.SCREEN) * len(stability.SETTINGS) + 4
    assert len({(run.condition, run.model, run.seed) for run in runs}) == len(runs)
    group = stability.SETTING_GROUPS[0]
    first = runs[: len(group)]
    assert {run.env_id for run in first} == {stability.SCREEN[0].env_id}
    assert [stability.split_label(run.model)[1] for run in first] == list(group)
    # The first group on every screened run comes before the second group on any.
    settings = [
        stability.split_label(run.model)[1] for run in runs[: len(stability.SCREEN) * len(stability.SETTINGS)]
    ]
    assert max(i for i, name in enumerate(settings) if name in group) < min(
        i for i, name in enumerate(settings) if name in stability.SETTING_GROUPS[1]
    )
    assert sorted(name for g in stability.SETTING_GROUPS for name in g) == sorted(stability.SETTINGS)
    assert all(run.steps == stability.SCREEN_STEPS for run in runs)
    rllib = [run for run in runs if stability.split_label(run.model)[1] == "rllib"]
    assert rllib and all(run.algo == "rllib_ppo" and run.spec()["algo"] == "rllib_ppo" for run in rllib)


def test_an_unknown_setting_is_named() -> None:
    with pytest.raises(ValueError, match="unknown settings \\['squish'\\]; valid settings are"):
        stability.screen_runs(["squish"])


def medium_random_returns() -> dict[str, float]:
    """The random-action return of every condition, as the committed medium report gives it."""
    randoms = {}
    for line in (ROOT / "results" / "medium" / "results.md").read_text().splitlines():
        cells = [cell.strip() for cell in line.split("|")]
        if len(cells) > 4 and cells[2] == "random actions":
            randoms[cells[1]] = float(cells[4])
    return randoms


def test_the_screened_runs_are_what_their_roles_say_in_the_medium_grid() -> None:
    medians = stability.medium_reference(MEDIUM_RUNS)
    finals = stability._committed_finals(MEDIUM_RUNS)
    randoms = medium_random_returns()
    roles = {"collapsed": 0, "control": 0, "value runaway": 0}
    for screen in stability.SCREEN:
        roles[screen.role] += 1
        cell = (screen.env_id, screen.policy)
        fell = stability.collapsed(finals[(*cell, screen.seed)], medians[cell], randoms[screen.env_id])
        assert fell == (screen.role == "collapsed"), screen
    assert roles == {"collapsed": 15, "control": 6, "value runaway": 1}


def test_the_collapse_rule() -> None:
    assert stability.collapsed(-50.0, median=-15.0, random=-25.0)
    assert not stability.collapsed(-19.0, median=-15.0, random=-25.0)
    assert stability.collapsed(10.0, median=70.0, random=0.0)


def test_a_screen_run_is_summarised_once_and_reported(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "screen"
    screened = stability.SCREEN[1]  # TagSafety-v0 PEnGUiN: alpha's heatmap too
    runs = [
        dataclasses.replace(run, steps=1992)
        for run in stability.screen_runs(["medium", "combined"], runs=[screened])
    ]
    assert stability.pending(out, runs) == runs
    run_grid(runs, stability.raw_folder(out), workers=1, threads=1)
    written = stability.summarise(out, runs)
    assert written == [stability.summary_path(out, run) for run in runs]
    assert stability.pending(out, runs) == []
    assert stability.summarise(out, runs) == []  # a summarised run is finished
    summary = json.loads(written[1].read_text())
    assert summary["setting"] == "combined" and summary["cell"]["policy_kwargs"] == {
        "bounded": False,
        "action_bound": 3.0,
        "value_position_bound": 3.0,
    }
    assert len(summary["growth"]) == len(stability.GROWTH_SCALES)
    assert all(row["action_norm"] <= 3.0 * (1 + 1e-6) for row in summary["growth"])
    assert summary["updates"]["train/value_loss"] and summary["diagnostics"]["heatmap"]
    updates = summary["updates"]
    assert len(updates["value_loss_ratio"]) == len(updates["train/value_loss"])
    assert max(updates["value_loss_ratio"]) == pytest.approx(summary["health"]["max_value_ratio"], rel=1e-4)
    assert summary["cpu"]
    # Only summaries are needed from here on: the raw runs may go.
    for path in stability.raw_folder(out).rglob("*.csv"):
        path.unlink()
    text = stability.report(out, MEDIUM_RUNS, "test")
    assert "2 of 158 runs finished" in text
    assert "| medium | 1 |" in text and "| combined | 1 |" in text and "| rllib | 0 |" in text
    assert f"| {screened.env_id} {screened.policy} {screened.seed} | value runaway |" in text


def test_the_confirmation_stage_trains_whole_cells_under_one_setting() -> None:
    runs = stability.confirmation_runs("combined")
    assert len(runs) == 80
    cells = {(run.env_id, run.policy) for run in runs}
    assert cells == set(stability.CONFIRMATION_CELLS) and len(cells) == 16
    assert {run.seed for run in runs} == set(range(5))
    assert all(
        run.policy_kwargs == {"bounded": False, "action_bound": 3.0, "value_position_bound": 3.0}
        for run in runs
    )
    with pytest.raises(ValueError, match="unknown setting 'squish'"):
        stability.confirmation_runs("squish")


def fake_summary(
    out, setting: str, env_id: str, policy: str, seed: int, final: float, kl: float, ratio: float
):
    path = out / "runs" / setting / env_id / policy / f"{seed}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    health = {"max_value_ratio": ratio, "final_value_ratio": ratio}
    summary = {"setting": setting, "condition": env_id, "policy": policy, "seed": seed, "final_return": final}
    summary.update(cpu="test CPU", health=health, updates={"train/approx_kl": [0.01, kl]})
    path.write_text(json.dumps(summary))


def test_the_confirmation_report_counts_failures_and_compares_with_the_healthy_medium_seeds(tmp_path) -> None:
    randoms = medium_random_returns()
    (tmp_path / "random_returns.json").write_text(json.dumps(randoms))
    # Spread-v0 PEnGUiN's healthy medium seeds end near -16.8; E2GN2's near -10.1.
    for seed, final in enumerate([-15.0, -16.0, -17.0]):
        fake_summary(tmp_path, "combined", "Spread-v0", "penguin", seed, final, 0.02, 1.0)
    fake_summary(
        tmp_path, "combined", "Spread-v0", "e2gn2", 0, -40.0, 3.0, 500.0
    )  # collapsed, flagged, a jump
    fake_summary(tmp_path, "combined", "Spread-v0", "e2gn2", 1, -39.0, 0.02, 1.0)
    text = stability.confirmation_report(tmp_path, "combined", MEDIUM_RUNS, "test")
    lines = {line.split(" |")[0]: line for line in text.splitlines() if line.startswith("| Spread-v0 ")}
    assert lines["| Spread-v0 penguin"].startswith("| Spread-v0 penguin | 3 | 0 | 0 | 0 |")
    assert lines["| Spread-v0 penguin"].endswith("| yes |")
    assert lines["| Spread-v0 e2gn2"].startswith("| Spread-v0 e2gn2 | 2 | 2 | 1 | 1 | 3 |")
    assert lines["| Spread-v0 e2gn2"].endswith("| **no** |")
    assert (
        "In all: 5 runs; collapsed: 2; flagged value networks: 1; with an update of approx_kl > 1: 1." in text
    )
    # The CLI writes it beside the screen's report, not over it.
    (tmp_path / "results.md").write_text("the screen's report")
    args = ["report", "--out", str(tmp_path), "--stage", "confirmation", "--settings", "combined"]
    assert stability.main([*args, "--medium-runs", str(MEDIUM_RUNS)]) == 0
    assert (tmp_path / "results.md").read_text() == "the screen's report"
    assert "In all: 5 runs" in (tmp_path / "confirmation-combined.md").read_text()


def test_the_confirmation_report_shows_how_each_collapsed_run_failed(tmp_path) -> None:
    (tmp_path / "random_returns.json").write_text(json.dumps(medium_random_returns()))
    curve = [[100, -30.0], [200, -14.0], [300, -45.0]]
    for seed, final in ((0, -45.0), (1, -15.0)):  # seed 0 collapsed, seed 1 healthy
        fake_summary(tmp_path, "combined", "Spread-v0", "penguin", seed, final, 0.02, 1.0)
        path = tmp_path / "runs" / "combined" / "Spread-v0" / "penguin" / f"{seed}.json"
        summary = json.loads(path.read_text())
        summary["curve"] = curve
        summary["updates"]["train/value_loss"] = [50.0, 5.0, 400.0]
        path.write_text(json.dumps(summary))
    text = stability.confirmation_report(tmp_path, "combined", MEDIUM_RUNS, "test")
    assert "## The collapsed runs" in text
    rows = [line for line in text.splitlines() if line.startswith("| Spread-v0 penguin ") and " at " in line]
    assert len(rows) == 1 and rows[0].startswith("| Spread-v0 penguin 0 |")
    assert "| -14.0 at 200 | -45.0 | 0.02 | 5 -> 400 |" in rows[0]


def test_each_report_counts_its_own_runs(tmp_path) -> None:
    # Spread-v0 PEnGUiN seed 4 is screened and confirmed; seed 0 is confirmed only; TagDecoy-v0
    # E2GN2 seed 1 is screened only.
    for env_id, policy, seed in [
        ("Spread-v0", "penguin", 4),
        ("Spread-v0", "penguin", 0),
        ("TagDecoy-v0", "e2gn2", 1),
    ]:
        fake_summary(tmp_path, "all-bounds", env_id, policy, seed, -15.0, 0.02, 1.0)
    runs = {
        "screen": stability.screen_runs(),
        "confirmation": stability.confirmation_runs("all-bounds"),
    }
    found = {
        name: sorted((s["condition"], s["seed"]) for s in stability.planned_summaries(tmp_path, plan))
        for name, plan in runs.items()
    }
    assert found == {
        "screen": [("Spread-v0", 4), ("TagDecoy-v0", 1)],
        "confirmation": [("Spread-v0", 0), ("Spread-v0", 4)],
    }
