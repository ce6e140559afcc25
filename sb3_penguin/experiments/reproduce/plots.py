"""The figures of the paper (and two beyond it) from aggregated :class:`~sb3_penguin.experiments.reproduce.aggregation.Results`.

Every function writes one PNG and returns its path, or None (with the reason printed) when the
results folder has no runs for it.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from sb3_penguin import registry
from sb3_penguin.experiments.reproduce.aggregation import (
    HEATMAP_EXTENT,
    REFERENCE_MODEL,
    SAFETY_CONDITION,
    Results,
    RunRecord,
    heatmap_axis,
    sweep_points,
)
from sb3_penguin.experiments.reproduce.claims import model_name
from sb3_penguin.experiments.reproduce.presets import GRAPH_MODELS, HAND_ALPHA_MODEL
from sb3_penguin.experiments.reproduce.statistics import Interval, bootstrap_mean_band

#: The paper's figure: one row per scenario, one column per asymmetry.
LAYOUT: tuple[tuple[str, ...], ...] = (
    ("Spread-v0", "SpreadBias-v0", "SpreadSafety-v0", "SpreadDecoy-v0"),
    ("Tag-v0", "TagBias-v0", "TagSafety-v0", "TagDecoy-v0"),
    ("Racetrack-v0", "Roundabout-v0"),
)
#: The models in the order of the legends and tables (the registry's).
MODEL_ORDER: tuple[str, ...] = tuple(registry.MODELS)
#: Each model's colour (:attr:`sb3_penguin.registry.Model.color`).
COLORS: dict[str, str] = {row.name: row.color for row in registry.ROWS}
#: The conditions with decoys (their alpha on decoy and objective nodes is plotted).
DECOY_CONDITIONS = ("SpreadDecoy-v0", "TagDecoy-v0")


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def mean_curve(records: list[RunRecord]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Steps, mean across seeds and its 95% bootstrap interval (low, high) of binned learning curves.

    Only the bins that every seed has are used (the bootstrap resamples whole seeds).
    """
    curves = [dict(record.curve) for record in records if record.curve]
    if not curves:
        return (np.zeros(0),) * 4
    steps = np.array(sorted(set.intersection(*(set(c) for c in curves))))
    values = np.array([[curve[s] for s in steps] for curve in curves]).reshape(len(curves), len(steps))
    mean, low, high = bootstrap_mean_band(values)
    return steps, mean, low, high


def _band(
    ax: Any,
    x: np.ndarray,
    mean: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    label: str,
    color: str,
    **kwargs: Any,
) -> None:
    ax.plot(x, mean, label=label, color=color, marker="o" if len(x) < 4 else None, **kwargs)
    ax.fill_between(x, low, high, color=color, alpha=0.2, linewidth=0)


def _layout(conditions: set[str]) -> list[tuple[str, ...]]:
    # The paper's rows for the conditions present, then any others (sweep-only conditions have their own figure).
    known = {c for row in LAYOUT for c in row}
    rows = [tuple(c for c in row if c in conditions) for row in LAYOUT]
    extra = tuple(sorted(c for c in conditions if c not in known and "_bias" not in c))
    return [row for row in rows if row] + ([extra] if extra else [])


def _save(plt: Any, fig: Any, path: Path) -> Path:
    """Lay out, write and close a figure; its path."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _panels(
    plt: Any, rows: list[tuple[str, ...]], width: float, height: float
) -> tuple[Any, list[tuple[Any, str]]]:
    """A figure laid out as ``rows`` (one panel per condition, unused panels switched off), and its
    ``(axes, condition)`` pairs."""
    n_cols = max(len(row) for row in rows)
    fig, axes = plt.subplots(
        len(rows), n_cols, figsize=(max(width * n_cols, 7.0), height * len(rows)), squeeze=False
    )
    panels = []
    for r, row in enumerate(rows):
        for c in range(n_cols):
            if c < len(row):
                panels.append((axes[r][c], row[c]))
            else:
                axes[r][c].axis("off")
    return fig, panels


def plot_learning_curves(results: Results, path: Path) -> Path | None:
    """One panel per condition, mean across seeds with its 95% bootstrap interval, laid out as the paper's figures."""
    cells = results.cells()
    rows = _layout({c for c, _ in cells})
    if not rows:
        print("no learning curves: no finished runs")
        return None
    plt = _pyplot()
    fig, panels = _panels(plt, rows, 4.2, 3.3)
    for ax, condition in panels:
        for model in MODEL_ORDER:
            if model == HAND_ALPHA_MODEL or (condition, model) not in cells:
                continue
            records = cells[(condition, model)]
            x, mean, low, high = mean_curve(records)
            _band(ax, x, mean, low, high, f"{model_name(model)} (n={len(records)})", COLORS[model])
        if condition in results.random:
            ax.axhline(results.random[condition], color="black", linestyle=":", linewidth=1, label="random")
        ax.set_title(condition)
        ax.set_xlabel("agent-steps")
        ax.set_ylabel("episode return per agent")
        ax.legend(fontsize=7)
    fig.suptitle("Learning curves: mean across seeds, band: 95% bootstrap interval of the mean")
    return _save(plt, fig, path)


def _mean_alpha(records: list[RunRecord]) -> dict[str, np.ndarray]:
    by_step: dict[float, list[dict[str, float]]] = defaultdict(list)
    for record in records:
        for row in record.alpha:
            by_step[row["step"]].append(row)
    steps = np.array(sorted(by_step))
    out = {"step": steps}
    for key in ("mean", "min", "max"):
        out[key] = np.array([np.mean([row[key] for row in by_step[s]]) for s in steps])
    # The band of the mean: the steps every seed logged (rollouts of one budget share them).
    common = sorted(set.intersection(*({row["step"] for row in r.alpha} for r in records))) if records else []
    if common:
        values = np.array(
            [[{row["step"]: row["mean"] for row in r.alpha}[s] for s in common] for r in records]
        )
        _, out["mean_low"], out["mean_high"] = bootstrap_mean_band(values)
        out["band_step"] = np.array(common)
    return out


def plot_alpha_training(results: Results, path: Path) -> Path | None:
    """PEnGUiN's alpha over training on every condition: the rollout's mean, min and max alpha,
    averaged over seeds, with the 95% bootstrap interval of the mean."""
    cells = results.cells()
    rows = [
        tuple(c for c in row if any(r.alpha for r in cells.get((c, "penguin"), [])))
        for row in _layout({c for c, _ in cells})
    ]
    rows = [row for row in rows if row]
    if not rows:
        print("no alpha-over-training plot: no PEnGUiN runs with a logged alpha")
        return None
    plt = _pyplot()
    fig, panels = _panels(plt, rows, 4.0, 3.1)
    for ax, condition in panels:
        records = [record for record in cells[(condition, "penguin")] if record.alpha]
        alpha = _mean_alpha(records)
        marker = "o" if len(alpha["step"]) < 4 else None
        for key, style in (("max", "--"), ("mean", "-"), ("min", ":")):
            ax.plot(alpha["step"], alpha[key], style, color="tab:red", marker=marker, label=key)
        if "band_step" in alpha and len(records) > 1:
            ax.fill_between(
                alpha["band_step"],
                alpha["mean_low"],
                alpha["mean_high"],
                color="tab:red",
                alpha=0.2,
                linewidth=0,
            )
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(f"{condition} (n={len(records)})")
        ax.set_xlabel("agent-steps")
        ax.set_ylabel("alpha")
        ax.legend(fontsize=7)
    fig.suptitle(
        "PEnGUiN's symmetry score alpha over training: mean, min and max over the rollout's nodes, averaged over seeds"
    )
    return _save(plt, fig, path)


def plot_alpha_heatmap(results: Results, path: Path) -> Path | None:
    """The trained Equivariance Estimator's alpha over (x, y) for an agent node on TagSafety."""

    if not results.heatmaps:
        print(f"no alpha heatmap: no PEnGUiN runs on {SAFETY_CONDITION}")
        return None
    plt = _pyplot()
    axis = heatmap_axis()
    seeds = sorted(results.heatmaps)
    mean = np.mean([results.heatmaps[s] for s in seeds], axis=0)
    gx, gy = np.meshgrid(axis, axis)
    hand = 1.0 - ((gx > 0) & (gy > 0)).astype(float)
    panels = [(f"learned, mean of {len(seeds)} seed(s)", mean)]
    panels += [(f"learned, seed {s}", results.heatmaps[s]) for s in seeds] if len(seeds) > 1 else []
    panels.append(("hand-designed alpha", hand))
    n_cols = min(len(panels), 4)
    n_rows = -(-len(panels) // n_cols)
    fig, axes = plt.subplots(
        n_rows, n_cols, figsize=(3.3 * n_cols + 1.0, 3.4 * n_rows), squeeze=False, layout="constrained"
    )
    flat = list(axes.ravel())
    for ax in flat[len(panels) :]:
        ax.axis("off")
    image = None
    for ax, (title, grid) in zip(flat, panels):
        extent = (-HEATMAP_EXTENT, HEATMAP_EXTENT, -HEATMAP_EXTENT, HEATMAP_EXTENT)
        image = ax.imshow(grid, origin="lower", extent=extent, cmap="RdBu", vmin=0.0, vmax=1.0)
        # The region's two inner edges (the other two are the plot's border).
        ax.plot([0, 0, HEATMAP_EXTENT], [HEATMAP_EXTENT, 0, 0], "k--", linewidth=1.5)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("x")
        ax.set_ylabel("y")
    fig.colorbar(image, ax=flat[: len(panels)], label="alpha (red: less equivariant)")
    fig.suptitle(
        f"{SAFETY_CONDITION}: alpha of an agent node; safety region x > 0, y > 0 dashed", fontsize=10
    )
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_hand_alpha(results: Results, path: Path) -> Path | None:
    """Hand-designed against learned alpha on TagSafety: returns and alpha over training."""

    cells = results.cells()
    if (SAFETY_CONDITION, HAND_ALPHA_MODEL) not in cells:
        print(f"no hand-designed alpha plot: no {HAND_ALPHA_MODEL} runs on {SAFETY_CONDITION}")
        return None
    plt = _pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(9.5, 3.5))
    # EGNN is left out: E2GN2 already shows alpha = 1.
    for model in (HAND_ALPHA_MODEL, *(m for m in GRAPH_MODELS if m != "egnn")):
        records = cells.get((SAFETY_CONDITION, model))
        if not records:
            continue
        x, mean, low, high = mean_curve(records)
        main = model in (HAND_ALPHA_MODEL, "penguin")
        _band(
            left,
            x,
            mean,
            low,
            high,
            f"{model_name(model)} (n={len(records)})",
            COLORS[model],
            linewidth=2 if main else 1,
        )
        if main and any(r.alpha for r in records):
            alpha = _mean_alpha(records)
            right.plot(alpha["step"], alpha["mean"], color=COLORS[model], label=f"{model_name(model)}: mean")
            right.plot(
                alpha["step"], alpha["min"], ":", color=COLORS[model], label=f"{model_name(model)}: min"
            )
    left.set_title(f"{SAFETY_CONDITION}: return")
    left.set_xlabel("agent-steps")
    left.set_ylabel("episode return per agent")
    left.legend(fontsize=7)
    right.set_title("alpha over the rollout's nodes")
    right.set_xlabel("agent-steps")
    right.set_ylim(-0.02, 1.02)
    right.legend(fontsize=7)
    return _save(plt, fig, path)


def plot_asymmetry_sweep(results: Results, path: Path) -> Path | None:
    """Final return of PEnGUiN and E2GN2, and PEnGUiN's mean alpha, against the observation bias."""

    points = sweep_points(results.records)
    if len(points) < 2:
        print("no asymmetry sweep plot: fewer than two SpreadBias-v0 bias values were run")
        return None
    plt = _pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(9.5, 3.5))
    biases = np.array(list(points))
    for model in GRAPH_MODELS:
        stats = [results.stat("final_return", points[b], model) for b in biases]
        have = np.array([s.n > 0 for s in stats])
        if have.sum() < 2:
            continue
        means = np.array([s.mean for s in stats])[have]
        errors = np.array([s.se if np.isfinite(s.se) else 0.0 for s in stats])[have]
        left.errorbar(
            biases[have],
            means,
            yerr=errors,
            marker="o",
            capsize=3,
            color=COLORS[model],
            label=model_name(model),
        )
    left.set_xlabel("observation bias in x (non-team entities)")
    left.set_ylabel("final return per agent")
    left.set_title("SpreadBias: final return (mean ± s.e.)")
    left.legend(fontsize=7)
    stats = [results.stat("alpha_final_mean", points[b], "penguin") for b in biases]
    have = np.array([s.n > 0 for s in stats])
    if have.any():
        right.errorbar(
            biases[have],
            np.array([s.mean for s in stats])[have],
            yerr=np.array([s.se if np.isfinite(s.se) else 0.0 for s in stats])[have],
            marker="o",
            capsize=3,
            color=COLORS["penguin"],
        )
    right.set_xlabel("observation bias in x")
    right.set_ylabel("PEnGUiN's final mean alpha")
    right.set_title("SpreadBias: PEnGUiN's alpha")
    return _save(plt, fig, path)


METRIC_NAMES = {"final_return": "final return", "auc": "AUC"}


def _suite_models(results: Results, suite: str) -> list[str]:
    present = {m for s, m in results.summary.aggregate.get("final_return", {}) if s == suite}
    return [m for m in MODEL_ORDER if m in present] + sorted(present - set(MODEL_ORDER))


def _interval_point(ax: Any, interval: Interval, y: float, model: str) -> None:
    """One estimate with its interval as a horizontal error bar at height ``y``, in the model's colour."""
    ax.errorbar(
        interval.estimate,
        y,
        xerr=[[interval.estimate - interval.low], [interval.high - interval.estimate]],
        fmt="o",
        capsize=4,
        color=COLORS.get(model, "black"),
    )


def plot_aggregate_iqm(results: Results, path: Path) -> Path | None:
    """IQM of the normalised final return and AUC per model and suite, with 95% intervals."""
    suites = list(results.summary.suites)
    if not suites:
        print("no aggregate IQM plot: no suite with every model on every condition")
        return None
    plt = _pyplot()
    fig, axes = plt.subplots(len(suites), 2, figsize=(9.5, 0.5 + 0.45 * 8 * len(suites)), squeeze=False)
    for row, suite in enumerate(suites):
        models = _suite_models(results, suite)
        for col, metric in enumerate(("final_return", "auc")):
            ax = axes[row][col]
            table = results.summary.aggregate.get(metric, {})
            for y, model in enumerate(models):
                interval = table.get((suite, model))
                if interval is None:
                    continue
                _interval_point(ax, interval, y, model)
            ax.set_yticks(range(len(models)), [f"{model_name(m)}" for m in models])
            ax.axvline(1.0, color="gray", linestyle=":", linewidth=1)
            ax.axvline(0.0, color="gray", linestyle=":", linewidth=1)
            ax.set_title(f"{suite} ({len(results.summary.suites[suite])} conditions): {METRIC_NAMES[metric]}")
            ax.set_xlabel("normalised IQM (0: random actions, 1: best cell)")
    fig.suptitle("IQM over runs x conditions with 95% stratified-bootstrap intervals (rliable)")
    return _save(plt, fig, path)


def plot_performance_profile(results: Results, path: Path) -> Path | None:
    """Performance profiles (score distributions of the normalised final return) per suite, with 95% intervals."""
    suites = [s for s in results.summary.profiles]
    if not suites:
        print("no performance profile: no suite with every model on every condition")
        return None
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(suites), figsize=(5.5 * len(suites), 3.8), squeeze=False)
    for ax, suite in zip(axes[0], suites):
        data = results.summary.profiles[suite]
        taus = data["taus"]
        for model in _suite_models(results, suite):
            if model not in data:
                continue
            profile, low, high = data[model]
            color = COLORS.get(model, "black")
            ax.plot(taus, profile, color=color, label=model_name(model))
            ax.fill_between(taus, low, high, color=color, alpha=0.2, linewidth=0)
        ax.set_xlabel("normalised final return tau (0: random actions, 1: best cell)")
        ax.set_ylabel("fraction of runs with score > tau")
        ax.set_title(f"{suite}: performance profile")
        ax.legend(fontsize=7)
    return _save(plt, fig, path)


def plot_probability_of_improvement(results: Results, path: Path) -> Path | None:
    """P(PEnGUiN > model) of the final return per suite, with 95% intervals."""
    rows = [(where, m) for (where, m) in results.summary.improvement if where in results.summary.suites]
    if not rows:
        print(
            f"no probability-of-improvement plot: no {REFERENCE_MODEL} runs with other models on a whole suite"
        )
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 0.8 + 0.45 * len(rows)))
    for y, (where, model) in enumerate(rows):
        interval = results.summary.improvement[(where, model)]
        _interval_point(ax, interval, y, model)
    ax.set_yticks(
        range(len(rows)), [f"{model_name(REFERENCE_MODEL)} > {model_name(m)} ({w})" for w, m in rows]
    )
    ax.axvline(0.5, color="gray", linestyle=":", linewidth=1)
    ax.set_xlim(-0.02, 1.02)
    ax.set_xlabel("probability of improvement (final return), 95% stratified-bootstrap interval")
    return _save(plt, fig, path)


def plot_decoy_alpha(results: Results, path: Path) -> Path | None:
    """PEnGUiN's alpha on decoy nodes against alpha on real-objective nodes, one point per seed."""
    objective = results.metrics.get("alpha_on_objectives", {})
    decoy = results.metrics.get("alpha_on_decoys", {})
    keys = [k for k in objective if k in decoy and k[0] in DECOY_CONDITIONS] or [
        k for k in objective if k in decoy
    ]
    if not keys:
        print("no decoy alpha plot: no learned-alpha runs on a condition with decoys")
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(4.8, 4.4))
    markers = ("o", "s", "^", "D")
    for index, key in enumerate(sorted(keys)):
        seeds = sorted(set(objective[key]) & set(decoy[key]))
        ax.scatter(
            [objective[key][s] for s in seeds],
            [decoy[key][s] for s in seeds],
            marker=markers[index % len(markers)],
            color=COLORS.get(key[1], "black"),
            label=f"{key[0]}, {model_name(key[1])} (n={len(seeds)})",
        )
    ax.plot([0, 1], [0, 1], color="gray", linestyle=":", linewidth=1)
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.02)
    ax.set_aspect("equal")
    ax.set_xlabel("alpha on the real objective(s)")
    ax.set_ylabel("alpha on the decoys")
    ax.set_title("Decoy against objective nodes, per seed", fontsize=10)
    ax.legend(fontsize=7)
    return _save(plt, fig, path)


FIGURES = {
    "learning_curves.png": plot_learning_curves,
    "aggregate_iqm.png": plot_aggregate_iqm,
    "performance_profile.png": plot_performance_profile,
    "probability_of_improvement.png": plot_probability_of_improvement,
    "alpha_training.png": plot_alpha_training,
    "alpha_heatmap.png": plot_alpha_heatmap,
    "decoy_alpha.png": plot_decoy_alpha,
    "hand_alpha.png": plot_hand_alpha,
    "asymmetry_sweep.png": plot_asymmetry_sweep,
}


def plot_all(results: Results) -> dict[str, Path | None]:
    """Write every figure that the results have data for; ``name -> path`` (None if skipped)."""
    try:
        _pyplot()
    except ImportError:
        print("matplotlib is not installed (pip install -e '.[plots]'): no figures")
        return dict.fromkeys(FIGURES)
    return {name: plot(results, results.out / name) for name, plot in FIGURES.items()}
