"""The figures of the paper (and two beyond it) from aggregated :class:`~sb3_penguin.experiments.reproduce.aggregation.Results`.

Every function writes one PNG and returns its path, or None (with the reason printed) when the
results folder has no runs for it.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from sb3_penguin.experiments.reproduce.aggregation import (
    HEATMAP_EXTENT,
    SAFETY_CONDITION,
    Results,
    RunRecord,
    heatmap_axis,
    sweep_points,
)
from sb3_penguin.experiments.reproduce.claims import Stat, model_name
from sb3_penguin.experiments.reproduce.presets import HAND_ALPHA_MODEL

#: The paper's figure: one row per scenario, one column per asymmetry.
LAYOUT: tuple[tuple[str, ...], ...] = (
    ("Spread-v0", "SpreadBias-v0", "SpreadSafety-v0", "SpreadDecoy-v0"),
    ("Tag-v0", "TagBias-v0", "TagSafety-v0", "TagDecoy-v0"),
    ("Racetrack-v0", "Roundabout-v0"),
)
MODEL_ORDER = ("penguin", "e2gn2", "egnn", "gnn", "mlp", HAND_ALPHA_MODEL, "blend", "rpp")
COLORS = {
    "penguin": "tab:red",
    "e2gn2": "tab:blue",
    "egnn": "tab:green",
    "gnn": "tab:orange",
    "mlp": "tab:gray",
    HAND_ALPHA_MODEL: "tab:purple",
    "blend": "tab:brown",
    "rpp": "tab:olive",
}
ALPHA_CONDITIONS = ("Tag-v0", "TagSafety-v0", "TagDecoy-v0")


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def mean_curve(records: list[RunRecord]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps, mean and standard error across seeds of binned learning curves."""
    by_step: dict[int, list[float]] = defaultdict(list)
    for record in records:
        for step, value in record.curve:
            by_step[step].append(value)
    steps = np.array(sorted(by_step))
    stats = [Stat.of(by_step[s]) for s in steps]
    mean = np.array([s.mean for s in stats])
    se = np.array([s.se if np.isfinite(s.se) else 0.0 for s in stats])
    return steps, mean, se


def _band(
    ax: Any, x: np.ndarray, mean: np.ndarray, se: np.ndarray, label: str, color: str, **kwargs: Any
) -> None:
    ax.plot(x, mean, label=label, color=color, marker="o" if len(x) < 4 else None, **kwargs)
    ax.fill_between(x, mean - se, mean + se, color=color, alpha=0.2, linewidth=0)


def plot_learning_curves(results: Results, path: Path) -> Path | None:
    """One panel per condition, mean ± s.e. across seeds, laid out as the paper's figures."""
    cells = results.cells()
    conditions = {c for c, _ in cells}
    rows = [tuple(c for c in row if c in conditions) for row in LAYOUT]
    known = {c for row in LAYOUT for c in row}
    # Sweep-only conditions (SpreadBias-v0_bias0.1...) have their own figure.
    extra = tuple(sorted(c for c in conditions if c not in known and "_bias" not in c))
    rows = [row for row in rows if row] + ([extra] if extra else [])
    if not rows:
        print("no learning curves: no finished runs")
        return None
    plt = _pyplot()
    n_cols = max(len(row) for row in rows)
    fig, axes = plt.subplots(
        len(rows), n_cols, figsize=(max(4.2 * n_cols, 7.0), 3.3 * len(rows)), squeeze=False
    )
    for r, row in enumerate(rows):
        for c in range(n_cols):
            ax = axes[r][c]
            if c >= len(row):
                ax.axis("off")
                continue
            condition = row[c]
            for model in MODEL_ORDER:
                if model == HAND_ALPHA_MODEL or (condition, model) not in cells:
                    continue
                records = cells[(condition, model)]
                x, mean, se = mean_curve(records)
                _band(ax, x, mean, se, f"{model_name(model)} (n={len(records)})", COLORS[model])
            if condition in results.random:
                ax.axhline(
                    results.random[condition], color="black", linestyle=":", linewidth=1, label="random"
                )
            ax.set_title(condition)
            ax.set_xlabel("agent-steps")
            ax.set_ylabel("episode return per agent")
            ax.legend(fontsize=7)
    fig.suptitle("Learning curves: mean ± standard error across seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _mean_alpha(records: list[RunRecord]) -> dict[str, np.ndarray]:
    by_step: dict[float, list[dict[str, float]]] = defaultdict(list)
    for record in records:
        for row in record.alpha:
            by_step[row["step"]].append(row)
    steps = np.array(sorted(by_step))
    out = {"step": steps}
    for key in ("mean", "min", "max"):
        out[key] = np.array([np.mean([row[key] for row in by_step[s]]) for s in steps])
    return out


def plot_alpha_training(results: Results, path: Path) -> Path | None:
    """PEnGUiN's alpha (mean, min, max over the rollout's nodes, averaged over seeds) on Tag None/Safety/Decoy."""
    cells = results.cells()
    present = [c for c in ALPHA_CONDITIONS if any(r.alpha for r in cells.get((c, "penguin"), []))]
    if not present:
        print("no alpha-over-training plot: no PEnGUiN runs on Tag-v0, TagSafety-v0 or TagDecoy-v0")
        return None
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(present), figsize=(max(4.2 * len(present), 7.0), 3.3), squeeze=False)
    for ax, condition in zip(axes[0], present):
        records = cells[(condition, "penguin")]
        alpha = _mean_alpha(records)
        marker = "o" if len(alpha["step"]) < 4 else None
        for key, style in (("max", "--"), ("mean", "-"), ("min", ":")):
            ax.plot(alpha["step"], alpha[key], style, color="tab:red", marker=marker, label=key)
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(f"{condition} (n={len(records)})")
        ax.set_xlabel("agent-steps")
        ax.set_ylabel("alpha")
        ax.legend(fontsize=7)
    fig.suptitle("PEnGUiN's symmetry score alpha over training, averaged over seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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
    panels += [(f"learned, seed {s}", results.heatmaps[s]) for s in seeds[:3]] if len(seeds) > 1 else []
    panels.append(("hand-designed alpha", hand))
    fig, axes = plt.subplots(
        1, len(panels), figsize=(3.3 * len(panels) + 1.0, 3.4), squeeze=False, layout="constrained"
    )
    image = None
    for ax, (title, grid) in zip(axes[0], panels):
        extent = (-HEATMAP_EXTENT, HEATMAP_EXTENT, -HEATMAP_EXTENT, HEATMAP_EXTENT)
        image = ax.imshow(grid, origin="lower", extent=extent, cmap="RdBu", vmin=0.0, vmax=1.0)
        # The region's two inner edges (the other two are the plot's border).
        ax.plot([0, 0, HEATMAP_EXTENT], [HEATMAP_EXTENT, 0, 0], "k--", linewidth=1.5)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("x")
        ax.set_ylabel("y")
    fig.colorbar(image, ax=list(axes[0]), label="alpha (red: less equivariant)")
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
    for model in (HAND_ALPHA_MODEL, "penguin", "e2gn2", "gnn"):
        records = cells.get((SAFETY_CONDITION, model))
        if not records:
            continue
        x, mean, se = mean_curve(records)
        main = model in (HAND_ALPHA_MODEL, "penguin")
        _band(
            left,
            x,
            mean,
            se,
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
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_asymmetry_sweep(results: Results, path: Path) -> Path | None:
    """Final return of PEnGUiN and E2GN2, and PEnGUiN's mean alpha, against the observation bias."""

    points = sweep_points(results.records)
    if len(points) < 2:
        print("no asymmetry sweep plot: fewer than two SpreadBias-v0 bias values were run")
        return None
    plt = _pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(9.5, 3.5))
    biases = np.array(list(points))
    for model in ("penguin", "e2gn2", "egnn", "gnn"):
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
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


FIGURES = {
    "learning_curves.png": plot_learning_curves,
    "alpha_training.png": plot_alpha_training,
    "alpha_heatmap.png": plot_alpha_heatmap,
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
