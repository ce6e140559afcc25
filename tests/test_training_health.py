"""Training health of a run: the PPO value loss against the returns of the rollout each update trained
on, aligned as SB3 logs it, on hand-made logs, on synthetic runs with a known answer and on the
committed medium runs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import data_script

from sb3_penguin.experiments.reproduce.aggregation import (
    DIVERGED_RATIO,
    read_health,
    training_health,
    update_rollouts,
    value_loss_ratios,
    value_network_diverged,
)
from sb3_penguin.experiments.reproduce.records import read_records

ROOT = Path(__file__).resolve().parents[1]
MEDIUM = ROOT / "results" / "medium"
medium_runs = data_script("medium_runs")


def first_loss_rule(health: dict[str, float]) -> bool:
    """A value loss that grew to more than 100 times its first update's: the rule that sparse
    rewards defeat, against which the synthetic runs below are checked."""
    return health["max_value_loss"] > 100 * health["first_value_loss"]


def write_run(folder: Path, progress: list[str], episodes: list[tuple[float, int, float]]) -> Path:
    """A ``progress.csv`` of ``progress`` rows and a ``monitor.csv`` of ``(r, l, t)`` episodes."""
    folder.mkdir(parents=True, exist_ok=True)
    header = "time/total_timesteps,time/time_elapsed,train/value_loss,train/approx_kl"
    (folder / "progress.csv").write_text("\n".join([header, *progress]) + "\n")
    rows = [f"{r},{length},{t}" for r, length, t in episodes]
    (folder / "monitor.csv").write_text(
        '#{"t_start": 0.0, "env_id": "test"}\nr,l,t\n' + "\n".join(rows) + "\n"
    )
    return folder / "progress.csv"


#: Three rollouts of 100 agent-steps, two episodes of 50 each, of returns 2, 10 and 30 (mean squared
#: returns 4, 100 and 900), written out of time order (VecMonitor's rows are sorted by ``t``).
EPISODES = [
    (10.0, 50, 0.6),
    (2.0, 50, 0.1),
    (2.0, 50, 0.2),
    (30.0, 50, 0.9),
    (10.0, 50, 0.5),
    (30.0, 50, 1.0),
]
#: SB3's rows: the first rollout's (no update yet), one per later rollout with the update on the
#: rollout before, and the row dumped after the last update (no ``time/total_timesteps``).
PROGRESS = ["100,1,,", "200,2,8.0,0.004", "300,4,100.0,0.0", ",,9000.0,0.3"]


def test_each_update_is_judged_against_the_rollout_it_trained_on(tmp_path: Path) -> None:
    path = write_run(tmp_path, PROGRESS, EPISODES)
    np.testing.assert_array_equal(
        update_rollouts(np.array([100.0, 200.0, 300.0, np.nan])),
        [[np.nan, np.nan], [0.0, 100.0], [100.0, 200.0], [200.0, 300.0]],
    )
    # 8 / 4, 100 / 100, 9000 / 900: each loss against the rollout before its row (against its own
    # row's rollout they would be 8 / 100, 100 / 900 and, no episode after 300, none).
    ratios = value_loss_ratios(
        np.array([np.nan, 8.0, 100.0, 9000.0]),
        np.array([100.0, 200.0, 300.0, np.nan]),
        50.0 * np.arange(1, 7),
        np.array([2.0, 2.0, 10.0, 10.0, 30.0, 30.0]),
    )
    np.testing.assert_allclose(ratios, [2.0, 1.0, 10.0])
    assert read_health(path) == {
        "training_seconds": 4.0,
        "first_value_loss": 8.0,
        "final_value_loss": 9000.0,
        "max_value_loss": 9000.0,
        "max_value_ratio": 10.0,
        "final_value_ratio": 10.0,
        "stalled_fraction": pytest.approx(1 / 3),
        "jumps": 1,
        "max_approx_kl": 0.3,
        "updates": 3,
    }


def test_training_health_without_updates_or_files(tmp_path: Path) -> None:
    assert read_health(write_run(tmp_path, ["100,1,,"], EPISODES)) == {}
    assert read_health(tmp_path / "missing.csv") == {}
    # Without a monitor.csv there is no return to judge the value loss against.
    (tmp_path / "monitor.csv").unlink()
    (tmp_path / "progress.csv").write_text(
        "time/total_timesteps,train/value_loss,train/approx_kl\n1,,\n2,8.0,0.01\n"
    )
    health = read_health(tmp_path / "progress.csv")
    assert math.isnan(health["max_value_ratio"]) and not value_network_diverged(health)


def synthetic_health(value_losses: np.ndarray, returns: np.ndarray) -> dict[str, float]:
    """A run of one rollout of 100 agent-steps per update, four episodes of 25 each per rollout:
    ``returns[k]`` in rollout ``k`` and ``value_losses[k]`` from the update that trained on it."""
    n = len(returns)
    timesteps = 100.0 * np.arange(1, n + 2)
    timesteps[-1] = np.nan  # the row dumped after the last update
    losses = np.concatenate(([np.nan], value_losses))
    kls = np.concatenate(([np.nan], np.full(n, 0.01)))
    steps = 25.0 * np.arange(1, 4 * n + 1)
    return training_health(timesteps, losses, kls, steps, np.repeat(returns, 4))


def test_a_runaway_value_network_is_flagged_and_sparse_rewards_are_not() -> None:
    n = 50
    # Returns about -20 throughout; the value loss grows to 1e6 times their square and stays there.
    runaway = synthetic_health(400.0 * np.logspace(0, 6, n), np.full(n, -20.0))
    assert runaway["max_value_ratio"] == pytest.approx(1e6) and runaway["final_value_ratio"] == pytest.approx(
        1e6
    )
    assert value_network_diverged(runaway) and value_network_diverged(runaway, at_end=True)
    # Tag-like: returns from 0 (no catches at first) to 70, the value loss from 1e-4 to 300 with them.
    sparse = synthetic_health(np.logspace(-4, math.log10(300.0), n), np.linspace(0.0, 70.0, n))
    assert sparse["max_value_ratio"] < 1.0
    assert not value_network_diverged(sparse) and not value_network_diverged(sparse, at_end=True)
    # The first update's loss as the reference flags the sparse run as well (3e6 times), not only the runaway.
    assert first_loss_rule(runaway) and first_loss_rule(sparse)


@pytest.mark.parametrize(
    ("value_loss", "diverged"),
    [
        (0.5 * DIVERGED_RATIO, False),  # returns of 0: judged against a return scale of 1
        (DIVERGED_RATIO, False),  # exactly the threshold is not above it
        (2.0 * DIVERGED_RATIO, True),
    ],
)
def test_a_rollout_of_zero_returns_is_judged_against_a_return_scale_of_one(
    value_loss: float, diverged: bool
) -> None:
    health = synthetic_health(np.array([1e-3, value_loss]), np.zeros(2))
    assert health["final_value_ratio"] == pytest.approx(value_loss)
    assert value_network_diverged(health) is diverged


@pytest.mark.parametrize(
    ("run", "diverged", "at_end"),
    [
        # Sparse-reward runs whose value loss grew more than 100 times its first update's.
        ("Tag-v0/gnn/1", False, False),
        ("TagBias-v0/gnn/1", False, False),
        ("Tag-v0/e2gn2/4", False, False),
        ("Tag-v0/penguin/4", False, False),
        ("TagDecoy-v0/blend/0", False, False),
        # Value losses of 1e13 and 3e12 against returns of -30 to -80.
        ("TagSafety-v0/penguin/1", True, True),
        ("Spread-v0/e2gn2/3", True, True),
    ],
)
def test_committed_runs_are_judged_against_their_returns(
    run: str, diverged: bool, at_end: bool, tmp_path: Path
) -> None:
    """The logs of medium-grid runs (copies: ``tests/data/medium_runs.py``)."""
    health = read_health(medium_runs.unpack(run, tmp_path) / "progress.csv")
    assert first_loss_rule(health)
    assert value_network_diverged(health) is diverged
    assert value_network_diverged(health, at_end=True) is at_end


def test_the_copied_medium_logs_give_the_health_of_the_medium_runs(tmp_path: Path) -> None:
    """The copies give what ``results/medium`` states for the same runs: its records, or its run
    folders where they are there."""
    recorded = {
        f"{row['condition']}/{row['model']}/{row['seed']}": row["health"] for row in read_records(MEDIUM)
    }
    for run in medium_runs.RUNS:
        health = read_health(medium_runs.unpack(run, tmp_path) / "progress.csv")
        if run in recorded:
            expected = recorded[run]
        else:
            expected = read_health(MEDIUM / "runs" / run / "progress.csv")
        assert health.keys() == expected.keys() and all(
            health[key] == expected[key] or (math.isnan(health[key]) and math.isnan(expected[key]))
            for key in health
        ), run
