"""Read every finished run of a results folder into tables and the claims check.

Definitions used everywhere (and in ``results.md``):

- **return**: a VecMonitor row is one agent's episode, so a return is the per-agent episode return;
- **learning curve**: the run's agent-steps cut into :data:`N_BINS` equal bins, each point the
  mean return of the episodes that ended in the bin (``curves.csv``);
- **final return**: the mean return of the episodes that ended in the last 10% of the run's
  agent-steps (the last episode if none did);
- **AUC**: the mean of the binned curve, i.e. the area under it divided by the budget (in units
  of return: higher is more sample-efficient);
- **alpha statistics**: ``symmetry_score/{mean,min,max}`` of ``progress.csv`` (the policy
  network's alpha over every node of each rollout); *initial* is the first rollout, *final* the
  mean over the last 10% of rollouts;
- **equivariance error**: :func:`~sb3_penguin.experiments.reproduce.diagnostics.policy_equivariance_error`
  on observations of the trained policy's own env.
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from penguin_envs.mpe.config import default_config, get_variant, make_config
from sb3_penguin.experiments.reproduce.claims import ClaimResult, Stat, check_claims
from sb3_penguin.experiments.reproduce.diagnostics import (
    alpha_grid,
    collect_observations,
    policy_equivariance_error,
    random_action_return,
)
from sb3_penguin.experiments.reproduce.runner import CELL_FILE, is_finished

N_BINS = 20
FINAL_FRACTION = 0.1
#: The (x, y) grid of the alpha heatmap (a little beyond the [-1, 1]^2 where agents start).
HEATMAP_EXTENT = 1.5
HEATMAP_POINTS = 61
SAFETY_CONDITION = "TagSafety-v0"


@dataclass
class RunRecord:
    """A finished run and what aggregation computed from it."""

    path: Path
    condition: str
    model: str
    env_id: str
    policy: str
    seed: int
    env_kwargs: dict[str, Any]
    config: dict[str, Any]
    curve: list[tuple[int, float]] = field(default_factory=list)
    final_return: float = math.nan
    first_return: float = math.nan
    mean_return: float = math.nan
    auc: float = math.nan
    n_episodes: int = 0
    alpha: list[dict[str, float]] = field(default_factory=list)
    equivariance: dict[str, float] = field(default_factory=dict)

    @property
    def agent_steps(self) -> int:
        """Agent-steps the run actually trained for."""
        return int(self.config.get("num_timesteps") or self.config.get("n_timesteps") or 0)

    def alpha_summary(self) -> dict[str, float]:
        """Initial and final mean/min/max alpha (empty for models without a logged alpha)."""
        if not self.alpha:
            return {}
        tail = self.alpha[-max(1, math.ceil(FINAL_FRACTION * len(self.alpha))) :]
        summary = {f"alpha_first_{k}": self.alpha[0][k] for k in ("mean", "min", "max")}
        summary.update(
            {f"alpha_final_{k}": float(np.mean([row[k] for row in tail])) for k in ("mean", "min", "max")}
        )
        return summary


def read_monitor(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Per-agent episode returns of a VecMonitor CSV and the agent-steps consumed when each ended."""
    with path.open() as handle:
        handle.readline()  # VecMonitor's JSON header
        rows = list(csv.DictReader(handle))
    rows.sort(key=lambda row: float(row["t"]))
    returns = np.array([float(row["r"]) for row in rows])
    steps = np.cumsum([int(row["l"]) for row in rows]) if rows else np.zeros(0, dtype=int)
    return steps, returns


def binned_curve(
    steps: np.ndarray, returns: np.ndarray, total: int, n_bins: int = N_BINS
) -> list[tuple[int, float]]:
    """``(bin end, mean return)`` for every bin of ``[0, total]`` in which an episode ended."""
    edges = np.linspace(0, max(total, int(steps[-1]) if steps.size else 1), n_bins + 1)
    points = []
    for low, high in zip(edges[:-1], edges[1:]):
        inside = (steps > low) & (steps <= high)
        if inside.any():
            points.append((int(round(high)), float(returns[inside].mean())))
    return points


def read_alpha(path: Path) -> list[dict[str, float]]:
    """``step, mean, min, max`` per rollout from a run's ``progress.csv`` (graph policies only)."""
    if not path.is_file():
        return []
    rows = []
    with path.open() as handle:
        for row in csv.DictReader(handle):
            if row.get("symmetry_score/mean") not in (None, ""):
                rows.append(
                    {
                        "step": float(row["time/total_timesteps"]),
                        **{k: float(row[f"symmetry_score/{k}"]) for k in ("mean", "min", "max")},
                    }
                )
    return rows


def load_run(run_dir: Path) -> RunRecord:
    """Read one finished run folder (``cell.yml`` if present, else the folder names)."""
    config = yaml.safe_load((run_dir / "config.yml").read_text()) or {}
    cell_path = run_dir / CELL_FILE
    cell = yaml.safe_load(cell_path.read_text()) if cell_path.is_file() else {}
    record = RunRecord(
        path=run_dir,
        condition=cell.get("condition", run_dir.parts[-3]),
        model=cell.get("model", run_dir.parts[-2]),
        env_id=cell.get("env_id", config.get("env_id", run_dir.parts[-3])),
        policy=cell.get("policy", config.get("policy", run_dir.parts[-2])),
        seed=int(cell.get("seed", config.get("seed", 0))),
        # config.yml has what train() used (the YAML's env_kwargs merged with the cell's).
        env_kwargs=dict(config.get("env_kwargs") or cell.get("env_kwargs") or {}),
        config=config,
    )
    if (run_dir / "monitor.csv").is_file():
        steps, returns = read_monitor(run_dir / "monitor.csv")
        if steps.size:
            total = record.agent_steps or int(steps[-1])
            record.curve = binned_curve(steps, returns, total)
            tail = returns[steps > (1.0 - FINAL_FRACTION) * total]
            head = returns[steps <= max(FINAL_FRACTION * total, steps[0])]
            record.final_return = float(tail.mean() if tail.size else returns[-1])
            record.first_return = float(head.mean())
            record.mean_return = float(returns.mean())
            record.auc = float(np.mean([value for _, value in record.curve]))
            record.n_episodes = int(steps.size)
    record.alpha = read_alpha(run_dir / "progress.csv")
    return record


def discover_runs(out: Path) -> list[RunRecord]:
    """Every finished run under ``<out>/runs`` (interrupted and staged runs are not read)."""
    records = []
    for run_dir in sorted((Path(out) / "runs").glob("*/*/*")):
        if run_dir.is_dir() and is_finished(run_dir):
            records.append(load_run(run_dir))
    return records


def _cache_path(out: Path, record: RunRecord, name: str) -> Path:
    return Path(out) / "cache" / record.condition / record.model / f"{record.seed}.{name}.json"


def _cached(out: Path, record: RunRecord, name: str, compute: Any) -> Any:
    # Derived numbers live in <out>/cache, never in the run folders; recomputed if the model is newer.
    path = _cache_path(out, record, name)
    model_time = (record.path / "model.zip").stat().st_mtime
    if path.is_file() and path.stat().st_mtime >= model_time:
        return json.loads(path.read_text())
    value = compute()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(value))
    return value


def _load_model(record: RunRecord) -> Any:
    from stable_baselines3 import PPO

    import sb3_penguin  # noqa: F401 - policy aliases

    return PPO.load(record.path / "model.zip", device="cpu")


def equivariance_of(out: Path, record: RunRecord) -> dict[str, float]:
    """Equivariance error of a trained policy on its env's observations (cached)."""

    def compute() -> dict[str, float]:
        model = _load_model(record)
        observations = collect_observations(model, record.env_id, record.env_kwargs)
        return policy_equivariance_error(model, observations)

    try:
        return _cached(out, record, "equivariance", compute)
    except Exception as error:  # noqa: BLE001 - a diagnostic, reported as missing
        print(f"equivariance error of {record.path} failed: {error!r}")
        return {}


def heatmap_of(out: Path, record: RunRecord) -> list[list[float]]:
    """The trained Equivariance Estimator's alpha for an agent node over the (x, y) grid (cached)."""

    axis = np.linspace(-HEATMAP_EXTENT, HEATMAP_EXTENT, HEATMAP_POINTS)
    return _cached(
        out, record, "heatmap", lambda: alpha_grid(_load_model(record).policy, axis, axis).tolist()
    )


def sweep_points(records: list[RunRecord], env_id: str = "SpreadBias-v0") -> dict[float, str]:
    """``bias -> condition`` for every condition that is ``env_id`` with ``obs_bias = (bias, 0)``.

    Found from the runs' resolved env configs, so ``Spread-v0`` is the bias-0 point.
    """

    reference = default_config(env_id)
    points: dict[float, str] = {}
    for record in records:
        try:
            if get_variant(record.env_id).base != get_variant(env_id).base:
                continue
            config = make_config(record.env_id, **record.env_kwargs)
        except (ValueError, TypeError):
            continue
        bias = tuple(config["obs_bias"])
        same = all(json.dumps(config[k]) == json.dumps(reference[k]) for k in reference if k != "obs_bias")
        if same and bias[1] == 0.0:
            points.setdefault(float(bias[0]), record.condition)
    return dict(sorted(points.items()))


def heatmap_axis() -> np.ndarray:
    """The x (and y) coordinates of the heatmap grid."""
    return np.linspace(-HEATMAP_EXTENT, HEATMAP_EXTENT, HEATMAP_POINTS)


def random_returns(out: Path, records: list[RunRecord]) -> dict[str, float]:
    """Random-action return of every condition (cached in ``<out>/cache/random_actions.json``)."""

    path = Path(out) / "cache" / "random_actions.json"
    cache = json.loads(path.read_text()) if path.is_file() else {}
    for record in records:
        key = json.dumps([record.env_id, record.env_kwargs], sort_keys=True)
        if key not in cache:
            try:
                cache[key] = random_action_return(record.env_id, record.env_kwargs)
            except Exception as error:  # noqa: BLE001 - reference line only
                print(f"random-action return of {record.condition} failed: {error!r}")
                cache[key] = None
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(cache, indent=1))
    return {
        r.condition: cache[json.dumps([r.env_id, r.env_kwargs], sort_keys=True)]
        for r in records
        if cache.get(json.dumps([r.env_id, r.env_kwargs], sort_keys=True)) is not None
    }


@dataclass
class Results:
    """Everything aggregation computed, as used by the plots and ``results.md``."""

    out: Path
    records: list[RunRecord]
    metrics: dict[str, dict[tuple[str, str], dict[int, float]]]
    heatmaps: dict[int, np.ndarray]
    random: dict[str, float]
    claims: list[ClaimResult]

    def cells(self) -> dict[tuple[str, str], list[RunRecord]]:
        """Records grouped by (condition, model)."""
        grouped: dict[tuple[str, str], list[RunRecord]] = defaultdict(list)
        for record in self.records:
            grouped[(record.condition, record.model)].append(record)
        return dict(grouped)

    def stat(self, metric: str, condition: str, model: str) -> Stat:
        """Mean ± s.e. over seeds of one metric of one cell."""
        return Stat.of(list(self.metrics.get(metric, {}).get((condition, model), {}).values()))


def _metrics(
    records: list[RunRecord], heatmaps: dict[int, np.ndarray]
) -> dict[str, dict[tuple[str, str], dict[int, float]]]:
    metrics: dict[str, dict[tuple[str, str], dict[int, float]]] = defaultdict(lambda: defaultdict(dict))
    for r in records:
        key = (r.condition, r.model)
        for name, value in (("final_return", r.final_return), ("auc", r.auc)):
            if np.isfinite(value):
                metrics[name][key][r.seed] = value
        for name, value in r.alpha_summary().items():
            metrics[name][key][r.seed] = value
        if r.equivariance.get("error") is not None:
            metrics["equivariance_error"][key][r.seed] = r.equivariance["error"]
            metrics["relative_equivariance_error"][key][r.seed] = r.equivariance["relative_error"]
    axis = heatmap_axis()
    inside = (axis[None, :] > 0) & (axis[:, None] > 0)  # rows are y, columns are x
    for seed, grid in heatmaps.items():
        metrics["heat_inside"][(SAFETY_CONDITION, "penguin")][seed] = float(grid[inside].mean())
        metrics["heat_outside"][(SAFETY_CONDITION, "penguin")][seed] = float(grid[~inside].mean())
    return {name: {k: dict(v) for k, v in table.items()} for name, table in metrics.items()}


def _write_csv(path: Path, header: list[str], rows: list[dict[str, Any]]) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, header, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def write_tables(results: Results) -> None:
    """``curves.csv``, ``alpha.csv``, ``runs.csv``, ``summary.csv``, ``alpha_heatmap.csv``, ``claims.json``."""
    out = results.out
    curves, alphas, runs = [], [], []
    for r in results.records:
        base = {
            "condition": r.condition,
            "env": r.env_id,
            "model": r.model,
            "policy": r.policy,
            "seed": r.seed,
        }
        curves += [{**base, "step": step, "return": value} for step, value in r.curve]
        alphas += [
            {
                **base,
                "step": int(a["step"]),
                "alpha_mean": a["mean"],
                "alpha_min": a["min"],
                "alpha_max": a["max"],
            }
            for a in r.alpha
        ]
        runs.append(
            {
                **base,
                "agent_steps": r.agent_steps,
                "episodes": r.n_episodes,
                "final_return": r.final_return,
                "auc": r.auc,
                "equivariance_error": r.equivariance.get("error"),
                "relative_equivariance_error": r.equivariance.get("relative_error"),
                **r.alpha_summary(),
                "git_commit": r.config.get("versions", {}).get("git_commit"),
                "run_dir": str(r.path.relative_to(out)),
            }
        )
    base_cols = ["condition", "env", "model", "policy", "seed"]
    _write_csv(out / "curves.csv", [*base_cols, "step", "return"], curves)
    _write_csv(out / "alpha.csv", [*base_cols, "step", "alpha_mean", "alpha_min", "alpha_max"], alphas)
    alpha_cols = [f"alpha_{when}_{k}" for when in ("first", "final") for k in ("mean", "min", "max")]
    run_cols = [*base_cols, "agent_steps", "episodes", "final_return", "auc", "equivariance_error"]
    _write_csv(
        out / "runs.csv",
        [*run_cols, "relative_equivariance_error", *alpha_cols, "git_commit", "run_dir"],
        runs,
    )
    summary = []
    for (condition, model), records in sorted(results.cells().items()):
        row: dict[str, Any] = {"condition": condition, "model": model, "seeds": len(records)}
        for metric in ("final_return", "auc", "equivariance_error", "alpha_final_mean", "alpha_final_min"):
            stat = results.stat(metric, condition, model)
            row[f"{metric}_mean"], row[f"{metric}_se"] = stat.mean, stat.se
        summary.append(row)
    metric_cols = [
        f"{m}_{s}"
        for m in ("final_return", "auc", "equivariance_error", "alpha_final_mean", "alpha_final_min")
        for s in ("mean", "se")
    ]
    _write_csv(out / "summary.csv", ["condition", "model", "seeds", *metric_cols], summary)
    axis = heatmap_axis()
    heat_rows = [
        {"seed": seed, "x": float(x), "y": float(y), "alpha": float(grid[iy, ix])}
        for seed, grid in sorted(results.heatmaps.items())
        for iy, y in enumerate(axis)
        for ix, x in enumerate(axis)
    ]
    _write_csv(out / "alpha_heatmap.csv", ["seed", "x", "y", "alpha"], heat_rows)
    (out / "claims.json").write_text(
        json.dumps(
            [
                {
                    "key": c.key,
                    "claim": c.claim,
                    "test": c.test,
                    "verdict": c.verdict,
                    "comparisons": [comparison.text() for comparison in c.comparisons],
                    "missing": c.missing,
                }
                for c in results.claims
            ],
            indent=2,
        )
    )


def collect(out: Path, diagnostics: bool = True) -> Results:
    """Read and compute everything (without writing): runs, metrics, heatmaps, claims."""
    out = Path(out)
    records = discover_runs(out)
    heatmaps: dict[int, np.ndarray] = {}
    if diagnostics:
        for record in records:
            record.equivariance = equivariance_of(out, record)
            if record.condition == SAFETY_CONDITION and record.model == "penguin":
                heatmaps[record.seed] = np.asarray(heatmap_of(out, record))
    metrics = _metrics(records, heatmaps)
    randoms = random_returns(out, records) if diagnostics else {}
    return Results(out, records, metrics, heatmaps, randoms, check_claims(metrics))
