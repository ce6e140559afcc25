"""The output-growth measurement (:mod:`sb3_penguin.experiments.output_growth`) and its committed table."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from conftest import ROOT

from sb3_penguin.experiments import output_growth

COMMITTED = ROOT / "results" / "output-growth" / "growth.csv"


@pytest.fixture(scope="module")
def spread():
    venv, obs = output_growth.reset_observations("Spread-v0")
    yield venv, obs
    venv.close()


def committed_rows(env_id: str, model: str, network: str) -> list[dict[str, float]]:
    with COMMITTED.open() as handle:
        return [
            {key: float(row[key]) for key in ("scale", "largest_distance", "action_norm", "value")}
            for row in csv.DictReader(handle)
            if (row["env"], row["model"], row["network"]) == (env_id, model, network)
        ]


def test_the_largest_node_distance_scales_with_the_positions(spread) -> None:
    venv, obs = spread
    policy = output_growth._fresh_policy("gnn", venv, {})
    rows = output_growth.output_growth(policy, obs, (1.0, 2.0, 8.0))
    distances = np.array([row["largest_distance"] for row in rows])
    np.testing.assert_allclose(distances / distances[0], [1.0, 2.0, 8.0], rtol=1e-5)


@pytest.mark.parametrize(("model", "network"), [("e2gn2", "fresh"), ("penguin", "fresh, bounded")])
def test_the_committed_table_is_what_the_measurement_gives(spread, model, network) -> None:
    venv, obs = spread
    options = output_growth.FRESH_NETWORKS[network]
    rows = output_growth.output_growth(output_growth._fresh_policy(model, venv, options), obs)
    expected = committed_rows("Spread-v0", model, network)
    assert len(rows) == len(expected) == len(output_growth.SCALES)
    for got, want in zip(rows, expected):
        for key, value in want.items():
            assert got[key] == pytest.approx(value, rel=1e-4), (key, got, want)


def test_bounded_fresh_networks_stay_bounded_and_unbounded_ones_do_not() -> None:
    rows = [row for row in csv.DictReader(COMMITTED.open()) if row["model"] in ("penguin", "e2gn2", "blend")]
    largest = max(float(row["scale"]) for row in rows)
    for row in rows:
        if float(row["scale"]) != largest:
            continue
        if row["network"] == "fresh, bounded":
            assert float(row["action_norm"]) <= 3.0 * (1 + 1e-6)
        elif row["network"] == "fresh":
            assert float(row["action_norm"]) > 100.0


def test_the_studys_trained_models_are_the_medium_grids_seed_0_models() -> None:
    from sb3_penguin.experiments.reproduce import records

    medium = ROOT / "results" / "medium"
    recorded = {(r["condition"], r["model"], r["seed"]): r for r in records.read_records(medium)}
    models = sorted((ROOT / "results" / "output-growth" / "models").glob("*/*/0/model.zip"))
    assert len(models) == len(output_growth.ENVS) * len(output_growth.MODELS)
    for path in models:
        env_id, model = path.parts[-4], path.parts[-3]
        original = medium / "runs" / env_id / model / "0" / "model.zip"
        if original.is_file():  # the medium grid's run folder, where it is in the tree
            expected = records.sha256_of(original)
        else:  # else its record
            expected = recorded[(env_id, model, 0)]["trained_model"]["sha256"]
        assert records.sha256_of(path) == expected, path
