"""The reproduction grid end to end on a tiny grid: runner, resumability, aggregation, plots, claims, Ray;
the presets' budgets, the statistics and the claims rule on data with a known answer."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from sb3_penguin.experiments.reproduce import (
    PRESETS,
    PlanError,
    Preset,
    Run,
    Sweep,
    check_plan,
    cli,
    main,
    run_grid,
    statistics,
)
from sb3_penguin.experiments.reproduce.claims import (
    ALPHA_MIN_EFFECT,
    Stat,
    check_claims,
    holm_decisions,
    verdict_of,
)
from sb3_penguin.experiments.reproduce.presets import (
    ABLATION_MODELS,
    GRAPH_MODELS,
    HAND_ALPHA_MODEL,
    HIGHWAY_IDS,
    HIGHWAY_THROUGHPUT,
    MEDIUM_CAP_HOURS,
    MEDIUM_HIGHWAY_STEPS,
    MEDIUM_MPE_STEPS,
    MEDIUM_WORKERS,
    MPE_IDS,
    ROLLOUT_AGENT_STEPS,
    THROUGHPUT,
    cpu_hours,
    estimate_minutes,
    filtered,
    largest_budget,
    stored_spec,
)
from sb3_penguin.experiments.reproduce.records import read_records
from sb3_penguin.experiments.reproduce.runner import (
    MODEL_RECORD,
    finished_spec_mismatch,
    is_finished,
    keeps_model,
    spec_mismatch,
    startable,
)
from sb3_penguin.experiments.reproduce.statistics import BootstrapTest, Difference
from sb3_penguin.experiments.train import CONFIG_DIR

REPO = Path(__file__).resolve().parents[1]

#: 2 envs x {PEnGUiN, GNN} + the hand-designed alpha + one sweep point (bias 0 is Spread-v0): 6 runs
#: of one rollout each (249 agent-steps with copies=1).
TINY = Preset(
    name="tiny-test",
    description="test grid",
    envs=("Spread-v0", "TagSafety-v0"),
    models=("penguin", "gnn"),
    seeds=(0,),
    steps=100,
    copies=1,
    hand_alpha_envs=("TagSafety-v0",),
    sweep=Sweep("SpreadBias-v0", ("penguin",), (0.0, 0.6)),
)
#: The figures the tiny grid has data for (no decoy condition: no decoy_alpha.png).
FIGURES = (
    "learning_curves.png",
    "aggregate_iqm.png",
    "performance_profile.png",
    "probability_of_improvement.png",
    "alpha_training.png",
    "alpha_heatmap.png",
    "hand_alpha.png",
    "asymmetry_sweep.png",
)


def _fake_partial(folder: Path, **config: object) -> None:
    folder.mkdir(parents=True)
    (folder / "config.yml").write_text(yaml.safe_dump({"env_id": "x", **config}))
    (folder / "monitor.csv").write_text("half a run\n")


@pytest.fixture(scope="module")
def grid(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    out = tmp_path_factory.mktemp("tiny")
    # A run killed mid-way, written in place under runs/, and one saved by
    # Ctrl-C in the staging area (finished but interrupted): both must be moved aside, not lost.
    _fake_partial(out / "runs" / "Spread-v0" / "gnn" / "0")
    staged = out / "staging" / "TagSafety-v0" / "penguin" / "0" / "TagSafety-v0" / "penguin" / "0"
    _fake_partial(staged, finished="yesterday", interrupted=True)
    (staged / "model.zip").write_bytes(b"partial")
    results = run_grid(TINY.runs(), out, workers=2, threads=1)
    return out, results


def test_presets_budgets_and_deduplication() -> None:
    quick = PRESETS["quick"]
    runs = quick.runs()
    # 8 MPE x 4 models + hand alpha + sweep bias 0.1 and 0.6 x 2 models (0 and 0.3 are main runs).
    assert len(runs) == 2 * (32 + 1 + 4)
    assert {r.env_id for r in runs} == set(MPE_IDS)
    assert len({(r.condition, r.model, r.seed) for r in runs}) == len(runs)
    assert {r.condition for r in runs if "_bias" in r.condition} == {
        "SpreadBias-v0_bias0.1",
        "SpreadBias-v0_bias0.6",
    }
    assert all(r.steps == 99_600 for r in runs)
    assert 35 <= estimate_minutes(runs, 2) <= 45
    paper = PRESETS["paper"].runs()
    # 10 envs x (4 graph models + MLP + 2 ablations) + hand alpha + 4 sweep runs, per seed.
    assert len(paper) == 10 * (10 * 7 + 1 + 4)
    assert ABLATION_MODELS == ("blend", "rpp")
    assert PRESETS["paper"].models == (*GRAPH_MODELS, "mlp", *ABLATION_MODELS)
    for model in ABLATION_MODELS:
        assert {r.env_id for r in paper if r.model == model} == set(PRESETS["paper"].envs)
        assert not any(r.model == model for r in runs)  # the quick preset's runs stay as committed
    assert len(filtered(PRESETS["paper"], models=(*GRAPH_MODELS, "mlp")).runs()) == 10 * (10 * 5 + 1 + 4)
    assert {r.steps for r in paper if r.env_id == "Spread-v0"} == {2_000_000}  # the YAML's n_timesteps
    # The learning-check preset keeps the layout of results/learning-check, so it resumes.
    check = PRESETS["learning-check"].runs()
    assert Path("o/runs/Spread-v0/penguin/0") in [r.directory(Path("o")) for r in check]
    assert len(filtered(quick, envs=["Tag-v0"], seeds=[0]).runs()) == 4


def test_paper_preset_refuses_to_start_without_highway_hyperparameters(tmp_path: Path) -> None:
    configs = tmp_path / "configs"
    configs.mkdir()
    for path in CONFIG_DIR.glob("*.yml"):
        table = yaml.safe_load(path.read_text())
        kept = {k: v for k, v in table.items() if k not in ("Racetrack-v0", "Roundabout-v0")}
        (configs / path.name).write_text(yaml.safe_dump(kept))
    runs = filtered(PRESETS["paper"], envs=["Racetrack-v0", "Spread-v0"], seeds=[0]).runs()
    problems = check_plan(runs, tmp_path / "out", configs)
    assert problems and all(" on Spread-v0:" not in p for p in problems)
    assert any("Racetrack-v0" in p and "penguin.yml" in p for p in problems), problems
    with pytest.raises(PlanError, match="Racetrack-v0"):
        run_grid(runs, tmp_path / "out", workers=1, config_dir=configs)
    assert not (tmp_path / "out" / "runs").exists()


@pytest.mark.parametrize(
    ("recorded", "problem"),
    [
        ({"max_grad_norm": math.inf}, None),  # trained as the YAML says
        ({}, "max_grad_norm: 'not set' there, inf now"),  # trained without the YAML's setting
        ({"max_grad_norm": 0.5}, "max_grad_norm: 0.5 there, inf now"),
        ({"max_grad_norm": math.inf, "learning_rate": 1e-3}, "learning_rate: 0.001 there, 0.0003 now"),
        (
            {"max_grad_norm": math.inf, "policy_kwargs": "{'n_layers': 2, 'hidden_dim': 64}"},
            "policy_kwargs hidden_dim=32 now",
        ),
    ],
)
def test_a_finished_run_of_other_hyperparameters_is_never_resumed(tmp_path: Path, recorded, problem) -> None:
    run = Run("Spread-v0", "gnn", 0, 100)
    _fake_finished(run, tmp_path)
    entry = yaml.safe_load((CONFIG_DIR / "gnn.yml").read_text())["Spread-v0"]
    keys = ("n_steps", "batch_size", "n_epochs", "learning_rate", "gamma", "gae_lambda", "clip_range")
    policy_kwargs = "{'n_layers': 2, 'hidden_dim': 32}"  # how config.yml records the YAML's
    hyperparams = (
        {key: entry[key] for key in keys} | {"n_steps": 4, "policy_kwargs": policy_kwargs} | recorded
    )
    config_path = run.directory(tmp_path) / "config.yml"
    config = yaml.safe_load(config_path.read_text()) | {"hyperparams": hyperparams}
    config_path.write_text(yaml.safe_dump(config))
    problems = check_plan([run], tmp_path)
    if problem is None:
        assert problems == []
    else:
        assert len(problems) == 1 and problem in problems[0] and "use another --out" in problems[0], problems


@pytest.mark.expensive
def test_grid_runs_every_cell_and_moves_partial_runs_aside(grid: tuple[Path, list]) -> None:
    out, results = grid
    assert [r.status for r in results] == ["done"] * 6, [r.message for r in results]
    aside = sorted(p.relative_to(out / "incomplete").parts[:2] for p in (out / "incomplete").glob("*/*/*"))
    assert aside == [("Spread-v0", "gnn"), ("TagSafety-v0", "penguin")]
    for folder in (out / "incomplete").glob("*/*/*"):
        assert (folder / "config.yml").is_file() or list(folder.rglob("config.yml"))
    assert not (out / "staging").exists()
    for run in TINY.runs():
        folder = run.directory(out)
        assert is_finished(folder)
        config = yaml.safe_load((folder / "config.yml").read_text())
        cell = yaml.safe_load((folder / "cell.yml").read_text())
        assert config["seed"] == run.seed and config["env_id"] == run.env_id
        assert config["versions"]["git_commit"] and config["versions"]["torch"]
        assert (
            cell["condition"] == run.condition and cell["model"] == run.model and cell["torch_threads"] == 1
        )
    bias = yaml.safe_load((out / "runs/SpreadBias-v0_bias0.6/penguin/0/config.yml").read_text())
    assert bias["env_kwargs"]["obs_bias"] == [0.6, 0.0]


@pytest.mark.expensive
def test_second_invocation_skips_and_aggregates(
    grid: tuple[Path, list], monkeypatch: pytest.MonkeyPatch
) -> None:
    out, _ = grid
    stamps = {p: p.stat().st_mtime_ns for p in (out / "runs").rglob("model.zip")}
    monkeypatch.setitem(PRESETS, TINY.name, TINY)
    assert main(["--preset", TINY.name, "--out", str(out), "--workers", "2"]) == 0
    assert {p: p.stat().st_mtime_ns for p in (out / "runs").rglob("model.zip")} == stamps
    log = (out / "grid.log").read_text().splitlines()
    assert sum(" skipped " in line for line in log) == 6

    with (out / "curves.csv").open() as handle:
        curves = list(csv.DictReader(handle))
    assert {"condition", "env", "model", "seed", "step", "return"} <= set(curves[0])
    assert {(r["condition"], r["model"]) for r in curves} == {(r.condition, r.model) for r in TINY.runs()}
    with (out / "alpha.csv").open() as handle:
        alpha = list(csv.DictReader(handle))
    hand = [r for r in alpha if r["model"] == HAND_ALPHA_MODEL]
    assert hand and float(hand[0]["alpha_min"]) == 0.0 and float(hand[0]["alpha_max"]) == 1.0
    with (out / "runs.csv").open() as handle:
        runs = list(csv.DictReader(handle))
    assert len(runs) == 6 and all(float(r["equivariance_error"]) >= 0 for r in runs)
    assert all(float(r["max_value_loss"]) > 0 and int(r["updates"]) >= 1 for r in runs)
    for name in FIGURES:
        assert (out / name).stat().st_size > 5000, name
    heat = np.loadtxt(out / "alpha_heatmap.csv", delimiter=",", skiprows=1)
    assert heat.shape == (61 * 61, 4) and ((heat[:, 3] > 0) & (heat[:, 3] < 1)).all()

    report = (out / "results.md").read_text()
    for text in (
        "## Claims check",
        "**Rule.**",
        "| Spread-v0 | PEnGUiN |",
        "One seed per cell",
        "Hand-designed alpha",
        "## Aggregate statistics (rliable)",
        "## Alpha diagnostics",
        "RandomState(0)",
        "## Training health",
        "| Spread-v0 | 0/1, 0 at the end (",
        "Diverged value networks by model, over every condition: PEnGUiN 0/",
        "Runs with at least one update that moved the policy far (`train/approx_kl` > 0.1), by model: PEnGUiN ",
    ):
        assert text in report, text
    claims = json.loads((out / "claims.json").read_text())
    assert [c["key"] for c in claims] == [f"C{i}" for i in range(1, 11)] + ["A1", "A2"]
    assert all(
        c["verdict"] in ("inconclusive", "not tested (no runs)") for c in claims
    )  # one seed: no interval
    assert all(comparison["verdict"] == "n/a" for c in claims for comparison in c["comparisons"])
    stats = json.loads((out / "statistics.json").read_text())
    # Conditions whose cells all end at one return (tiny runs) have no scale and say so.
    assert set(stats["suites"]) == {"MPE"} and stats["suites"]["MPE"]
    for condition in {"Spread-v0", "TagSafety-v0"} - set(stats["suites"]["MPE"]):
        assert any(note.startswith(f"{condition}: every cell") for note in stats["notes"])
    assert {row["model"] for row in stats["aggregate"]["final_return"]} == {"penguin", "gnn"}
    provenance = json.loads((out / "provenance.json").read_text())
    assert provenance["runs"] == 6 and len(next(iter(provenance["lock_sha256"]))) == 64
    assert provenance["models_kept"] == 6
    # Rebuilt from the run folders, the statistics come out number for number the same.
    assert main(["--preset", TINY.name, "--out", str(out), "--aggregate-only"]) == 0
    assert json.loads((out / "statistics.json").read_text()) == stats


@pytest.mark.expensive
def test_hand_designed_alpha_survives_save_and_load(grid: tuple[Path, list]) -> None:
    from stable_baselines3 import PPO

    from penguin_envs.mpe.asymmetries import safety_region_score

    out, _ = grid
    model = PPO.load(out / "runs" / "TagSafety-v0" / HAND_ALPHA_MODEL / "0" / "model.zip", device="cpu")
    assert model.policy.mlp_extractor.policy_net.score_fn is safety_region_score


@pytest.mark.expensive
def test_a_finished_run_of_another_cell_is_never_overwritten(grid: tuple[Path, list]) -> None:
    out, _ = grid
    other = [Run("Spread-v0", "gnn", 0, 200, 1)]
    with pytest.raises(PlanError, match="never overwritten"):
        run_grid(other, out, workers=1)


def test_policy_equivariance_error_separates_e2gn2_from_gnn() -> None:
    from stable_baselines3 import PPO

    import penguin_envs
    from sb3_penguin.experiments.reproduce.diagnostics import collect_observations, policy_equivariance_error

    errors = {}
    for policy in ("E2GN2Policy", "GNNPolicy"):
        model = PPO(policy, penguin_envs.make_vec_env("Tag-v0", n_envs=1, seed=0), n_steps=8, seed=0)
        obs = collect_observations(model, "Tag-v0", {}, n_steps=5)
        errors[policy] = policy_equivariance_error(model, obs)["error"]
    assert errors["E2GN2Policy"] < 1e-4 < errors["GNNPolicy"], errors


def _test(estimate: float, se: float, df: float = 8.0) -> Difference:
    return statistics._from_t(estimate, se, df, 5, "welch")


@pytest.mark.parametrize(
    ("test", "min_effect", "expected"),
    [
        (_test(3.0, 1.0), 0.0, "better"),  # 95% CI [+0.69, +5.31]
        (_test(-3.0, 1.0), 0.0, "worse"),
        (_test(1.0, 1.0), 0.0, "tie"),
        (statistics._unavailable(5.0, 1, "welch"), 0.0, "n/a"),
        # alpha: an interval inside (-0.05, +0.05) shows the change negligible, however tight
        (_test(0.01, 0.002), 0.05, "tie"),
        (_test(-0.2, 0.04), 0.05, "worse"),
        # the point estimate is below the minimum effect, but the interval reaches above it
        (_test(0.048, 0.0119, df=4.0), 0.05, "better"),
        (_test(0.048, 0.0119, df=4.0), 0.1, "tie"),  # control: a threshold the interval does not reach
    ],
)
def test_verdict_comes_from_the_confidence_interval(
    test: Difference, min_effect: float, expected: str
) -> None:
    assert verdict_of(test, min_effect) == expected


def _improvement(low: float, high: float, n: int = 5) -> BootstrapTest:
    replicates = np.random.RandomState(0).uniform(low, high, 2000)
    return BootstrapTest(float(np.median(replicates)), replicates, n, "probability of improvement", null=0.5)


@pytest.mark.parametrize(
    ("test", "expected"),
    [
        (_improvement(0.7, 1.0), "better"),
        (_improvement(0.0, 0.3), "worse"),
        (_improvement(0.4, 0.8), "tie"),
        (_improvement(0.45, 1.0), "tie"),  # most replicates above 0.5, but not 97.5% of them
        (_improvement(0.7, 1.0, n=1), "n/a"),
    ],
)
def test_improvement_verdict_is_against_one_half(test: BootstrapTest, expected: str) -> None:
    assert verdict_of(test) == expected


def test_welch_matches_scipy_and_contrast_generalises_it() -> None:
    from scipy import stats as scipy_stats

    rng = np.random.default_rng(3)
    a, b = rng.normal(1.0, 1.0, 5), rng.normal(0.0, 2.0, 4)
    result = statistics.welch(a, b)
    reference = scipy_stats.ttest_ind(a, b, equal_var=False)
    interval = reference.confidence_interval(0.95)
    assert result.p == pytest.approx(reference.pvalue) and result.df == pytest.approx(reference.df)
    assert (result.low, result.high) == (pytest.approx(interval.low), pytest.approx(interval.high))
    for level in (0.99, 0.9975):  # Holm's levels: the interval of any coverage
        wider = reference.confidence_interval(level)
        assert result.interval(level) == (pytest.approx(wider.low), pytest.approx(wider.high))
    assert result.interval(0.99)[0] < result.low  # control: a higher coverage is a wider interval
    two = statistics.contrast([(a, 1.0), (b, -1.0)])
    assert (two.estimate, two.low, two.high) == (
        pytest.approx(result.estimate),
        pytest.approx(result.low),
        pytest.approx(result.high),
    )
    paired = statistics.paired(a[:4], b)
    one_sample = scipy_stats.ttest_1samp(a[:4] - b, 0.0)
    assert paired.p == pytest.approx(one_sample.pvalue) and paired.df == 3
    assert not statistics.welch([1.0], [0.0, 1.0]).available  # one seed: no interval


def test_minimum_detectable_difference_has_the_stated_power() -> None:
    from scipy import stats as scipy_stats

    assert statistics.minimum_detectable_difference(1.0, 1e6) == pytest.approx(2.8016, abs=1e-3)
    # Simulate Welch tests of 5 against 5 seeds (sd 1) at the MDD: about 80% reject at the 5% level.
    n, sd = 5, 1.0
    se, df = sd * np.sqrt(2 / n), 2 * (n - 1)
    mdd = statistics.minimum_detectable_difference(se, df)
    rng = np.random.default_rng(0)
    a = rng.normal(mdd, sd, (4000, n))
    b = rng.normal(0.0, sd, (4000, n))
    power = float(np.mean(scipy_stats.ttest_ind(a, b, axis=1, equal_var=False).pvalue < 0.05))
    assert 0.75 < power < 0.82, power  # Welch's df vary around 8: a little below 0.8
    half = float(
        np.mean(
            scipy_stats.ttest_ind(rng.normal(mdd / 2, sd, (4000, n)), b, axis=1, equal_var=False).pvalue
            < 0.05
        )
    )
    assert half < 0.4  # half the MDD is often missed


def _claims_metrics(direction: float) -> dict:
    # Every MPE cell: PEnGUiN at 10 * direction, E2GN2/EGNN at 5 * direction, GNN at 0, Blend like
    # E2GN2; tight spreads with 3 seeds, so each comparison is decided in the direction given.
    spread = {0: 0.0, 1: 0.2, 2: -0.2}
    finals = {}
    for cond in MPE_IDS:
        for model, level in (("penguin", 10.0), ("e2gn2", 5.0), ("egnn", 5.0), ("gnn", 0.0), ("blend", 5.0)):
            finals[(cond, model)] = {s: direction * level + d for s, d in spread.items()}
    alpha = {("Tag-v0", "penguin"): {0: 0.5, 1: 0.52, 2: 0.48}}
    final_alpha = {("Tag-v0", "penguin"): {s: 0.5 + direction * 0.3 + d / 10 for s, d in spread.items()}}
    return {"final_return": finals, "alpha_first_mean": alpha, "alpha_final_mean": final_alpha}


@pytest.mark.parametrize(("direction", "verdict"), [(1.0, "supports"), (-1.0, "contradicts")])
def test_claims_on_data_with_a_known_answer(direction: float, verdict: str) -> None:
    verdicts = {c.key: c.verdict for c in check_claims(_claims_metrics(direction))}
    for key in ("C1", "C3", "C4", "C5", "C7", "A1"):
        assert verdicts[key] == verdict, (key, verdicts)
    assert verdicts["C2"] == "inconclusive"  # the gaps to the GNN are the same on None and Bias/Safety
    assert verdicts["C9"] == verdicts["A2"] == "not tested (no runs)"


def test_claims_rule_ties_noise_and_needs_two_seeds() -> None:
    metrics = _claims_metrics(1.0)
    metrics["final_return"][("TagDecoy-v0", "gnn")] = {0: 20.0, 1: 20.1, 2: 19.9}  # GNN beats PEnGUiN here
    verdicts = {c.key: c.verdict for c in check_claims(metrics)}
    assert verdicts["C3"] == verdicts["C4"] == verdicts["C5"] == "contradicts"
    # Noise: two overlapping cells are a tie, so "best or tied" cannot be supported by noise alone.
    noisy = {(c, m): {0: 1.0, 1: 5.0, 2: 3.0} for c in MPE_IDS for m in ("penguin", "e2gn2", "egnn", "gnn")}
    noisy_verdicts = {c.key: c.verdict for c in check_claims({"final_return": noisy})}
    assert noisy_verdicts["C3"] == noisy_verdicts["C4"] == "inconclusive"
    one_seed = {(c, m): {0: v} for (c, m), values in metrics["final_return"].items() for v in [values[0]]}
    claims = check_claims({"final_return": one_seed})
    assert all(x.verdict == "n/a" for c in claims if c.key == "C4" for x in c.comparisons)
    assert {c.key: c.verdict for c in claims}["C4"] == "inconclusive"
    assert Stat.of([1.0, 3.0]).se == pytest.approx(1.0)


def test_gap_change_contrast_detects_degradation() -> None:
    # E2GN2 - GNN is +5 on None and -5 on Bias/Safety: C2 holds (and the other way round it fails).
    for sign, verdict in ((1.0, "supports"), (-1.0, "contradicts")):
        finals = {}
        for base in ("Spread", "Tag"):
            for suffix, gap in (("", 5.0), ("Bias", -5.0), ("Safety", -5.0)):
                cond = f"{base}{suffix}-v0"
                finals[(cond, "gnn")] = {0: 0.0, 1: 0.3, 2: -0.3}
                for model in ("e2gn2", "egnn"):
                    finals[(cond, model)] = {s: sign * gap + v for s, v in {0: 0.1, 1: -0.2, 2: 0.1}.items()}
        c2 = next(c for c in check_claims({"final_return": finals}) if c.key == "C2")
        assert c2.verdict == verdict
        assert all(x.test.method == "contrast" for x in c2.comparisons)


def _textbook_holm(p: list[float], significance: float = 0.05) -> tuple[list[float], list[bool]]:
    # Holm (1979) as the textbooks write it: step down the sorted p-values until one fails.
    m = len(p)
    order = sorted(range(m), key=lambda i: (p[i], i))
    rejected = [False] * m
    for k, i in enumerate(order, start=1):
        if p[i] > significance / (m - k + 1):
            break
        rejected[i] = True
    adjusted = [0.0] * m
    for k, i in enumerate(order, start=1):
        adjusted[i] = max(min(1.0, (m - j + 1) * p[order[j - 1]]) for j in range(1, k + 1))
    return adjusted, rejected


@pytest.mark.parametrize("seed", range(6))
def test_holm_is_the_textbook_step_down(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 30))
    p = rng.uniform(0.0, 0.1, m) ** rng.uniform(0.5, 2.0)
    if seed % 2:
        p[: m // 2] = np.round(p[: m // 2], 2)  # ties
    adjusted, steps = statistics.holm(p)
    expected, rejected = _textbook_holm(list(p))
    assert adjusted == pytest.approx(expected, rel=1e-12)
    assert list(adjusted <= 0.05) == rejected
    assert sorted(steps) == list(range(1, m + 1)) and all(np.diff(p[np.argsort(steps)]) >= 0)


@pytest.mark.parametrize(
    ("p", "adjusted"),
    [
        ([0.01, 0.04, 0.03, 0.005], [0.03, 0.06, 0.06, 0.02]),
        ([0.03], [0.03]),  # a family of one is left as it is
        ([0.5, 0.001, 0.02], [0.5, 0.003, 0.04]),
    ],
)
def test_holm_by_hand(p: list[float], adjusted: list[float]) -> None:
    assert statistics.holm(p)[0] == pytest.approx(adjusted)
    bonferroni = np.minimum(1.0, len(p) * np.asarray(p))
    if len(p) > 1:  # control: the single-step correction is not the step-down one
        assert bonferroni != pytest.approx(adjusted)


def _noise_with_one_low_p(shift: float) -> dict:
    # C3: 24 comparisons of identical cells but one, where the GNN on TagBias-v0 is shifted up.
    values = [0.0, 1.0, 2.0, 3.0, 4.0]
    finals = {(c, m): dict(enumerate(values)) for c in MPE_IDS for m in ("penguin", "e2gn2", "egnn", "gnn")}
    finals[("TagBias-v0", "gnn")] = {s: v + shift for s, v in enumerate(values)}
    return {"final_return": finals}


@pytest.mark.parametrize(
    ("shift", "p_range", "verdict"),
    [
        (2.65, (0.02, 0.04), "inconclusive"),  # nominally significant, not after Holm over 24
        (30.0, (0.0, 1e-6), "contradicts"),  # a strong true effect survives the correction
    ],
)
def test_holm_keeps_one_low_p_among_24_from_contradicting(
    shift: float, p_range: tuple[float, float], verdict: str
) -> None:
    c3 = next(c for c in check_claims(_noise_with_one_low_p(shift)) if c.key == "C3")
    shifted = next(x for x in c3.comparisons if x.label == "TagBias-v0: PEnGUiN >= GNN")
    assert shifted.test is not None and p_range[0] <= shifted.test.p <= p_range[1]
    assert verdict_of(shifted.test) == "worse"  # control: alone, at 5%, it contradicts
    assert shifted.decision is not None and shifted.decision.family == 24
    assert c3.verdict == verdict, c3.counts()
    worse = [x.label for x in c3.comparisons if x.verdict == "worse"]
    assert worse == ([] if verdict == "inconclusive" else [shifted.label])


def _alpha_change(mean: float, sd: float) -> dict:
    # C7 on 5 seeds: the paired differences are exactly ``mean`` and ``sd`` (sample sd).
    z = np.array([-1.2, -0.4, 0.1, 0.5, 1.0])
    z = (z - z.mean()) / z.std(ddof=1)
    first = {s: 0.5 + 0.01 * s for s in range(5)}
    return {
        "alpha_first_mean": {("Tag-v0", "penguin"): first},
        "alpha_final_mean": {("Tag-v0", "penguin"): {s: first[s] + mean + sd * z[s] for s in range(5)}},
    }


@pytest.mark.parametrize(
    ("mean", "sd", "interval", "verdict"),
    [
        (
            0.048,
            0.02658,
            (0.015, 0.081),
            "supports",
        ),  # C7 on medium: below 0.05, its interval reaches past it
        (0.02, 0.005, (0.0138, 0.0262), "inconclusive"),  # inside (-0.05, +0.05): shown negligible
        (-0.02, 0.005, (-0.0262, -0.0138), "inconclusive"),
    ],
)
def test_alpha_minimum_effect_applies_to_the_interval(
    mean: float, sd: float, interval: tuple[float, float], verdict: str
) -> None:
    c7 = next(c for c in check_claims(_alpha_change(mean, sd)) if c.key == "C7")
    (comparison,) = c7.comparisons
    assert comparison.test is not None and comparison.test.p < 0.05  # each is a decided change of alpha
    assert (comparison.test.low, comparison.test.high) == pytest.approx(interval, abs=5e-4)
    assert abs(comparison.test.estimate) < ALPHA_MIN_EFFECT  # the point-estimate rule ties all three
    assert c7.verdict == verdict


def test_median_checks_are_the_bootstrap_of_medians() -> None:
    rng = np.random.default_rng(1)
    groups = [rng.normal(0.0, 1.0, n) for n in (5, 4, 6, 5)]
    reps = statistics.BOOTSTRAP_REPS

    def direct(arrays: list[np.ndarray], coefficients: list[float], seed: int) -> np.ndarray:
        state = np.random.RandomState(seed)
        total = np.zeros(reps)
        for a, c in zip(arrays, coefficients):
            total += c * np.median(a[state.randint(0, a.size, size=(reps, a.size))], axis=1)
        return total

    two = statistics.median_difference(groups[0], groups[1])
    expected = direct(groups[:2], [1.0, -1.0], statistics.BOOTSTRAP_SEED)
    assert two.estimate == pytest.approx(np.median(groups[0]) - np.median(groups[1]))
    assert np.array_equal(two.replicates, expected)
    assert not np.array_equal(two.replicates, direct(groups[:2], [1.0, -1.0], 1))  # control: another seed
    four = statistics.median_contrast(list(zip(groups, (1.0, -1.0, -1.0, 1.0))))
    assert np.array_equal(four.replicates, direct(groups, [1.0, -1.0, -1.0, 1.0], statistics.BOOTSTRAP_SEED))
    assert not np.array_equal(four.replicates, direct(groups[::-1], [1.0, -1.0, -1.0, 1.0][::-1], 0))
    for test in (two, four):
        assert test.interval(0.9) == pytest.approx(tuple(np.percentile(test.replicates, [5.0, 95.0])))
        share = min(np.mean(test.replicates <= 0), np.mean(test.replicates >= 0))
        assert test.p == pytest.approx(min(1.0, 2 * share))
    a, b = groups[0], groups[3]
    pairs = statistics.paired_median(a, b)
    draws = np.random.RandomState(statistics.BOOTSTRAP_SEED).randint(0, 5, size=(reps, 5))
    assert pairs.estimate == np.median(a - b)
    assert np.array_equal(pairs.replicates, np.median((a - b)[draws], axis=1))
    assert not statistics.median_difference([1.0], [0.0, 1.0]).available  # one seed: no interval
    assert statistics.median_difference([0.0, 0.0], [0.0, 0.0]).p == 1.0  # every replicate at 0


def _hand_alpha_auc(outlier: float) -> dict:
    # C9 on 10 seeds: the hand alpha's AUC is above the learned one's on 9 seeds; one seed is ``outlier``.
    hand = [1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8, 1.9, outlier]
    learned = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
    return {
        "auc": {
            ("TagSafety-v0", HAND_ALPHA_MODEL): dict(enumerate(hand)),
            ("TagSafety-v0", "penguin"): dict(enumerate(learned)),
        }
    }


@pytest.mark.parametrize(
    ("outlier", "verdict", "rank_verdict", "flagged"),
    [
        (-60.0, "tie", "better", True),  # one huge outlier: the mean ties, the median does not
        (2.0, "better", "better", False),  # control: without it the two agree and nothing is marked
    ],
)
def test_report_marks_where_the_rank_check_disagrees(
    tmp_path: Path, outlier: float, verdict: str, rank_verdict: str, flagged: bool
) -> None:
    from sb3_penguin.experiments.reproduce.aggregation import Results, Summary
    from sb3_penguin.experiments.reproduce.report import _claims_section

    metrics = _hand_alpha_auc(outlier)
    results = Results(tmp_path, [], metrics, {}, {}, check_claims(metrics), Summary())
    c9 = next(c for c in results.claims if c.key == "C9")
    (comparison,) = c9.comparisons
    assert (comparison.verdict, comparison.rank_verdict) == (verdict, rank_verdict)
    assert c9.verdict == ("supports" if verdict == "better" else "inconclusive")  # the t-test's verdict
    text = "\n".join(_claims_section(results))
    assert (f"**(rank-based: {rank_verdict})**" in text) == flagged
    assert ("| 1 of 1 differ |" in text) == flagged and ("| all 1 agree |" in text) != flagged
    assert f"decides {int(flagged)} comparison(s) otherwise than the t-test" in text


def test_claims_json_carries_holm_and_the_rank_check() -> None:
    metrics = _claims_metrics(1.0)
    results = {c.key: c for c in check_claims(metrics)}
    data = json.loads(json.dumps([c.as_dict() for c in results.values()]))
    c3 = next(c for c in data if c["key"] == "C3")
    assert c3["rank_disagreements"] == 0
    comparison = c3["comparisons"][0]
    assert comparison["verdict"] == comparison["holm"]["verdict"] == "better"
    assert (
        comparison["rank_verdict"] == comparison["rank_holm"]["verdict"] and not comparison["verdicts_differ"]
    )
    holm = comparison["holm"]
    assert holm["family"] == 24 and 1 <= holm["step"] <= 24
    assert holm["confidence"] == pytest.approx(1 - 0.05 / (24 - holm["step"] + 1))
    assert holm["p"] == comparison["test"]["p"] and holm["adjusted_p"] >= holm["p"]
    assert holm["ci_low"] <= comparison["test"]["ci_low"] and comparison["test"]["ci_high"] <= holm["ci_high"]
    assert comparison["rank_check"]["method"] == "median difference" and "p" in comparison["rank_check"]
    assert comparison["test"]["mdd_80"] > 0 and comparison["min_effect"] == 0.0
    c7 = next(c for c in data if c["key"] == "C7")
    assert c7["comparisons"][0]["min_effect"] == ALPHA_MIN_EFFECT
    assert c7["comparisons"][0]["rank_check"]["method"] == "paired median"
    a1 = next(c for c in data if c["key"] == "A1")["comparisons"][0]
    # The probability of improvement goes through Holm (a family of one) and has no rank check.
    assert a1["holm"]["family"] == 1 and a1["holm"]["confidence"] == pytest.approx(0.95)
    assert a1["probability_of_improvement"]["null"] == 0.5 and a1["rank_verdict"] is None
    assert "rank_check" not in a1
    assert holm_decisions([None, statistics._unavailable(1.0, 1, "welch")]) == [None, None]  # n/a: no family


def test_rliable_statistics_are_reproducible_and_match_rliable() -> None:
    from rliable import metrics

    rng = np.random.default_rng(0)
    x, y = rng.normal(1.0, 1.0, (5, 8)), rng.normal(0.0, 1.0, (4, 8))
    x[0, 0] = y[0, 0]  # a tie counts one half
    assert statistics.improvement_probability(x, y) == pytest.approx(metrics.probability_of_improvement(x, y))
    first = statistics.probability_of_improvement(x, y)
    assert first == statistics.probability_of_improvement(x, y)  # fixed bootstrap seed
    assert 0.5 < first.low < first.estimate < first.high <= 1.0
    iqm = statistics.iqm_intervals({"a": x})["a"]
    assert iqm.estimate == pytest.approx(metrics.aggregate_iqm(x)) and iqm.low < iqm.estimate < iqm.high
    two = statistics.iqm_intervals({"a": np.array([[1.0], [3.0]])})["a"]
    assert (two.low, two.estimate, two.high) == (1.0, 2.0, 3.0)  # two seeds: the interval is their range
    taus = np.linspace(x.min() - 1, x.max() + 1, 9)
    profile, low, high = statistics.performance_profiles({"a": x}, taus)["a"]
    assert profile[0] == 1.0 and profile[-1] == 0.0 and np.all(low <= profile) and np.all(profile <= high)


def test_fast_iqm_and_score_distribution_are_rliables_to_the_last_bit() -> None:
    """statistics.iqm and statistics.score_distribution replace rliable's aggregate_iqm and
    score_distributions inside the bootstrap (for speed): they must give the very same numbers."""
    from rliable import library, metrics

    rng = np.random.default_rng(0)
    for trial in range(2000):
        scores = rng.normal(0.0, rng.uniform(0.1, 50.0), (rng.integers(1, 12), rng.integers(1, 9)))
        if trial % 3 == 0:
            scores = np.round(scores)  # ties
        fast, slow = statistics.iqm(scores), metrics.aggregate_iqm(scores)
        assert fast == slow and type(fast) is type(slow), (scores, fast, slow)
        taus = np.linspace(scores.min() - 1, scores.max() + 1, int(rng.integers(1, 82)))
        fast, slow = statistics.score_distribution(scores, taus), library.score_distributions(scores, taus)
        assert fast.dtype == slow.dtype and np.array_equal(fast, slow)
    assert np.isnan(statistics.iqm(np.array([[1.0, np.nan], [2.0, 3.0]])))
    assert np.isnan(metrics.aggregate_iqm(np.array([[1.0, np.nan], [2.0, 3.0]])))
    # The intervals through the faster functions are those through rliable's own.
    x = rng.normal(0.0, 1.0, (5, 3))
    reps = statistics._bootstrap({"x": x}, lambda s: np.array([metrics.aggregate_iqm(s)]))["x"]
    assert statistics.iqm_intervals({"x": x})["x"] == statistics.Interval(
        float(reps[0][0]), float(reps[1][0][0]), float(reps[1][1][0]), 5
    )
    taus = np.linspace(-2.0, 2.0, 9)
    reps = statistics._bootstrap({"x": x}, lambda s: library.score_distributions(s, taus))["x"]
    profile, low, high = statistics.performance_profiles({"x": x}, taus)["x"]
    assert (
        np.array_equal(profile, reps[0])
        and np.array_equal(low, reps[1][0])
        and np.array_equal(high, reps[1][1])
    )


@pytest.mark.parametrize(
    ("means", "random", "expected"),
    [
        ({"a": -20.0, "b": -30.0}, -25.0, (-25.0, -20.0, "random actions")),
        ({"a": -30.0, "b": -40.0}, -25.0, (-40.0, -30.0, "worst cell")),  # random above every cell
        ({"a": -30.0, "b": -40.0}, None, (-40.0, -30.0, "worst cell")),
        ({"a": 1.0, "b": 1.0}, None, None),  # no scale: left out
    ],
)
def test_normalisers(means: dict, random: float | None, expected: tuple | None) -> None:
    found = statistics.normalisers({"c": means}, {} if random is None else {"c": random}).get("c")
    assert (None if found is None else (found["low"], found["high"], found["low_is"])) == expected


def test_require_rliable_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "rliable", None)
    with pytest.raises(ImportError, match=r"\.\[plots\]"):
        statistics.require_rliable()


@pytest.mark.expensive
def test_two_run_grid_on_ray(tmp_path: Path) -> None:
    # Ray >= 2.5x removed ray.init(local_mode=True) (it raises); the grid starts a one-node Ray on
    # this machine instead, where each run is a Ray task in its own worker process.
    runs = [Run("Spread-v0", "gnn", seed, 100, 1) for seed in (0, 1)]
    results = run_grid(runs, tmp_path, workers=2, executor="ray", ray_init_kwargs={"num_cpus": 2})
    assert [r.status for r in results] == ["done", "done"], [r.message for r in results]
    assert all(is_finished(run.directory(tmp_path)) for run in runs)
    assert [r.status for r in run_grid(runs, tmp_path, workers=2, executor="ray")] == ["skipped", "skipped"]


def test_run_grid_takes_the_deprecated_backend_keyword_as_the_executor(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sb3_penguin.experiments.reproduce import runner

    called: list[str] = []
    monkeypatch.setattr(runner, "_run_ray", lambda *args: called.append("ray") or [])
    monkeypatch.setattr(runner, "_run_local", lambda *args: called.append("local") or [])
    runs = [Run("Spread-v0", "gnn", 0, 100, 1)]
    with pytest.warns(DeprecationWarning, match="the keyword backend is deprecated; use executor"):
        run_grid(runs, tmp_path / "old", backend="ray")
    run_grid(runs, tmp_path / "new", executor="ray")
    run_grid(runs, tmp_path / "local")
    assert called == ["ray", "ray", "local"]
    assert (tmp_path / "old" / "plan.yml").read_text() == (tmp_path / "new" / "plan.yml").read_text()
    with pytest.raises(TypeError, match="backend is deprecated, pass executor only"):
        run_grid(runs, tmp_path / "both", executor="ray", backend="local")
    with pytest.raises(ValueError, match=r"executor must be one of \('local', 'ray'\)"):
        run_grid(runs, tmp_path / "slurm", executor="slurm")


def test_the_deprecated_backend_option_warns_and_sets_the_executor() -> None:
    parser = cli.build_parser()
    with pytest.warns(DeprecationWarning, match="--backend is deprecated; use --executor"):
        old = parser.parse_args(["--backend", "ray"])
    assert vars(old) == vars(parser.parse_args(["--executor", "ray"]))
    assert parser.parse_args([]).executor == "local" and "--backend" not in parser.format_help()


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.expensive
# In the background (`nohup make reproduce ... &`) a grid starts with SIGINT ignored.
@pytest.mark.parametrize("in_background", [False, True])
def test_terminated_grid_saves_running_runs_as_interrupted_and_resumes(
    tmp_path: Path, in_background: bool
) -> None:
    # SIGTERM reaches only the grid's process; it forwards SIGINT so that each train() saves.
    command = [
        sys.executable,
        "-m",
        "sb3_penguin.experiments.reproduce",
        "--preset",
        "smoke",
        "--out",
        str(tmp_path),
    ]
    command += ["--steps", "30000", "--no-aggregate"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    process = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        preexec_fn=_ignore_sigint if in_background else None,
    )
    started = 0
    for line in process.stdout:
        started += "Training" in line
        if started == 2:
            break
    time.sleep(1.0)
    process.send_signal(signal.SIGTERM)
    # Saving the two runs takes seconds, but over 120 s on a 2-core machine that also trains.
    output = process.communicate(timeout=300)[0]
    assert process.returncode == 130, output[-2000:]
    assert not list((tmp_path / "runs").glob("*/*/*"))  # nothing half-done among the results
    saved = [yaml.safe_load(p.read_text()) for p in (tmp_path / "staging").rglob("config.yml")]
    assert len(saved) == 2 and all(c["interrupted"] and c["num_timesteps"] < 30000 for c in saved)

    runs = filtered(PRESETS["smoke"], steps=100).runs()
    assert [r.status for r in run_grid(runs, tmp_path, workers=1)] == ["done", "done"]
    assert len(list((tmp_path / "incomplete").glob("Spread-v0/*/0-*"))) == 2


def test_the_deprecated_n_envs_of_a_run_and_a_preset_warns_and_means_copies() -> None:
    with pytest.warns(DeprecationWarning, match="the keyword n_envs is deprecated; use copies"):
        old = Run("Spread-v0", "gnn", 0, 100, n_envs=2)
    assert old == Run("Spread-v0", "gnn", 0, 100, copies=2) == Run("Spread-v0", "gnn", 0, 100, 2)
    assert old.spec()["copies"] == 2 and "n_envs" not in old.spec()
    with pytest.warns(DeprecationWarning, match="Run.n_envs is deprecated; use copies"):
        assert old.n_envs == 2
    with pytest.raises(TypeError, match="n_envs is deprecated, pass copies only"):
        Run("Spread-v0", "gnn", 0, 100, copies=2, n_envs=2)
    others = {f.name: getattr(TINY, f.name) for f in fields(TINY) if f.name != "copies"}
    with pytest.warns(DeprecationWarning, match="the keyword n_envs is deprecated; use copies"):
        preset = Preset(**others, n_envs=1)
    assert preset == TINY and preset.runs() == TINY.runs()
    with pytest.warns(DeprecationWarning, match="Preset.n_envs is deprecated; use copies"):
        assert preset.n_envs == 1
    assert replace(TINY, steps=200).copies == 1  # dataclasses.replace passes copies, not the alias


@pytest.mark.parametrize("folder", ["quick", "medium", "edge-mlp-check"])
def test_committed_plans_and_cells_that_name_the_copies_n_envs_stay_readable(folder: str) -> None:
    out = REPO / "results" / folder
    stored = yaml.safe_load((out / "plan.yml").read_text())
    assert "n_envs" in stored[0] and "copies" not in stored[0]  # written under the zoo YAML's key
    preset = PRESETS[folder]
    assert cli.plan_problem(preset, out) is None
    wanted = {(run.condition, run.model, run.seed): run for run in preset.runs()}
    for spec in map(stored_spec, stored):
        assert spec == wanted[(spec["condition"], spec["model"], spec["seed"])].spec()
        assert Run.from_spec(spec).copies == spec["copies"]
    # the cells of its run folders and of its records (a compacted folder keeps only the records)
    cells = [yaml.safe_load(path.read_text()) for path in sorted((out / "runs").glob("*/*/*/cell.yml"))[:3]]
    cells += [row["cell"] for row in read_records(out)[:3]]
    assert cells and all("n_envs" in cell for cell in cells)
    for cell in cells:
        assert spec_mismatch(wanted[(cell["condition"], cell["model"], cell["seed"])], cell, {}) is None


def _fake_finished(run: Run, out: Path) -> None:
    folder = run.directory(out)
    folder.mkdir(parents=True)
    (folder / "model.zip").write_bytes(b"model")
    config = {"env_id": run.env_id, "seed": run.seed, "n_timesteps": run.steps, "finished": "today"}
    (folder / "config.yml").write_text(yaml.safe_dump(config))
    (folder / "cell.yml").write_text(yaml.safe_dump(run.spec()))


def _write_plan(runs: list[Run], out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "plan.yml").write_text(yaml.safe_dump([run.spec() for run in runs], sort_keys=False))


def test_fresh_clone_dry_run_targets_a_new_folder_not_the_committed_results(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # The committed results/quick holds all 74 finished runs; the default must not reuse them.
    monkeypatch.chdir(REPO)
    assert (REPO / "results" / "quick" / "plan.yml").is_file()
    root = tmp_path / "logs"
    monkeypatch.setenv(cli.ROOT_VARIABLE, str(root))
    assert main(["--preset", "quick", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert re.search(
        rf"new results folder {re.escape(str(root))}/quick-\d{{8}}-\d{{6}} \(not created", out
    ), out
    minutes = estimate_minutes(PRESETS["quick"].runs(), 2)
    assert f"0 of 74 runs already finished there, 74 to train: estimated {minutes:.0f} min" in out
    assert "results/quick" not in out and "resuming" not in out
    assert out.count("(to train)") == 74
    assert not root.exists()  # a dry run creates nothing

    # Named explicitly, the committed folder is resumed, and says so (read only: a dry run).
    assert main(["--preset", "quick", "--dry-run", "--out", "results/quick"]) == 0
    out = capsys.readouterr().out
    assert "resuming results/quick: 74 of 74 runs already finished" in out
    assert "74 of 74 runs already finished there, 0 to train: estimated 0 min" in out


def test_default_invocation_trains_into_a_new_folder_each_time(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    folders: list[Path] = []

    def fake_grid(runs: list[Run], out: Path, *args: object, **kwargs: object) -> list:
        assert out.is_dir() and not any(out.iterdir())
        folders.append(out)
        return []

    monkeypatch.setattr(cli, "run_grid", fake_grid)
    monkeypatch.delenv(cli.ROOT_VARIABLE, raising=False)
    root = tmp_path / "mine"
    for _ in range(2):
        assert main(["--preset", "smoke", "--root", str(root), "--no-aggregate"]) == 0
    assert len(set(folders)) == 2 and all(f.parent == root and f.name.startswith("smoke-") for f in folders)
    out = capsys.readouterr().out
    for folder in folders:
        assert f"new results folder {folder}" in out  # at the start
        assert f"results folder {folder}; resume it with" in out  # at the end
        assert f"RESUME={folder}" in out


def test_resume_reports_the_finished_runs_and_estimates_only_the_rest(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "quick-earlier"
    runs = filtered(PRESETS["quick"], envs=["Tag-v0"], seeds=[0]).runs()
    _write_plan(runs, out)
    for run in runs[:3]:
        _fake_finished(run, out)
    subset = ["--envs", "Tag-v0", "--seeds", "0", "--dry-run"]
    for flag in ("--resume", "--out"):
        assert main(["--preset", "quick", *subset, flag, str(out)]) == 0
        printed = capsys.readouterr().out
        assert f"resuming {out}: 3 of 4 runs already finished" in printed
        minutes = estimate_minutes(runs[3:], 2)
        assert f"3 of 4 runs already finished there, 1 to train: estimated {minutes:.0f} min" in printed
        assert printed.count("(finished)") == 3 and printed.count("(to train)") == 1
    # The whole preset contains the subset's plan: resuming it adds the other runs.
    assert main(["--preset", "quick", "--dry-run", "--resume", str(out)]) == 0
    assert "3 of 74 runs already finished there, 71 to train" in capsys.readouterr().out


def test_resume_of_another_plan_or_a_missing_folder_is_an_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "smoke-earlier"
    _write_plan(PRESETS["smoke"].runs(), out)
    assert main(["--preset", "quick", "--dry-run", "--resume", str(out)]) == 2
    error = capsys.readouterr().err
    assert str(out) in error and "--preset smoke" in error
    missing = tmp_path / "quick-nowhere"
    assert main(["--preset", "quick", "--resume", str(missing)]) == 2
    error = capsys.readouterr().err
    assert f"--resume {missing}: no such folder" in error
    assert main(["--preset", "quick", "--resume", str(tmp_path / "empty")]) == 2
    assert not (tmp_path / "empty").exists()
    (tmp_path / "empty").mkdir()
    assert main(["--preset", "quick", "--resume", str(tmp_path / "empty")]) == 2
    assert "not a results folder" in capsys.readouterr().err


def test_aggregate_only_needs_an_explicit_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv(cli.ROOT_VARIABLE, str(tmp_path / "logs"))
    assert main(["--preset", "quick", "--aggregate-only"]) == 2
    error = capsys.readouterr().err
    assert "--resume DIR" in error and "--out results/quick" in error
    earlier = tmp_path / "logs" / "quick-20250101-120000"
    earlier.mkdir(parents=True)
    assert main(["--preset", "quick", "--aggregate-only"]) == 2
    assert f"--resume {earlier}" in capsys.readouterr().err
    assert main(["--preset", "quick", "--aggregate-only", "--out", str(tmp_path / "none")]) == 2
    assert "no such folder" in capsys.readouterr().err


def test_make_reproduce_maps_its_variables_to_the_command_line() -> None:
    """The Makefile's reproduce recipe passes DRY_RUN, RESUME, OUT and REPRODUCE_ARGS on (read from
    the Makefile itself: no test runs make)."""
    makefile = (REPO / "Makefile").read_text().replace("\\\n", " ")
    options = re.search(r"^REPRODUCE_OPTIONS = (.*)$", makefile, re.MULTILINE).group(1)
    assert "$(if $(filter-out 0,$(DRY_RUN)),--dry-run)" in options
    assert "$(if $(RESUME),--resume $(RESUME))" in options and "$(if $(OUT),--out $(OUT))" in options
    recipe = makefile[makefile.index("\nreproduce: venv") :].split("\n\n")[0]
    assert "REPRODUCE_COMMAND=" in recipe and "$(REPRODUCE_MAKE_VARS)" in recipe
    assert "$(REPRODUCE_OPTIONS) $(REPRODUCE_ARGS)" in recipe


def test_medium_preset_plan() -> None:
    medium = PRESETS["medium"]
    runs = medium.runs()
    mpe = [r for r in runs if r.env_id in MPE_IDS and r.condition in MPE_IDS and r.model != HAND_ALPHA_MODEL]
    assert len(mpe) == 8 * 6 * 5 and {r.model for r in mpe} == {*GRAPH_MODELS, *ABLATION_MODELS}
    assert sorted({r.seed for r in mpe}) == [0, 1, 2, 3, 4]
    hand = [r for r in runs if r.model == HAND_ALPHA_MODEL]
    assert len(hand) == 5 and {r.condition for r in hand} == {"TagSafety-v0"}
    sweep = [r for r in runs if "_bias" in r.condition]
    assert len(sweep) == 2 * 2 * 5 and {r.model for r in sweep} == {"penguin", "e2gn2"}
    highway = [r for r in runs if r.env_id in HIGHWAY_IDS]
    assert len(highway) == 2 * 4 * 3 and {r.model for r in highway} == set(GRAPH_MODELS)
    assert len(runs) == 289
    # Budgets: whole PPO rollouts; MPE runs at one named budget.
    assert {r.steps for r in runs if r.env_id in MPE_IDS} == {MEDIUM_MPE_STEPS}
    assert MEDIUM_MPE_STEPS % ROLLOUT_AGENT_STEPS["Spread-v0"] == 0
    for env_id in HIGHWAY_IDS:
        assert {r.steps for r in highway if r.env_id == env_id} == {MEDIUM_HIGHWAY_STEPS[env_id]}
        assert MEDIUM_HIGHWAY_STEPS[env_id] % ROLLOUT_AGENT_STEPS[env_id] == 0
    # Roundabout-v0 (its simulator is the bottleneck) steps its copies in subprocesses, on both cores.
    assert {(r.env_id, r.vec_env, r.cpus) for r in highway} == {
        ("Racetrack-v0", "", 1),
        ("Roundabout-v0", "subproc", 2),
    }
    assert all(
        "vec_env" not in r.spec() for r in runs if r.env_id in MPE_IDS
    )  # old cells still compare equal


def test_medium_preset_fits_its_cap_with_the_committed_throughput(capsys: pytest.CaptureFixture[str]) -> None:
    """Fails when a change of the budgets or of THROUGHPUT makes the medium grid overrun its cap."""
    runs = PRESETS["medium"].runs()
    minutes = estimate_minutes(runs, MEDIUM_WORKERS)
    assert minutes <= MEDIUM_CAP_HOURS * 60, f"medium preset: {minutes / 60:.2f} h > {MEDIUM_CAP_HOURS} h"
    assert main(["--preset", "medium", "--dry-run", "--workers", str(MEDIUM_WORKERS)]) == 0
    out = capsys.readouterr().out
    assert f"whole plan: estimated {minutes:.0f} min ({minutes / 60:.1f} h) on 2 worker(s)" in out
    assert f"{cpu_hours(runs):.1f} CPU-hours" in out
    assert f"cap: {MEDIUM_CAP_HOURS:g} h on 2 workers: fits" in out
    assert "Roundabout-v0/penguin/0: 35200 agent-steps, subprocess envs (2 CPUs) (to train)" in out


def test_planning_speeds_are_the_committed_bench_figures() -> None:
    """THROUGHPUT and HIGHWAY_THROUGHPUT restate the committed bench runs that their comments name."""
    ppo = json.loads((REPO / "bench" / "planning-1thread.json").read_text())["ppo"]
    classes = {
        "penguin": "Penguin",
        "e2gn2": "E2GN2",
        "egnn": "EGNN",
        "gnn": "GNN",
        "blend": "Blend",
        "rpp": "RPP",
    }
    for model, prefix in classes.items():
        assert THROUGHPUT[model] == round(ppo[f"{prefix}Policy/batched"], 1), model
    highway = json.loads((REPO / "bench" / "highway.json").read_text())["highway"]
    assert HIGHWAY_THROUGHPUT == {
        env_id: {vec_env: round(rate, 1) for vec_env, rate in row["ppo_agent_steps_per_s"].items()}
        for env_id, row in highway.items()
    }


def test_medium_preset_order_leaves_whole_seeds_of_every_kind_of_run() -> None:
    runs = PRESETS["medium"].runs()
    seeds = [r.seed for r in runs]
    assert seeds == sorted(seeds)  # seed by seed: an early stop leaves whole seeds
    first = [r for r in runs if r.seed == 0]
    # The first seed alone already holds every model, the ablations, the hand alpha, the sweep and
    # highway, so a grid committed run by run is useful long before it ends.
    assert {r.model for r in first} == {r.model for r in runs}
    assert {r.env_id for r in first} == set(MPE_IDS) | set(HIGHWAY_IDS)
    assert {r.condition for r in first} == {r.condition for r in runs}
    # The highway runs of a seed are contiguous, so a two-CPU run waits for free workers once per seed.
    positions = [i for i, r in enumerate(runs) if r.cpus > 1]
    assert positions and all(
        b - a == 1 for a, b in zip(positions, positions[1:]) if runs[a].seed == runs[b].seed
    )


def test_largest_budget_fits_and_one_more_update_does_not() -> None:
    medium = PRESETS["medium"]
    budget = largest_budget(medium, MPE_IDS, MEDIUM_CAP_HOURS, MEDIUM_WORKERS)
    rollout = ROLLOUT_AGENT_STEPS["Spread-v0"]
    assert budget % rollout == 0 and budget >= MEDIUM_MPE_STEPS

    def hours(steps: int) -> float:
        changed = [Run(**{**r.__dict__, "steps": steps}) if r.env_id in MPE_IDS else r for r in medium.runs()]
        return estimate_minutes(changed, MEDIUM_WORKERS) / 60

    assert hours(budget) <= MEDIUM_CAP_HOURS < hours(budget + rollout)


@pytest.mark.parametrize("env_id", ["Spread-v0", "TagDecoy-v0", "Racetrack-v0", "Roundabout-v0"])
def test_rollout_sizes_are_the_yaml_rollouts(env_id: str) -> None:
    import penguin_envs
    from sb3_penguin.experiments.run_config import load_hyperparams

    hyperparams = load_hyperparams("penguin", env_id)
    venv = penguin_envs.make_vec_env(env_id, n_envs=1, **hyperparams.get("env_kwargs", {}))
    try:
        agents = venv.num_envs
    finally:
        venv.close()
    assert ROLLOUT_AGENT_STEPS[env_id] == hyperparams["n_envs"] * agents * hyperparams["n_steps"]


def test_estimate_counts_a_two_cpu_run_on_both_workers() -> None:
    one = Run("Spread-v0", "gnn", 0, 3267 * 100)
    two = Run("Roundabout-v0", "gnn", 0, 120 * 100, vec_env="subproc")
    assert two.cpus == 2 and one.cpus == 1
    assert estimate_minutes([two], 2) == pytest.approx(two.estimated_seconds() / 60)  # both workers, alone
    both = estimate_minutes([one, one, two], 2)
    assert both == pytest.approx((2 * one.estimated_seconds(0.85) / 2 + two.estimated_seconds()) / 60)
    assert cpu_hours([two]) == pytest.approx(2 * two.estimated_seconds() / 3600)


@pytest.mark.parametrize(
    ("cpus", "free", "expected"),
    [((1, 1, 1), 2, 2), ((2, 1), 2, 1), ((1, 2, 1), 1, 1), ((2, 1), 1, 0), ((2,), 2, 1)],
)
def test_local_scheduler_starts_runs_in_order_as_their_cpus_free_up(
    cpus: tuple, free: int, expected: int
) -> None:
    queue = [
        Run("Roundabout-v0", "gnn", i, 176, vec_env="subproc" if c == 2 else "") for i, c in enumerate(cpus)
    ]
    assert startable(queue, free, 2) == expected
    assert startable(queue, 1, 1) == 1  # one worker: a two-CPU run takes it alone


def test_filtered_medium_keeps_the_highway_block_apart() -> None:
    medium = PRESETS["medium"]
    subset = filtered(medium, envs=["Roundabout-v0", "Spread-v0"], models=["gnn"], seeds=[0, 4])
    runs = subset.runs()
    assert {(r.condition, r.seed) for r in runs} == {("Spread-v0", 0), ("Spread-v0", 4), ("Roundabout-v0", 0)}
    assert all(r.vec_env == "subproc" for r in runs if r.env_id == "Roundabout-v0")
    assert {r.steps for r in filtered(medium, envs=["Racetrack-v0"], steps=24_000).runs()} == {24_000}


def test_decoy_nodes_are_found_and_match_the_static_objectives() -> None:
    import penguin_envs
    from penguin_envs.mpe.config import SPREAD_DECOY_LANDMARKS, TAG_DECOY_EVADER
    from sb3_penguin.experiments.reproduce.diagnostics import node_roles

    assert node_roles("SpreadDecoy-v0") == {"objective": [3, 4, 5], "decoy": [6, 7, 8]}
    assert node_roles("TagDecoy-v0") == {"objective": [5], "decoy": [6]}
    assert node_roles("Spread-v0") == {} and node_roles("Racetrack-v0") == {}
    for env_id, static in (("SpreadDecoy-v0", SPREAD_DECOY_LANDMARKS), ("TagDecoy-v0", TAG_DECOY_EVADER)):
        # The objectives of these conditions are static, the decoys move: the roles pick the right nodes.
        venv = penguin_envs.make_vec_env(env_id, n_envs=1, seed=0)
        roles = node_roles(env_id)
        first = venv.reset()["positions"][0]
        obs = first
        rng = np.random.default_rng(0)
        for _ in range(5):
            obs = venv.step(rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32))[0]["positions"][0]
        venv.close()
        np.testing.assert_allclose(obs[roles["objective"]], np.array(static), atol=1e-5)
        assert np.abs(obs[roles["decoy"]] - first[roles["decoy"]]).max() > 1e-3


def test_role_alpha_averages_the_nodes_of_each_role() -> None:
    from sb3_penguin.experiments.reproduce.diagnostics import role_alpha

    class Policy:
        def node_alpha(self, obs: dict) -> np.ndarray:
            alpha = np.zeros((4, 7))
            alpha[:, 5] = 0.9  # the evader
            alpha[:, 6] = 0.1  # the decoy
            return alpha

    result = role_alpha(Policy(), {"positions": np.zeros((4, 7, 2))}, {"objective": [5], "decoy": [6]})
    assert result == {"objective": 0.9, "decoy": 0.1, "difference": pytest.approx(0.8), "observations": 4}


@pytest.mark.parametrize(
    ("keep", "seed", "expected"),
    [("all", 3, True), ("seed0", 0, True), ("seed0", 1, False), ("none", 0, False)],
)
def test_keeps_model(keep: str, seed: int, expected: bool) -> None:
    assert keeps_model(seed, keep) is expected


def test_keep_models_seed0_replaces_other_models_by_their_diagnostics(tmp_path: Path) -> None:
    runs = [Run("Spread-v0", "gnn", seed, 100, 1) for seed in (0, 1)]
    results = run_grid(runs, tmp_path, workers=1, keep_models="seed0")
    assert [r.status for r in results] == ["done", "done"], [r.message for r in results]
    kept, removed = (run.directory(tmp_path) for run in runs)
    assert (kept / "model.zip").is_file() and not (kept / MODEL_RECORD).exists()
    assert not (removed / "model.zip").exists() and is_finished(removed)
    record = json.loads((removed / MODEL_RECORD).read_text())
    assert len(record["model_sha256"]) == 64 and record["diagnostics"]["equivariance"]["error"] > 0
    assert [r.status for r in run_grid(runs, tmp_path, workers=1)] == ["skipped", "skipped"]  # not retrained
    from sb3_penguin.experiments.reproduce.publish import aggregate

    aggregated = aggregate(tmp_path, "test", diagnostics=True)
    errors = {r.seed: r.equivariance.get("error") for r in aggregated.records}
    assert errors[1] == record["diagnostics"]["equivariance"]["error"] and errors[0] > 0
    with (tmp_path / "runs.csv").open() as handle:
        assert [row["model_file"] for row in csv.DictReader(handle)] == ["model.zip", MODEL_RECORD]
    assert (
        "runs' models were removed after their diagnostics were computed"
        in (tmp_path / "results.md").read_text()
    )


def test_cached_diagnostics_of_another_version_are_recomputed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sb3_penguin.experiments.reproduce import aggregation
    from sb3_penguin.experiments.reproduce.diagnostics import DIAGNOSTICS_VERSION

    run = Run("Spread-v0", "gnn", 0, 100, 1)
    _fake_finished(run, tmp_path)
    record = aggregation.discover_runs(tmp_path)[0]
    calls = []

    def fake(*args: object) -> dict:
        calls.append(args)
        return {"version": DIAGNOSTICS_VERSION, "equivariance": {"error": 1.0, "relative_error": 1.0}}

    monkeypatch.setattr(aggregation, "run_diagnostics", fake)
    cache = aggregation._cache_path(tmp_path, record)
    cache.parent.mkdir(parents=True)
    cache.write_text(json.dumps({"version": DIAGNOSTICS_VERSION - 1, "equivariance": {"error": 9.0}}))
    assert aggregation.diagnostics_of(tmp_path, record)["equivariance"]["error"] == 1.0 and len(calls) == 1
    assert aggregation.diagnostics_of(tmp_path, record)["equivariance"]["error"] == 1.0 and len(calls) == 1
    aggregation.diagnostics_of(tmp_path, record, refresh=True)
    assert len(calls) == 2


def test_train_refuses_subprocess_envs_for_the_batched_simulator() -> None:
    from sb3_penguin.experiments.run_config import RunConfig

    with pytest.raises(ValueError, match="subproc"):
        RunConfig.resolve(env_id="Spread-v0", policy="gnn", steps=100, copies=1, vec_env="subproc")
    with pytest.raises(ValueError, match="vec_env must be one of"):
        RunConfig.resolve(env_id="Spread-v0", policy="gnn", steps=100, vec_env="threads")


@pytest.mark.expensive
def test_highway_run_with_subprocess_envs(tmp_path: Path) -> None:
    run = Run("Roundabout-v0", "gnn", 0, 176, vec_env="subproc")
    results = run_grid([run], tmp_path, workers=2)
    assert [r.status for r in results] == ["done"], [r.message for r in results]
    config = yaml.safe_load((run.directory(tmp_path) / "config.yml").read_text())
    cell = yaml.safe_load((run.directory(tmp_path) / "cell.yml").read_text())
    assert config["vec_env"] == "subproc" and config["num_timesteps"] == 176
    assert cell["vec_env"] == "subproc" and cell["cpus"] == 2


def test_make_reproduce_passes_the_executor_and_the_ray_address() -> None:
    makefile = (REPO / "Makefile").read_text().replace("\\\n", " ")
    options = re.search(r"^REPRODUCE_OPTIONS = (.*)$", makefile, re.MULTILINE).group(1)
    assert (
        "--executor $(EXECUTOR)" in options and "$(if $(RAY_ADDRESS),--ray-address $(RAY_ADDRESS))" in options
    )
    assert re.search(r"^EXECUTOR \?= \$\(or \$\(BACKEND\),local\)$", makefile, re.MULTILINE)
    make_vars = re.search(r"^REPRODUCE_MAKE_VARS = (.*)$", makefile, re.MULTILINE).group(1)
    assert "EXECUTOR=$(EXECUTOR)" in make_vars


@pytest.mark.skipif(
    shutil.which("make") is None,
    reason="GNU make is not installed: the test reads the Makefile through make -n",
)
def test_make_reproduce_takes_the_deprecated_backend_variable_as_the_executor() -> None:
    """``make -n`` prints the commands without running them."""
    env = {k: v for k, v in os.environ.items() if k not in ("BACKEND", "EXECUTOR", "MAKEFLAGS")}

    def dry_run(*variables: str) -> subprocess.CompletedProcess:
        command = ["make", "-n", "reproduce", *variables]
        return subprocess.run(command, cwd=REPO, env=env, capture_output=True, text=True, timeout=60)

    old, new = dry_run("BACKEND=ray"), dry_run("EXECUTOR=ray")
    assert "BACKEND is deprecated; use EXECUTOR" in old.stderr and "deprecated" not in new.stderr
    assert old.stdout == new.stdout and "--executor ray" in new.stdout and "EXECUTOR=ray" in new.stdout
    assert "--executor local" in dry_run().stdout
    help_text = subprocess.run(["make", "help"], cwd=REPO, env=env, capture_output=True, text=True).stdout
    assert "EXECUTOR=local" in help_text and "BACKEND=               deprecated; use EXECUTOR" in help_text


def test_committed_quick_report_is_the_statistics_of_its_runs() -> None:
    """results/quick was regenerated by the current aggregation (CI-based claims, rliable statistics)."""
    folder = REPO / "results" / "quick"
    claims = json.loads((folder / "claims.json").read_text())
    assert [c["key"] for c in claims] == [f"C{i}" for i in range(1, 11)] + ["A1", "A2"]
    decided = [x for c in claims for x in c["comparisons"] if "test" in x]
    assert decided and all(x["test"]["n"] == 2 and x["test"]["mdd_80"] is not None for x in decided)
    stats = json.loads((folder / "statistics.json").read_text())
    assert stats["suites"]["MPE"] == list(MPE_IDS) and "RandomState(0)" in stats["method"]["interval"]
    report = (folder / "results.md").read_text()
    assert "**The intervals are wide.**" in report and "## Aggregate statistics (rliable)" in report


def test_committed_medium_report_is_the_statistics_of_its_runs() -> None:
    """results/medium: every planned run finished, and its tables are the statistics of those runs."""
    folder = REPO / "results" / "medium"
    plan = yaml.safe_load((folder / "plan.yml").read_text())
    with open(folder / "runs.csv") as f:
        rows = list(csv.DictReader(f))
    # Its runs: the run folders there are, and those read from its records.
    finished = {
        path.parent.relative_to(folder).as_posix() for path in (folder / "runs").glob("*/*/*/cell.yml")
    }
    finished |= {row["run_dir"] for row in read_records(folder)}
    assert len(rows) == len(plan) == len(finished)
    assert "289 of 289 planned runs are finished" in (folder / "results.md").read_text()
    returns: dict[tuple[str, str], list[float]] = {}
    for row in rows:
        returns.setdefault((row["condition"], row["model"]), []).append(float(row["final_return"]))
    with open(folder / "summary.csv") as f:
        summary = {(r["condition"], r["model"]): r for r in csv.DictReader(f)}
    assert summary.keys() == returns.keys()
    for cell, values in returns.items():
        assert int(summary[cell]["seeds"]) == len(values)
        assert float(summary[cell]["final_return_mean"]) == pytest.approx(np.mean(values), rel=1e-9)
    claims = json.loads((folder / "claims.json").read_text())
    assert [c["key"] for c in claims] == [f"C{i}" for i in range(1, 11)] + ["A1", "A2"]
    seeds = {x["test"]["n"] for c in claims if c["key"] != "C10" for x in c["comparisons"] if "test" in x}
    assert seeds == {5} and {x["test"]["n"] for x in claims[9]["comparisons"]} == {3}


@pytest.mark.parametrize(
    ("penguin", "blend", "expected"),
    [
        ((10.0, 0.2), (5.0, 0.2), "**Yes**: PEnGUiN improves on Blend"),
        ((5.0, 0.2), (10.0, 0.2), "**Yes, the other way**"),
        ((5.0, 3.0), (5.5, 3.0), "**Not detectably** at this n"),
    ],
)
def test_report_says_whether_the_learned_score_matters(
    tmp_path: Path, penguin: tuple[float, float], blend: tuple[float, float], expected: str
) -> None:
    from sb3_penguin.experiments.reproduce.aggregation import Results, RunRecord, Summary
    from sb3_penguin.experiments.reproduce.claims import improvement_matrices
    from sb3_penguin.experiments.reproduce.report import _blend_section

    rng = np.random.default_rng(0)
    records, finals, alpha = [], {}, {}
    for cond in MPE_IDS:
        for model, (level, spread) in (("penguin", penguin), ("blend", blend)):
            values = level + spread * rng.standard_normal(4)
            finals[(cond, model)] = dict(enumerate(values.tolist()))
            for seed in range(4):
                records.append(RunRecord(tmp_path, cond, model, cond, model, seed, {}, {}))
        alpha[(cond, "penguin")] = {seed: 0.51 for seed in range(4)}  # alpha stayed at Blend's 0.5
    metrics = {"final_return": finals, "alpha_final_mean": alpha}
    x, y, _ = improvement_matrices(metrics, "final_return", "penguin", "blend", MPE_IDS)
    summary = Summary(improvement={("MPE", "blend"): statistics.probability_of_improvement(x, y)})
    results = Results(tmp_path, records, metrics, {}, {}, check_claims(metrics), summary)
    text = "\n".join(_blend_section(results))
    assert expected in text, text
    assert "within 0.05 of Blend's fixed 0.5 in 8 of 8 conditions" in text


@pytest.mark.parametrize(
    ("seeds", "expected"),
    [
        ({"penguin": 3, "gnn": 3}, "With 3 seed(s) per cell a two-sample Welch test has at most 4 degree(s)"),
        ({"penguin": 3, "gnn": 4}, "With 3 seed(s) in 8 of 16 cells (the others have up to 4) a two-sample"),
    ],
)
def test_report_names_the_cells_whose_seeds_bound_the_intervals(
    tmp_path: Path, seeds: dict[str, int], expected: str
) -> None:
    from sb3_penguin.experiments.reproduce.aggregation import Results, RunRecord, Summary
    from sb3_penguin.experiments.reproduce.report import _power_section

    rng = np.random.default_rng(0)
    records, finals = [], {}
    for cond in MPE_IDS:
        for model, n in seeds.items():
            finals[(cond, model)] = dict(enumerate(rng.standard_normal(n).tolist()))
            records += [RunRecord(tmp_path, cond, model, cond, model, seed, {}, {}) for seed in range(n)]
    metrics = {"final_return": finals}
    results = Results(tmp_path, records, metrics, {}, {}, check_claims(metrics), Summary())
    text = "\n".join(_power_section(results))
    assert expected in text, text


def test_a_results_folder_being_written_does_not_make_the_tree_dirty(tmp_path, monkeypatch) -> None:
    import subprocess

    from sb3_penguin.experiments import provenance

    def git(*args: str) -> None:
        subprocess.run(["git", "-c", "user.email=t@t", "-c", "user.name=t", *args], cwd=tmp_path, check=True)

    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "report.md").write_text("a\n")
    (tmp_path / "grid").mkdir()
    (tmp_path / "grid" / "grid.log").write_text("a\n")
    (tmp_path / "code.py").write_text("x = 1\n")
    git("init", "-q")
    git("add", ".")
    git("commit", "-qm", "start")
    monkeypatch.setattr(provenance, "REPOSITORY", tmp_path)
    assert provenance.git_dirty() is False
    (tmp_path / "results" / "report.md").write_text("b\n")  # results never count
    assert provenance.git_dirty() is False
    (tmp_path / "grid" / "grid.log").write_text("b\n")  # a results folder elsewhere, being written
    assert provenance.git_dirty() is True
    assert provenance.git_dirty(exclude=tmp_path / "grid") is False
    (tmp_path / "code.py").write_text("x = 2\n")
    assert provenance.git_dirty(exclude=tmp_path / "grid") is True


def test_provenance_runs_git_only_when_asked_and_reads_the_commit_once(monkeypatch) -> None:
    """Importing the module runs no git; imported_at_commit() runs it once and keeps the answer;
    git_commit() (the negative control of the counter) runs it at every call."""
    import importlib.util

    from sb3_penguin.experiments import provenance

    calls: list[list[str]] = []
    real_run = subprocess.run

    def counting_run(command, *args, **kwargs):
        calls.append(list(command))
        return real_run(command, *args, **kwargs)

    monkeypatch.setattr(subprocess, "run", counting_run)
    spec = importlib.util.spec_from_file_location("fresh_provenance", provenance.__file__)
    fresh = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fresh)
    assert calls == []
    commit = fresh.imported_at_commit()
    assert fresh.imported_at_commit() == commit and len(calls) == 1 and calls[0][0] == "git"
    assert commit == fresh.git_commit() and len(calls) == 2
    assert fresh.run_metadata()["git_commit"] == commit
    assert sum(c[0] == "git" for c in calls) == 2  # run_metadata reads the kept commit


@pytest.mark.parametrize(
    ("elapsed", "expected"),
    [
        (["1", "3", ""], {"training_seconds": 3.0}),
        (["2", "410"], {"training_seconds": 410.0}),
        (["", ""], {}),
    ],
)
def test_training_health_has_sb3s_last_time_elapsed(
    tmp_path: Path, elapsed: list[str], expected: dict
) -> None:
    from sb3_penguin.experiments.reproduce.aggregation import read_health

    path = tmp_path / "progress.csv"
    rows = "".join(f"{i},{t},8.0,0.01\n" for i, t in enumerate(elapsed))
    path.write_text("time/total_timesteps,time/time_elapsed,train/value_loss,train/approx_kl\n" + rows)
    health = read_health(path)
    assert {k: v for k, v in health.items() if k == "training_seconds"} == expected
    assert health["updates"] == len(elapsed)


@pytest.mark.parametrize(("seconds", "ratio"), [(100.0, "(1.00)"), (200.0, "(0.50)")])
def test_report_sets_the_measured_training_speed_against_the_plan(
    tmp_path: Path, seconds: float, ratio: str
) -> None:
    from sb3_penguin.experiments.reproduce.aggregation import Results, RunRecord, Summary
    from sb3_penguin.experiments.reproduce.presets import PARALLEL_EFFICIENCY, RUN_OVERHEAD_S, THROUGHPUT
    from sb3_penguin.experiments.reproduce.report import _time_section

    steps = round(THROUGHPUT["gnn"] * 100)  # 100 s at the planning speed
    records = []
    for seed in range(2):
        run = Run("Spread-v0", "gnn", seed, steps)
        cell = {**run.spec(), "host": "vm", "cpus": 1}
        record = RunRecord(
            tmp_path, "Spread-v0", "gnn", "Spread-v0", "gnn", seed, {}, {"num_timesteps": steps}, cell
        )
        record.health = {"training_seconds": seconds}
        records.append(record)
    records.append(RunRecord(tmp_path, "Tag-v0", "gnn", "Tag-v0", "gnn", 0, {}, {}))  # not timed: left out
    text = "\n".join(_time_section(Results(tmp_path, records, {}, {}, {}, [], Summary())))
    assert f"| Spread-v0 | {steps / seconds:,.0f} {ratio} |" in text and "Tag-v0" not in text, text
    estimate = (100 / PARALLEL_EFFICIENCY + RUN_OVERHEAD_S) * 2 / 2 / 3600
    assert f"{2 * seconds / 3600:.1f} worker-hours" in text and f"was {estimate:.1f} h on 2 workers" in text


@pytest.mark.parametrize("name", ["quick", "medium", "paper", "edge-mlp-check", "learning-check"])
def test_the_presets_of_the_committed_folders_train_the_papers_networks(name) -> None:
    runs = PRESETS[name].runs()
    graph = [run for run in runs if run.policy != "mlp"]
    assert graph and all(run.policy_kwargs["bounded"] is False for run in graph)
    assert all("bounded" not in run.policy_kwargs for run in runs if run.policy == "mlp")


def test_a_graph_run_names_bounded_and_a_cell_without_it_reads_as_the_papers_networks(tmp_path) -> None:
    default = Run("Spread-v0", "penguin", 0, 1000)
    paper = Run("Spread-v0", "penguin", 0, 1000, policy_kwargs={"bounded": False})
    assert default.policy_kwargs == {"bounded": True} and Run("Spread-v0", "mlp", 0, 1000).policy_kwargs == {}
    # A cell.yml written with no bounded: the paper's networks, so it is the run of bounded=False only.
    cell = {**paper.spec(), "policy_kwargs": {}}
    assert stored_spec(cell)["policy_kwargs"] == {"bounded": False}
    assert stored_spec({**cell, "policy": "mlp"})["policy_kwargs"] == {}
    (tmp_path / "cell.yml").write_text(yaml.safe_dump(cell))
    (tmp_path / "config.yml").write_text(yaml.safe_dump({"env_id": "Spread-v0"}))
    assert finished_spec_mismatch(paper, tmp_path) is None
    assert "bounded" in (finished_spec_mismatch(default, tmp_path) or "")
