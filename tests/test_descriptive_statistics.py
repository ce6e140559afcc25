"""The mean, median and share below random actions next to every IQM: per cell against the
condition's random-action return, in the aggregates against 0 of the normalised scores, checked
against NumPy on hand-made returns (``hand_made_returns``), with a collapsed seed as the control
that the IQM does not see."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import HAND_MADE_RANDOM

from sb3_penguin.experiments.reproduce.aggregation import Results, RunRecord, summarise, write_tables
from sb3_penguin.experiments.reproduce.claims import check_claims
from sb3_penguin.experiments.reproduce.report import _aggregate_section, main_table
from sb3_penguin.experiments.reproduce.statistics import Descriptive

Returns = dict[tuple[str, str], dict[int, float]]
CONDITIONS = ("Spread-v0", "Tag-v0")


def _results(out: Path, finals: Returns, random: dict[str, float]) -> Results:
    records = [
        RunRecord(out / "runs" / c / m / str(seed), c, m, c, m, seed, {}, {}, final_return=value)
        for (c, m), values in finals.items()
        for seed, value in values.items()
    ]
    metrics = {"final_return": finals}
    return Results(out, records, metrics, {}, random, check_claims(metrics), summarise(metrics, random))


def _normalised(finals: Returns, model: str, random: dict[str, float]) -> np.ndarray:
    """``(seeds, conditions)`` normalised final returns of ``model``, computed here from scratch."""
    columns = []
    for condition in CONDITIONS:
        means = [np.mean(list(v.values())) for (c, _), v in finals.items() if c == condition]
        high = max(means)
        low = random[condition] if condition in random else min(means)
        columns.append((np.array(list(finals[(condition, model)].values())) - low) / (high - low))
    return np.stack(columns, axis=1)


@pytest.mark.parametrize(
    ("scores", "reference", "share"),
    [
        (np.array([[-18.0], [-19.0], [-60.0]]), -25.0, 1 / 3),
        (np.array([[0.5, -0.1], [1.0, 0.9], [-0.2, 0.3]]), 0.0, 2 / 6),  # every entry of a matrix
        (np.array([1.0, 2.0, 3.0]), 2.0, 1 / 3),  # equal to the reference is not below it
        (np.array([1.0, 2.0]), None, math.nan),
        (np.array([1.0, 2.0]), math.nan, math.nan),
    ],
)
def test_descriptive_is_numpys_mean_median_and_share(
    scores: np.ndarray, reference: float | None, share: float
) -> None:
    found = Descriptive.of(scores, reference)
    assert found.mean == pytest.approx(np.mean(scores)) and found.median == pytest.approx(np.median(scores))
    assert found.share_below == pytest.approx(share, nan_ok=True)


@pytest.mark.parametrize(
    ("cell", "share"),
    [
        # One seed of five below -25; against 0 it would be 1.0, over the condition's models 0.1.
        (("Spread-v0", "penguin"), 0.2),
        (("Spread-v0", "gnn"), 0.0),  # below 0 on every seed, above random on every one
        (("Tag-v0", "gnn"), 0.2),
        (("Tag-v0", "penguin"), 0.0),
    ],
)
def test_cell_scores_are_of_the_seeds_against_the_random_return(
    hand_made_returns: Returns, cell: tuple[str, str], share: float
) -> None:
    summary = summarise({"final_return": hand_made_returns}, HAND_MADE_RANDOM)
    values = np.array(list(hand_made_returns[cell].values()))
    found = summary.cell_scores["final_return"][cell]
    assert found.mean == pytest.approx(values.mean()) and found.median == pytest.approx(np.median(values))
    assert found.share_below == pytest.approx(np.mean(values < HAND_MADE_RANDOM[cell[0]])) == share


def test_a_condition_without_a_random_return_has_no_share(hand_made_returns: Returns) -> None:
    summary = summarise({"final_return": hand_made_returns}, {"Tag-v0": 2.6})
    assert math.isnan(summary.cell_scores["final_return"][("Spread-v0", "penguin")].share_below)
    assert summary.cell_scores["final_return"][("Tag-v0", "gnn")].share_below == pytest.approx(0.2)


@pytest.mark.parametrize(
    ("random", "gnn_share"),
    [
        (HAND_MADE_RANDOM, 0.1),  # 0 is random actions: the GNN's Tag-v0 seed at 2.0
        ({"Spread-v0": -25.0}, 0.2),  # Tag-v0's 0 is the worst cell's mean (3.5): its seeds at 3.0 and 2.0
    ],
)
def test_aggregate_scores_are_of_the_normalised_runs_x_conditions(
    hand_made_returns: Returns, random: dict[str, float], gnn_share: float
) -> None:
    summary = summarise({"final_return": hand_made_returns}, random)
    assert summary.suites["MPE"] == list(CONDITIONS)
    for model in ("penguin", "gnn"):
        matrix = _normalised(hand_made_returns, model, random)
        found = summary.aggregate_scores["final_return"][("MPE", model)]
        assert found.mean == pytest.approx(matrix.mean()) and found.median == pytest.approx(np.median(matrix))
        assert found.share_below == pytest.approx(np.mean(matrix < 0))
    assert summary.aggregate_scores["final_return"][("MPE", "gnn")].share_below == pytest.approx(gnn_share)
    assert summary.aggregate_scores["final_return"][("MPE", "penguin")].share_below == pytest.approx(0.1)


def test_a_collapsed_seed_moves_the_mean_and_the_share_but_hardly_the_iqm(hand_made_returns: Returns) -> None:
    healthy = {
        **hand_made_returns,
        ("Spread-v0", "penguin"): {**hand_made_returns[("Spread-v0", "penguin")], 4: -18.5},
    }
    summaries = {
        name: summarise({"final_return": finals}, HAND_MADE_RANDOM)
        for name, finals in (("collapsed", hand_made_returns), ("healthy", healthy))
    }
    cell = ("Spread-v0", "penguin")
    iqm = {name: s.cells["final_return"][cell].estimate for name, s in summaries.items()}
    scores = {name: s.cell_scores["final_return"][cell] for name, s in summaries.items()}
    assert abs(iqm["collapsed"] - iqm["healthy"]) == pytest.approx(0.5)
    assert scores["healthy"].mean - scores["collapsed"].mean == pytest.approx(41.5 / 5)
    assert (scores["healthy"].share_below, scores["collapsed"].share_below) == (0.0, 0.2)
    aggregate = {
        name: s.aggregate_scores["final_return"][("MPE", "penguin")] for name, s in summaries.items()
    }
    assert (aggregate["healthy"].share_below, aggregate["collapsed"].share_below) == (0.0, 0.1)


@pytest.mark.parametrize(
    ("random", "zero"),
    [
        (HAND_MADE_RANDOM, "0 is random actions in every condition of the aggregates"),
        ({"Spread-v0": -25.0}, "0 is random actions except in Tag-v0, whose low is the worst cell's mean"),
    ],
)
def test_report_prints_the_scores_next_to_every_iqm(
    tmp_path: Path, hand_made_returns: Returns, random: dict[str, float], zero: str
) -> None:
    results = _results(tmp_path, hand_made_returns, random)
    table = "\n".join(main_table(results))
    assert "median / below random" in table
    # PEnGUiN on Spread-v0: median -19 of its seeds, one of five below random.
    penguin = next(line for line in table.splitlines() if line.startswith("| Spread-v0 | PEnGUiN |"))
    assert "| -19.00 / 20% |" in penguin
    aggregate = "\n".join(_aggregate_section(results))
    scores = results.summary.aggregate_scores["final_return"][("MPE", "penguin")]
    interval = results.summary.aggregate["final_return"][("MPE", "penguin")]
    assert f"| {interval.text()} | {scores.text()} |" in aggregate and scores.text().endswith(" / 10%")
    assert zero in aggregate
    assert (
        f"normalised final return IQM {interval.text()}, mean {scores.mean:.2f}, median {scores.median:.2f}; "
        "10% of its runs x conditions score below 0" in aggregate
    )


def test_summary_csv_and_statistics_json_hold_the_scores_next_to_the_iqm(
    tmp_path: Path, hand_made_returns: Returns
) -> None:
    results = _results(tmp_path, hand_made_returns, {"Tag-v0": 2.6})
    write_tables(results)
    with (tmp_path / "summary.csv").open() as handle:
        rows = {(r["condition"], r["model"]): r for r in csv.DictReader(handle)}
    header = list(next(iter(rows.values())))
    assert header.index("final_return_median") == header.index("final_return_iqm_high") + 1
    values = np.array(list(hand_made_returns[("Tag-v0", "gnn")].values()))
    assert float(rows[("Tag-v0", "gnn")]["final_return_median"]) == pytest.approx(np.median(values))
    assert float(rows[("Tag-v0", "gnn")]["final_return_share_below_random"]) == pytest.approx(0.2)
    assert rows[("Spread-v0", "gnn")]["final_return_share_below_random"] == ""  # no random return
    stats = json.loads((tmp_path / "statistics.json").read_text())
    cell = next(
        r for r in stats["cells"]["final_return"] if (r["condition"], r["model"]) == ("Tag-v0", "gnn")
    )
    assert (cell["mean"], cell["median"], cell["share_below"]) == pytest.approx((values.mean(), 3.5, 0.2))
    row = next(r for r in stats["aggregate"]["final_return"] if r["model"] == "penguin")
    assert (
        row["share_below"] == results.summary.aggregate_scores["final_return"][("MPE", "penguin")].share_below
    )
