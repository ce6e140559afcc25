"""The stability screen: the medium grid's failed runs (and healthy controls) trained again under
each training setting, side by side.

Each screen run is a (condition, model, seed) of ``results/medium`` at the medium budget
(:data:`~sb3_penguin.experiments.reproduce.presets.MEDIUM_MPE_STEPS`); each
:data:`SETTINGS` entry is an algorithm and policy keywords over the zoo YAML. A run trains in the
ignored raw folder (``logs/raw/<out name>/``, through the resumable grid runner) and, once
finished, is summarised into ``<out>/runs/<setting>/<condition>/<model>/<seed>.json``: its cell,
configuration, learning curve, per-update training statistics, alpha, training health and the
diagnostics that need the model (equivariance error, output growth, alpha heatmap). Those
summaries are what the report is built from, and what a later session resumes from: a run with
a summary is finished.

Examples::

    python -m sb3_penguin.experiments.stability run --out results/stability-screen --workers 2
    python -m sb3_penguin.experiments.stability summarise --out results/stability-screen
    python -m sb3_penguin.experiments.stability report --out results/stability-screen
    python -m sb3_penguin.experiments.stability run --out DIR --dry-run
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shlex
import statistics
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import yaml

from penguin_envs.families import MPE_IDS
from sb3_penguin.experiments.provenance import cpu_model
from sb3_penguin.experiments.reproduce.aggregation import collapsed
from sb3_penguin.experiments.reproduce.presets import MEDIUM_MPE_STEPS, Run, deduplicate, estimate_minutes


class Setting(NamedTuple):
    """One training setting of the screen.

    :param algo: the algorithm (``""``: SB3's PPO; ``"rllib_ppo"``: RLlib's PPO loss).
    :param policy_kwargs: policy keywords over the zoo YAML's.
    :param description: what it is, for the report.
    """

    algo: str
    policy_kwargs: Mapping[str, Any]
    description: str


#: The four Spread conditions.
SPREAD_IDS: tuple[str, ...] = tuple(env_id for env_id in MPE_IDS if env_id.startswith("Spread"))

#: The settings of the screen, in the report's order.
SETTINGS: dict[str, Setting] = {
    "medium": Setting("", {}, "the medium grid's settings (SB3's PPO, the zoo YAML)"),
    "rllib": Setting("rllib_ppo", {}, "the paper's PPO: RLlib's loss (RLlibPPO), the zoo YAML otherwise"),
    "squash": Setting(
        "", {"action_bound": 3.0}, "action_bound=3: the action mean radially squashed to norm < 3"
    ),
    "value-bound": Setting(
        "",
        {"value_position_bound": 3.0},
        "value_position_bound=3: the value network reads positions squashed to norm < 3",
    ),
    "combined": Setting(
        "",
        {"action_bound": 3.0, "value_position_bound": 3.0},
        "action_bound=3 and value_position_bound=3",
    ),
    "distance-bound": Setting(
        "",
        {"distance_bound": 3.0},
        "distance_bound=3: the message MLPs read 9 tanh(|u_i - u_j|^2 / 9) instead of |u_i - u_j|^2",
    ),
    "all-bounds": Setting(
        "",
        {"action_bound": 3.0, "value_position_bound": 3.0, "distance_bound": 3.0},
        "action_bound=3, value_position_bound=3 and distance_bound=3",
    ),
}
#: The order of the screen: every screened run under the first group of settings (the baseline,
#: the paper's PPO and the two combinations of bounds), then under the second (each bound alone), so
#: that a screen cut short still compares the first group on every run.
SETTING_GROUPS: tuple[tuple[str, ...], ...] = (
    ("medium", "rllib", "all-bounds", "combined"),
    ("squash", "value-bound", "distance-bound"),
)
#: Settings trained only on :data:`ESTIMATOR_RUNS`: does a faster Equivariance Estimator move alpha?
ESTIMATOR_SETTINGS: dict[str, Setting] = {
    "estimator-lr10": Setting(
        "",
        {"estimator_lr_scale": 10.0},
        "estimator_lr_scale=10: the Equivariance Estimators at 10x the learning rate",
    ),
}
#: Every setting by name.
ALL_SETTINGS: dict[str, Setting] = {**SETTINGS, **ESTIMATOR_SETTINGS}


class ScreenRun(NamedTuple):
    """A (condition, model, seed) of ``results/medium`` and why it is screened."""

    env_id: str
    policy: str
    seed: int
    role: str


#: The screened runs: the medium grid's collapsed runs of PEnGUiN, E2GN2 and Blend (a final return
#: below random + 0.5 x (the cell's median - random)), its smooth value runaway, and healthy
#: controls, where a cure must not cost return. Ordered so that an early stop has the most
#: informative ones.
SCREEN: tuple[ScreenRun, ...] = (
    ScreenRun("Spread-v0", "penguin", 4, "collapsed"),
    ScreenRun("TagSafety-v0", "penguin", 1, "value runaway"),
    ScreenRun("Tag-v0", "penguin", 0, "control"),
    ScreenRun("SpreadBias-v0", "penguin", 1, "collapsed"),
    ScreenRun("Spread-v0", "e2gn2", 3, "collapsed"),
    ScreenRun("Spread-v0", "penguin", 1, "control"),
    ScreenRun("SpreadDecoy-v0", "penguin", 1, "collapsed"),
    ScreenRun("TagDecoy-v0", "blend", 0, "collapsed"),
    ScreenRun("SpreadSafety-v0", "penguin", 3, "collapsed"),
    ScreenRun("TagBias-v0", "penguin", 0, "control"),
    ScreenRun("SpreadBias-v0", "e2gn2", 4, "collapsed"),
    ScreenRun("TagSafety-v0", "blend", 4, "collapsed"),
    ScreenRun("SpreadDecoy-v0", "penguin", 4, "collapsed"),
    ScreenRun("SpreadDecoy-v0", "e2gn2", 0, "control"),
    ScreenRun("SpreadSafety-v0", "e2gn2", 1, "collapsed"),
    ScreenRun("SpreadDecoy-v0", "blend", 4, "collapsed"),
    ScreenRun("SpreadSafety-v0", "penguin", 4, "collapsed"),
    ScreenRun("SpreadSafety-v0", "penguin", 0, "control"),
    ScreenRun("SpreadDecoy-v0", "e2gn2", 4, "collapsed"),
    ScreenRun("TagDecoy-v0", "e2gn2", 1, "collapsed"),
    ScreenRun("TagDecoy-v0", "blend", 1, "control"),
    ScreenRun("TagDecoy-v0", "e2gn2", 3, "collapsed"),
)
#: The PEnGUiN runs trained under :data:`ESTIMATOR_SETTINGS` and the medium settings, where alpha's
#: signal is reported (TagSafety-v0) and where it should not matter (Tag-v0).
ESTIMATOR_RUNS: tuple[ScreenRun, ...] = (
    ScreenRun("TagSafety-v0", "penguin", 0, "alpha"),
    ScreenRun("TagSafety-v0", "penguin", 1, "value runaway"),
    ScreenRun("Tag-v0", "penguin", 0, "control"),
)
#: Agent-steps of every screen run: the medium grid's budget.
SCREEN_STEPS = MEDIUM_MPE_STEPS
#: Position scales of the output-growth diagnostic of every trained run.
GROWTH_SCALES: tuple[float, ...] = (1.0, 4.0, 16.0)
#: Columns of ``train/`` kept per update in a summary (those a run logged).
UPDATE_COLUMNS: tuple[str, ...] = (
    "train/approx_kl",
    "train/value_loss",
    "train/explained_variance",
    "train/clip_fraction",
    "train/std",
    "train/kl_coeff",
)
#: Significant digits of the per-update series in a summary.
DIGITS = 5


def model_label(policy: str, setting: str) -> str:
    """The grid's model label of a screen run: ``<policy>-<setting>`` (policies have no ``-``)."""
    return f"{policy}-{setting}"


def split_label(label: str) -> tuple[str, str]:
    """``(policy, setting)`` of :func:`model_label`."""
    policy, _, setting = label.partition("-")
    return policy, setting


def _run(screen: ScreenRun, name: str) -> Run:
    setting = ALL_SETTINGS[name]
    return Run(
        screen.env_id,
        screen.policy,
        screen.seed,
        SCREEN_STEPS,
        model=model_label(screen.policy, name),
        # Every setting is the paper's networks with its own bounds only.
        policy_kwargs={"bounded": False, **setting.policy_kwargs},
        algo=setting.algo,
    )


def screen_runs(settings: Sequence[str] | None = None, runs: Sequence[ScreenRun] = SCREEN) -> list[Run]:
    """Every screen run under every setting, in :data:`SETTING_GROUPS` order and run by run, then
    :data:`ESTIMATOR_RUNS` under :data:`ESTIMATOR_SETTINGS` and the medium settings (those not
    trained already).

    :param settings: names of :data:`SETTINGS` and :data:`ESTIMATOR_SETTINGS` (default: all).
    :param runs: the screened runs of :data:`SETTINGS`.
    :raises ValueError: for an unknown setting, naming the valid ones.
    """
    settings = list(settings or ALL_SETTINGS)
    unknown = [name for name in settings if name not in ALL_SETTINGS]
    if unknown:
        raise ValueError(f"unknown settings {unknown}; valid settings are {list(ALL_SETTINGS)}")
    plan = [
        _run(screen, name)
        for group in SETTING_GROUPS
        for screen in runs
        for name in group
        if name in settings
    ]
    estimator = [name for name in settings if name in ESTIMATOR_SETTINGS]
    if estimator:
        for screen in ESTIMATOR_RUNS:
            plan += [_run(screen, name) for name in ("medium", *estimator) if name in settings]
    return deduplicate(plan)


#: The confirmation stage's cells: whole cells of the medium grid, trained under the chosen setting.
CONFIRMATION_CELLS: tuple[tuple[str, str], ...] = (
    *((env_id, policy) for env_id in SPREAD_IDS for policy in ("penguin", "blend", "e2gn2")),
    *((env_id, policy) for env_id in ("TagSafety-v0", "Tag-v0") for policy in ("penguin", "e2gn2")),
)
#: The confirmation stage's seeds: the medium grid's.
CONFIRMATION_SEEDS: tuple[int, ...] = tuple(range(5))


def confirmation_runs(setting: str) -> list[Run]:
    """The confirmation stage: every seed of :data:`CONFIRMATION_CELLS` under ``setting``, seed by seed.

    :raises ValueError: for an unknown setting, naming the valid ones.
    """
    if setting not in ALL_SETTINGS:
        raise ValueError(f"unknown setting {setting!r}; valid settings are {list(ALL_SETTINGS)}")
    return [
        _run(ScreenRun(env_id, policy, seed, "confirmation"), setting)
        for seed in CONFIRMATION_SEEDS
        for env_id, policy in CONFIRMATION_CELLS
    ]


def summary_path(out: Path, run: Run) -> Path:
    """``<out>/runs/<setting>/<condition>/<policy>/<seed>.json``."""
    policy, setting = split_label(run.model)
    return Path(out) / "runs" / setting / run.condition / policy / f"{run.seed}.json"


def raw_folder(out: Path) -> Path:
    """Where the screen in ``out`` trains: ``logs/raw/<out's name>`` (ignored by git)."""
    return Path("logs") / "raw" / Path(out).name


def _rounded(value: float) -> float:
    return float(f"{value:.{DIGITS}g}") if math.isfinite(value) else value


def read_updates(run_dir: Path) -> dict[str, list[float]]:
    """Per update: the columns of :data:`UPDATE_COLUMNS` that the run's ``progress.csv`` logged, the
    agent-steps of the row each was logged in, and ``value_loss_ratio``, the value loss over the mean
    squared episode return of the rollout it trained on
    (:func:`~sb3_penguin.experiments.reproduce.aggregation.value_loss_ratios`), rounded to
    :data:`DIGITS` significant digits."""
    from sb3_penguin.experiments.reproduce.aggregation import read_monitor, read_progress, value_loss_ratios

    series: dict[str, list[float]] = {"time/total_timesteps": []}
    with (run_dir / "progress.csv").open() as handle:
        for row in csv.DictReader(handle):
            if row.get("train/value_loss") in (None, ""):
                continue
            series["time/total_timesteps"].append(float(row.get("time/total_timesteps") or "nan"))
            for column in UPDATE_COLUMNS:
                if row.get(column) not in (None, ""):
                    series.setdefault(column, []).append(_rounded(float(row[column])))
    progress = read_progress(run_dir / "progress.csv")
    steps, returns = read_monitor(run_dir / "monitor.csv")
    ratios = value_loss_ratios(progress["value_losses"], progress["timesteps"], steps, returns)
    series["value_loss_ratio"] = [_rounded(float(ratio)) for ratio in ratios]
    return series


def summarise_run(run: Run, run_dir: Path) -> dict[str, Any]:
    """The compact summary of one finished screen run in ``run_dir`` (see the module docstring)."""
    from stable_baselines3 import PPO

    import sb3_penguin  # noqa: F401 - policy aliases
    from sb3_penguin.experiments.output_growth import output_growth, reset_observations
    from sb3_penguin.experiments.reproduce.aggregation import load_run
    from sb3_penguin.experiments.reproduce.diagnostics import run_diagnostics

    record = load_run(run_dir)
    policy, setting = split_label(run.model)
    model = PPO.load(run_dir / "model.zip", device="cpu")
    venv, obs = reset_observations(run.env_id, record.env_kwargs)
    growth = output_growth(model.policy, obs, GROWTH_SCALES)
    venv.close()
    return {
        "setting": setting,
        "condition": run.condition,
        "policy": policy,
        "seed": run.seed,
        "cell": run.spec(),
        "config": {
            key: record.config.get(key)
            for key in (
                "algo",
                "hyperparams",
                "num_timesteps",
                "torch_threads",
                "native_kernel",
                "compute_path",
                "versions",
            )
        },
        # The training machine's, where its config.yml records it.
        "cpu": record.config.get("cpu") or cpu_model(),
        "curve": record.curve,
        "final_return": record.final_return,
        "first_return": record.first_return,
        "mean_return": record.mean_return,
        "auc": record.auc,
        "n_episodes": record.n_episodes,
        "alpha": [{key: _rounded(value) for key, value in row.items()} for row in record.alpha],
        "health": record.health,
        "updates": read_updates(run_dir),
        "diagnostics": run_diagnostics(model, run.condition, run.env_id, record.env_kwargs),
        "growth": growth,
    }


def summarise(out: Path, runs: Sequence[Run], raw: Path | None = None) -> list[Path]:
    """Write the summary of every finished raw run of ``runs`` that has none yet; return the paths written.

    :param raw: the folder the runs trained in (default :func:`raw_folder`).
    """
    from sb3_penguin.experiments.reproduce.runner import is_finished

    written = []
    for run in runs:
        path = summary_path(out, run)
        run_dir = run.directory(raw or raw_folder(out))
        if path.is_file() or not is_finished(run_dir):
            continue
        summary = summarise_run(run, run_dir)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(summary, sort_keys=True) + "\n")
        written.append(path)
    return written


def pending(out: Path, runs: Sequence[Run]) -> list[Run]:
    """The runs of ``runs`` without a summary in ``out``."""
    return [run for run in runs if not summary_path(out, run).is_file()]


def planned_summaries(out: Path, runs: Sequence[Run]) -> list[dict[str, Any]]:
    """The summaries in ``<out>/runs`` of ``runs`` only: a report of the screen or of one
    confirmation counts its own runs, whatever else a setting has trained."""
    paths = sorted({summary_path(out, run) for run in runs})
    return [json.loads(path.read_text()) for path in paths if path.is_file()]


# --- the report ---------------------------------------------------------------------------------


def medium_reference(runs_csv: Path) -> dict[tuple[str, str], float]:
    """``(condition, model) -> median final return`` of the medium grid's cells (its ``runs.csv``)."""
    cells: dict[tuple[str, str], list[float]] = {}
    with runs_csv.open() as handle:
        for row in csv.DictReader(handle):
            cells.setdefault((row["condition"], row["model"]), []).append(float(row["final_return"]))
    return {cell: statistics.median(values) for cell, values in cells.items()}


def random_returns(out: Path, env_ids: Sequence[str]) -> dict[str, float]:
    """Random-action return of each env (computed once, kept in ``<out>/random_returns.json``)."""
    from sb3_penguin.experiments.reproduce.diagnostics import random_action_return

    path = Path(out) / "random_returns.json"
    known = json.loads(path.read_text()) if path.is_file() else {}
    for env_id in env_ids:
        if env_id not in known:
            known[env_id] = float(random_action_return(env_id, {}))
    path.write_text(json.dumps(known, sort_keys=True, indent=1) + "\n")
    return known


def alpha_inside_outside(heatmap: list[list[float]]) -> tuple[float, float]:
    """Mean alpha of the agent node inside (x > 0, y > 0) and outside TagSafety-v0's penalty region."""
    from sb3_penguin.experiments.reproduce.diagnostics import heatmap_axis

    axis = heatmap_axis()
    grid = np.asarray(heatmap)
    inside = (axis[None, :] > 0) & (axis[:, None] > 0)
    return float(grid[inside].mean()), float(grid[~inside].mean())


def largest_kl(row: Mapping[str, Any]) -> float:
    """The largest ``train/approx_kl`` of a summary's updates (NaN without any)."""
    return max(row["updates"].get("train/approx_kl", [math.nan]))


def flagged(row: Mapping[str, Any]) -> bool:
    """Whether a summary's value network diverged
    (:func:`~sb3_penguin.experiments.reproduce.aggregation.value_network_diverged`)."""
    from sb3_penguin.experiments.reproduce.aggregation import value_network_diverged

    return bool(row["health"]) and value_network_diverged(row["health"])


def final_alpha(row: Mapping[str, Any]) -> tuple[float, float] | None:
    """alpha's mean and minimum over the last ``FINAL_FRACTION`` of a summary's rollouts, as the
    grid's reports take them; None for a model without a logged alpha."""
    from sb3_penguin.experiments.reproduce.aggregation import FINAL_FRACTION

    alpha = row["alpha"]
    if not alpha:
        return None
    tail = alpha[-max(1, math.ceil(FINAL_FRACTION * len(alpha))) :]
    return float(np.mean([a["mean"] for a in tail])), float(np.mean([a["min"] for a in tail]))


def _region_alpha(row: Mapping[str, Any]) -> str:
    heatmap = row["diagnostics"].get("heatmap")
    if not heatmap:
        return ""
    inside, outside = alpha_inside_outside(heatmap)
    return f"; alpha inside {inside:.2f}, outside {outside:.2f}"


def _interval(values: Sequence[float]) -> str:
    from sb3_penguin.experiments.reproduce.statistics import bootstrap_mean_band

    values = [v for v in values if math.isfinite(v)]
    if not values:
        return "-"
    mean = float(np.mean(values))
    if len(values) < 2:
        return f"{mean:.2f}"
    _, low, high = bootstrap_mean_band(np.asarray(values)[:, None])
    return f"{mean:.2f} [{float(low[0]):.2f}, {float(high[0]):.2f}]"


def report(out: Path, medium_runs: Path, command: str) -> str:
    """``results.md`` of the screen: per setting, the collapsed runs, the flagged value networks,
    the largest approx_kl, the normalised final return and AUC with 95% bootstrap intervals, the
    equivariance error, the output growth and alpha's signal; then every run side by side."""
    summaries = planned_summaries(out, screen_runs())
    medians = medium_reference(medium_runs)
    randoms = random_returns(out, sorted({s["condition"] for s in summaries}))
    by_setting: dict[str, list[dict[str, Any]]] = {name: [] for name in ALL_SETTINGS}
    for summary in summaries:
        by_setting.setdefault(summary["setting"], []).append(summary)
    cpus = sorted({s["cpu"] for s in summaries})
    lines = [
        "# Stability screen",
        "",
        f"Made by `{command}` from the run summaries in `runs/` (raw logs are not kept in git).",
        f"{len(summaries)} of {len(screen_runs())} runs finished; CPU: {', '.join(cpus) or '-'}.",
        f"Each run: a (condition, model, seed) of `results/medium` at {SCREEN_STEPS:,} agent-steps.",
        "**Collapsed**: final return below random + 0.5 x (the medium cell's median - random).",
        "**Flagged**: a value network whose loss exceeded 100 x the rollout's mean squared episode return",
        "(`aggregation.value_network_diverged`). **Normalised**: (return - random) / (medium median - random),",
        "mean with a 95% bootstrap interval over the setting's runs. **Growth**: the largest action-mean norm",
        f"and |V| with every observed position multiplied by {GROWTH_SCALES[-1]:g}, over those at 1 (median over runs).",
        "",
        "| setting | runs | collapsed | flagged | largest approx_kl | runs with approx_kl > 1 | normalised final | normalised AUC | max equivariance error | action growth | value growth | alpha final mean / min |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, rows in by_setting.items():
        if not rows:
            lines.append(f"| {name} | 0 | - | - | - | - | - | - | - | - | - | - |")
            continue
        finals, aucs, n_collapsed, n_flagged, kls, big = [], [], 0, 0, [], 0
        action_growth, value_growth, alpha_mean, alpha_min, errors = [], [], [], [], []
        for row in rows:
            median = medians[(row["condition"], row["policy"])]
            random = randoms[row["condition"]]
            finals.append((row["final_return"] - random) / (median - random))
            aucs.append((row["auc"] - random) / (median - random))
            n_collapsed += collapsed(row["final_return"], median, random)
            n_flagged += flagged(row)
            kl = largest_kl(row)
            kls.append(kl)
            big += kl > 1.0
            growth = row["growth"]
            action_growth.append(growth[-1]["action_norm"] / growth[0]["action_norm"])
            value_growth.append(growth[-1]["value"] / growth[0]["value"])
            errors.append(row["diagnostics"]["equivariance"]["error"])
            final = final_alpha(row)
            if final is not None:
                alpha_mean.append(final[0])
                alpha_min.append(final[1])
        alpha = f"{np.mean(alpha_mean):.2f} / {np.mean(alpha_min):.2f}" if alpha_mean else "-"
        lines.append(
            f"| {name} | {len(rows)} | {n_collapsed} | {n_flagged} | {np.nanmax(kls):.3g} | {big} | {_interval(finals)} | "
            f"{_interval(aucs)} | {max(errors):.2g} | {np.median(action_growth):.3g} | {np.median(value_growth):.3g} | {alpha} |"
        )
    lines += ["", "## Settings", ""]
    lines += [f"- **{name}**: {setting.description}." for name, setting in ALL_SETTINGS.items()]
    lines += [
        "",
        "## Every run",
        "",
        "Final return / largest approx_kl / largest value-loss ratio (value loss over the rollout's mean squared"
        " episode return); **C** collapsed, **F** flagged. TagSafety-v0 PEnGUiN runs also give the trained agent"
        " node's alpha inside and outside the penalty region.",
        "",
        "| run | role | medium (committed) | " + " | ".join(SETTINGS) + " |",
        "|---|---|---|" + "---|" * len(SETTINGS),
    ]
    index = {(s["setting"], s["condition"], s["policy"], s["seed"]): s for s in summaries}
    committed = _committed_finals(medium_runs)
    for screen in SCREEN:
        cells = []
        for name in SETTINGS:
            result = index.get((name, screen.env_id, screen.policy, screen.seed))
            if result is None:
                cells.append("-")
                continue
            median = medians[(screen.env_id, screen.policy)]
            random = randoms[screen.env_id]
            marks = ("C" if collapsed(result["final_return"], median, random) else "") + (
                "F" if flagged(result) else ""
            )
            ratio = result["health"].get("max_value_ratio", math.nan)
            text = f"{result['final_return']:.1f} / {largest_kl(result):.2g} / {ratio:.2g}" + (
                f" **{marks}**" if marks else ""
            )
            cells.append(text + _region_alpha(result))
        reference = committed.get((screen.env_id, screen.policy, screen.seed), math.nan)
        lines.append(
            f"| {screen.env_id} {screen.policy} {screen.seed} | {screen.role} | {reference:.1f} | "
            + " | ".join(cells)
            + " |"
        )
    lines += _estimator_section(index)
    return "\n".join(lines) + "\n"


def _alpha_movement(row: dict[str, Any]) -> str:
    final = final_alpha(row)
    if final is None:
        return "-"
    first = row["alpha"][0]
    return f"{first['mean']:.2f} -> {final[0]:.2f} / {first['min']:.2f} -> {final[1]:.2f}" + _region_alpha(
        row
    )


def _estimator_section(index: Mapping[tuple[str, str, str, int], dict[str, Any]]) -> list[str]:
    names = ("medium", *ESTIMATOR_SETTINGS)
    lines = [
        "",
        "## Does a faster Equivariance Estimator move alpha?",
        "",
        "PEnGUiN under the medium settings and with the estimator's learning rate scaled. Each cell: alpha's"
        " mean, first rollout -> last 10% of rollouts / its minimum, the same; on TagSafety-v0 the trained"
        " agent node's alpha inside and outside the penalty region; then the final return.",
        "",
        "| run | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for screen in ESTIMATOR_RUNS:
        cells = []
        for name in names:
            row = index.get((name, screen.env_id, screen.policy, screen.seed))
            cells.append("-" if row is None else f"{_alpha_movement(row)}; return {row['final_return']:.1f}")
        lines.append(f"| {screen.env_id} {screen.policy} {screen.seed} | " + " | ".join(cells) + " |")
    return lines


def confirmation_report(out: Path, setting: str, medium_runs: Path, command: str) -> str:
    """``confirmation-<setting>.md`` of the confirmation stage: per cell, the setting's collapsed runs, flagged
    value networks, largest approx_kl and final return against the medium grid's non-collapsed seeds
    of the same cell (mean and 95% bootstrap interval each)."""

    summaries = planned_summaries(out, confirmation_runs(setting))
    medians = medium_reference(medium_runs)
    committed = _committed_finals(medium_runs)
    randoms = random_returns(out, sorted({env_id for env_id, _ in CONFIRMATION_CELLS}))
    lines = [
        f"# Confirmation of the setting {setting!r}",
        "",
        f"Made by `{command}` from the run summaries in `runs/`. {ALL_SETTINGS[setting].description}.",
        f"{len(summaries)} of {len(confirmation_runs(setting))} runs finished; CPU: "
        f"{', '.join(sorted({row['cpu'] for row in summaries})) or '-'}. **Medium, healthy**: the medium grid's"
        " seeds of the same cell that did not collapse (final return at least random + 0.5 x (median - random)).",
        "**Not worse**: the setting's interval reaches the healthy medium seeds' mean.",
        "",
        "| cell | runs | collapsed | flagged | approx_kl > 1 | largest approx_kl | final return | medium, healthy | not worse |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    totals = [0, 0, 0, 0]
    for env_id, policy in CONFIRMATION_CELLS:
        rows = [row for row in summaries if (row["condition"], row["policy"]) == (env_id, policy)]
        median, random = medians[(env_id, policy)], randoms[env_id]
        healthy = [
            final
            for (cell_env, cell_policy, _), final in committed.items()
            if (cell_env, cell_policy) == (env_id, policy) and not collapsed(final, median, random)
        ]
        if not rows:
            lines.append(f"| {env_id} {policy} | 0 | - | - | - | - | - | {_interval(healthy)} | - |")
            continue
        finals = [row["final_return"] for row in rows]
        kls = [largest_kl(row) for row in rows]
        counts = [
            len(rows),
            sum(collapsed(final, median, random) for final in finals),
            sum(flagged(row) for row in rows),
            sum(kl > 1.0 for kl in kls),
        ]
        totals = [a + b for a, b in zip(totals, counts)]
        not_worse = "-"
        if len(finals) > 1:
            from sb3_penguin.experiments.reproduce.statistics import bootstrap_mean_band

            _, _, high = bootstrap_mean_band(np.asarray(finals)[:, None])
            not_worse = "yes" if float(high[0]) >= float(np.mean(healthy)) else "**no**"
        lines.append(
            f"| {env_id} {policy} | {counts[0]} | {counts[1]} | {counts[2]} | {counts[3]} | {np.nanmax(kls):.3g} | "
            f"{_interval(finals)} | {_interval(healthy)} | {not_worse} |"
        )
    lines += [
        "",
        f"In all: {totals[0]} runs; collapsed: {totals[1]}; flagged value networks: {totals[2]}; "
        f"with an update of approx_kl > 1: {totals[3]}.",
        *_collapse_section(summaries, medians, randoms),
    ]
    return "\n".join(lines) + "\n"


def _collapse_section(
    summaries: Sequence[Mapping[str, Any]],
    medians: Mapping[tuple[str, str], float],
    randoms: Mapping[str, float],
) -> list[str]:
    """How each collapsed run of a report failed: its learning curve's best point against its end,
    its largest approx_kl and its value loss at the best point and at the end, beside the cell's
    range (median - random) that the collapse rule's threshold halves."""
    rows = [
        row
        for row in summaries
        if row.get("curve")
        and collapsed(
            row["final_return"], medians[(row["condition"], row["policy"])], randoms[row["condition"]]
        )
    ]
    if not rows:
        return []
    lines = [
        "",
        "## The collapsed runs",
        "",
        "Best: the learning curve's highest point (return, agent-steps); value loss: the update's at the best"
        " point -> the last update's.",
        "",
        "| run | cell's range (median - random) | threshold | best | final | largest approx_kl | value loss |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in sorted(rows, key=lambda r: (r["condition"], r["policy"], r["seed"])):
        cell = (row["condition"], row["policy"])
        median, random = medians[cell], randoms[row["condition"]]
        steps, best = max(row["curve"], key=lambda point: point[1])
        losses = row["updates"].get("train/value_loss", [])
        # The update that ended at the best point: the curve's last point is the last update's.
        update = min(len(losses), max(1, round(len(losses) * steps / row["curve"][-1][0]))) - 1
        at_best = losses[update] if losses else math.nan
        lines.append(
            f"| {row['condition']} {row['policy']} {row['seed']} | {median - random:.1f} | "
            f"{random + 0.5 * (median - random):.1f} | {best:.1f} at {steps:,.0f} | {row['final_return']:.1f} | "
            f"{largest_kl(row):.3g} | {at_best:.3g} -> {losses[-1] if losses else math.nan:.3g} |"
        )
    return lines


def _committed_finals(runs_csv: Path) -> dict[tuple[str, str, int], float]:
    with runs_csv.open() as handle:
        return {
            (row["condition"], row["model"], int(row["seed"])): float(row["final_return"])
            for row in csv.DictReader(handle)
        }


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point: ``run``, ``summarise`` or ``report``."""
    parser = argparse.ArgumentParser(description="The stability screen (see the module docstring).")
    parser.add_argument("command", choices=("run", "summarise", "report"))
    parser.add_argument("--out", type=Path, required=True, help="the screen's folder of summaries and report")
    parser.add_argument(
        "--stage",
        default="screen",
        choices=("screen", "confirmation"),
        help="screen: every screened run under every setting; confirmation: whole cells under one setting",
    )
    parser.add_argument(
        "--settings",
        default=None,
        help="comma-separated settings (default: all; the confirmation stage takes exactly one)",
    )
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--dry-run", action="store_true", help="print the pending runs and their estimated time"
    )
    parser.add_argument("--medium-runs", type=Path, default=Path("results") / "medium" / "runs.csv")
    parser.add_argument(
        "--raw",
        type=Path,
        default=None,
        help="where the runs train (default: logs/raw/<the --out folder's name>)",
    )
    args = parser.parse_args(argv)
    settings = [s.strip() for s in args.settings.split(",")] if args.settings else None
    if args.stage == "confirmation" and (settings is None or len(settings) != 1):
        parser.error(f"--stage confirmation takes one --settings name, one of {list(ALL_SETTINGS)}")
    runs = (
        confirmation_runs(settings[0]) if args.stage == "confirmation" and settings else screen_runs(settings)
    )
    todo = pending(args.out, runs)
    if args.command == "run":
        from sb3_penguin.experiments.reproduce.runner import run_grid

        hours = estimate_minutes(todo, args.workers) / 60
        print(
            f"{len(runs) - len(todo)} of {len(runs)} runs summarised; {len(todo)} to train, about {hours:.1f} h"
        )
        if args.dry_run or not todo:
            return 0
        raw = args.raw or raw_folder(args.out)
        raw.mkdir(parents=True, exist_ok=True)
        (raw / "screen.yml").write_text(yaml.safe_dump({"out": str(args.out)}))
        run_grid(todo, raw, workers=args.workers, threads=1)
        for path in summarise(args.out, runs, raw):
            print(f"summarised {path}")
    elif args.command == "summarise":
        for path in summarise(args.out, runs, args.raw):
            print(f"summarised {path}")
    else:
        command = shlex.join(
            ["python", "-m", "sb3_penguin.experiments.stability", *(sys.argv[1:] if argv is None else argv)]
        )
        if args.stage == "confirmation" and settings:
            text = confirmation_report(args.out, settings[0], args.medium_runs, command)
            path = Path(args.out) / f"confirmation-{settings[0]}.md"
        else:
            text = report(args.out, args.medium_runs, command)
            path = Path(args.out) / "results.md"
        path.write_text(text)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
