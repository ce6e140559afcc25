"""The reproduction grid end to end on a tiny grid: runner, resumability, aggregation, plots, claims, Ray."""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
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
)
from sb3_penguin.experiments.reproduce.claims import Stat, check_claims, verdict_of
from sb3_penguin.experiments.reproduce.presets import (
    ABLATION_MODELS,
    GRAPH_MODELS,
    HAND_ALPHA_MODEL,
    MPE_IDS,
    estimate_minutes,
    filtered,
)
from sb3_penguin.experiments.reproduce.runner import is_finished
from sb3_penguin.experiments.train import CONFIG_DIR

REPO = Path(__file__).resolve().parents[1]

#: 2 envs x {PEnGUiN, GNN} + the hand-designed alpha + one sweep point (bias 0 is Spread-v0): 6 runs
#: of one rollout each (249 agent-steps with n_envs=1).
TINY = Preset(
    name="tiny-test",
    description="test grid",
    envs=("Spread-v0", "TagSafety-v0"),
    models=("penguin", "gnn"),
    seeds=(0,),
    steps=100,
    n_envs=1,
    hand_alpha_envs=("TagSafety-v0",),
    sweep=Sweep("SpreadBias-v0", ("penguin",), (0.0, 0.6)),
)
FIGURES = (
    "learning_curves.png",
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
    ):
        assert text in report, text
    claims = json.loads((out / "claims.json").read_text())
    assert [c["key"] for c in claims] == [f"C{i}" for i in range(1, 11)]
    assert all(c["verdict"] in ("inconclusive", "not tested (no runs)") for c in claims)  # one seed: no s.e.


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


def test_claims_rule() -> None:
    assert verdict_of(Stat(3.0, 1.0, 3))[0] == "better"
    assert verdict_of(Stat(-3.0, 1.0, 3))[0] == "worse"
    assert verdict_of(Stat(1.0, 1.0, 3))[0] == "tie"
    assert verdict_of(Stat(5.0, float("nan"), 1))[0] == "n/a"
    assert verdict_of(Stat(0.01, 0.001, 2), min_effect=0.05)[0] == "tie"  # alpha: too small to count
    assert Stat.of([1.0, 3.0]).se == pytest.approx(1.0)
    finals = {}
    for cond in MPE_IDS:
        finals[(cond, "penguin")] = {0: 10.0, 1: 10.2, 2: 9.8}
        finals[(cond, "e2gn2")] = {0: 5.0, 1: 5.2, 2: 4.8}
        finals[(cond, "egnn")] = {0: 5.0, 1: 5.2, 2: 4.8}
        finals[(cond, "gnn")] = {0: 0.0, 1: 0.2, 2: -0.2}
    finals[("TagDecoy-v0", "gnn")] = {0: 20.0, 1: 20.1, 2: 19.9}  # GNN beats PEnGUiN on TagDecoy
    verdicts = {c.key: c.verdict for c in check_claims({"final_return": finals})}
    assert verdicts["C1"] == "supports"
    assert verdicts["C2"] == "inconclusive"  # the gaps do not change between None and Bias/Safety
    assert verdicts["C3"] == "contradicts" and verdicts["C4"] == "contradicts"
    assert verdicts["C9"] == "not tested (no runs)"


@pytest.mark.expensive
def test_two_run_grid_on_ray(tmp_path: Path) -> None:
    # Ray >= 2.5x removed ray.init(local_mode=True) (it raises); the grid starts a one-node Ray on
    # this machine instead, where each run is a Ray task in its own worker process.
    runs = [Run("Spread-v0", "gnn", seed, 100, 1) for seed in (0, 1)]
    results = run_grid(runs, tmp_path, workers=2, backend="ray", ray_init_kwargs={"num_cpus": 2})
    assert [r.status for r in results] == ["done", "done"], [r.message for r in results]
    assert all(is_finished(run.directory(tmp_path)) for run in runs)
    assert [r.status for r in run_grid(runs, tmp_path, workers=2, backend="ray")] == ["skipped", "skipped"]


@pytest.mark.expensive
def test_terminated_grid_saves_running_runs_as_interrupted_and_resumes(tmp_path: Path) -> None:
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
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    started = 0
    for line in process.stdout:
        started += "Training" in line
        if started == 2:
            break
    time.sleep(1.0)
    process.send_signal(signal.SIGTERM)
    output = process.communicate(timeout=120)[0]
    assert process.returncode == 130, output[-2000:]
    assert not list((tmp_path / "runs").glob("*/*/*"))  # nothing half-done among the results
    saved = [yaml.safe_load(p.read_text()) for p in (tmp_path / "staging").rglob("config.yml")]
    assert len(saved) == 2 and all(c["interrupted"] and c["num_timesteps"] < 30000 for c in saved)

    runs = filtered(PRESETS["smoke"], steps=100).runs()
    assert [r.status for r in run_grid(runs, tmp_path, workers=1)] == ["done", "done"]
    assert len(list((tmp_path / "incomplete").glob("Spread-v0/*/0-*"))) == 2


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
