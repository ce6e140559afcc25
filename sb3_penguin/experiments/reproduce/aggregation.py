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
  on observations of the trained policy's own env;
- **decoy alpha**: the trained policy's alpha on the decoy nodes and on the real-objective nodes
  of those observations (:func:`~sb3_penguin.experiments.reproduce.diagnostics.role_alpha`).
- **diverged value network**: an update's PPO value loss above :data:`DIVERGED_RATIO` times the mean
  squared return of the episodes of the rollout it trained on (:func:`value_loss_ratios`).

Everything that needs a trained model (:func:`~sb3_penguin.experiments.reproduce.diagnostics.run_diagnostics`)
is cached in ``<out>/cache/`` (recomputed when the model is newer, when
:data:`~sb3_penguin.experiments.reproduce.diagnostics.DIAGNOSTICS_VERSION` changed, or with
``refresh``); a run whose model was removed keeps its diagnostics in its
:data:`~sb3_penguin.experiments.reproduce.runner.MODEL_RECORD`. What aggregation reads from each
run is written to ``<out>/records.jsonl.gz`` (:mod:`~sb3_penguin.experiments.reproduce.records`);
a recorded run whose folder is gone (its raw logs left the tree) is read from its record. The
statistics (:mod:`~sb3_penguin.experiments.reproduce.statistics`) are computed from the runs
every time, never cached.
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from penguin_envs.families import HIGHWAY_IDS, MPE_IDS
from penguin_envs.mpe.config import default_config, get_variant, make_config
from sb3_penguin.callbacks import ALPHA_SHARES
from sb3_penguin.experiments.reproduce import records as run_records
from sb3_penguin.experiments.reproduce import statistics
from sb3_penguin.experiments.reproduce.claims import ClaimResult, Stat, check_claims, improvement_matrices
from sb3_penguin.experiments.reproduce.diagnostics import (
    DIAGNOSTICS_VERSION,
    HEATMAP_EXTENT,
    HEATMAP_POINTS,
    SAFETY_CONDITION,
    heatmap_axis,
    random_action_return,
    run_diagnostics,
)
from sb3_penguin.experiments.reproduce.presets import HAND_ALPHA_MODEL
from sb3_penguin.experiments.reproduce.runner import CELL_FILE, MODEL_RECORD, is_finished
from sb3_penguin.experiments.reproduce.statistics import Descriptive, Interval

__all__ = ["HEATMAP_EXTENT", "HEATMAP_POINTS", "SAFETY_CONDITION", "heatmap_axis"]

N_BINS = 20
FINAL_FRACTION = 0.1
#: The suites over which the statistics aggregate conditions: each model's returns, normalised per
#: condition, over the conditions of a suite it has runs on.
SUITES: dict[str, tuple[str, ...]] = {"MPE": MPE_IDS, "highway": HIGHWAY_IDS}
#: The model whose probability of improvement over every other model is computed.
REFERENCE_MODEL = "penguin"
#: The metric whose share of runs below random actions is reported: a final return below random
#: is a failed run, while an AUC below it can be a run that learned late.
FAILURE_METRIC = "final_return"
#: Points of the performance profiles' tau axis.
PROFILE_POINTS = 81
#: A run's value network *diverged* when an update's PPO value loss was more than this many times
#: the mean squared episode return of the rollout it trained on (:func:`value_loss_ratios`): the RMS
#: error of its values more than 10 times the RMS return, values that no episode reaches. A fresh
#: value network predicts about 0, so its ratio is about 1 or below; a runaway value network
#: bootstraps its own targets and its ratio grows without bound. The reference is the returns of
#: the same rollout, not the first update's loss, so sparse rewards (Tag's first rollouts return
#: about 0) do not make ordinary growth look like a divergence. On the 289 runs of
#: ``results/medium`` a run's largest ratio is either at most 60 or at least 112 (17 runs).
DIVERGED_RATIO = 100.0
#: The smallest mean squared return a ratio is taken against: a return scale of 1, so that a
#: rollout whose episodes all returned 0 does not divide by 0.
RETURN_SCALE_FLOOR = 1.0
#: An update *stalled* when the policy did not move: SB3's ``train/approx_kl`` below this.
STALLED_KL = 1e-6
#: An update *jumped* when it moved the policy far: ``train/approx_kl`` above this (PPO's usual
#: updates stay near 0.01).
JUMP_KL = 0.1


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
    cell: dict[str, Any] = field(default_factory=dict)
    curve: list[tuple[int, float]] = field(default_factory=list)
    final_return: float = math.nan
    first_return: float = math.nan
    mean_return: float = math.nan
    auc: float = math.nan
    n_episodes: int = 0
    alpha: list[dict[str, float]] = field(default_factory=list)
    health: dict[str, float] = field(default_factory=dict)
    diagnostics: dict[str, Any] = field(default_factory=dict)
    #: ``file``, ``sha256`` and ``bytes`` of the trained model, as its record states (empty for a
    #: run read from its folder).
    recorded_model: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_record(cls, row: Mapping[str, Any], out: Path) -> RunRecord:
        """The run of a record of ``<out>/records.jsonl.gz``
        (:func:`~sb3_penguin.experiments.reproduce.records.to_record`); its ``path`` is where its
        run folder is, or would be: it need not exist."""
        returns = row.get("returns") or {}

        def number(value: Any) -> float:
            return math.nan if value is None else float(value)

        return cls(
            path=Path(out) / row["run_dir"],
            condition=row["condition"],
            model=row["model"],
            env_id=row["env_id"],
            policy=row["policy"],
            seed=int(row["seed"]),
            env_kwargs=dict(row.get("env_kwargs") or {}),
            config=dict(row.get("config") or {}),
            cell=dict(row.get("cell") or {}),
            curve=[(int(step), float(value)) for step, value in row.get("curve") or []],
            final_return=number(returns.get("final")),
            first_return=number(returns.get("first")),
            mean_return=number(returns.get("mean")),
            auc=number(returns.get("auc")),
            n_episodes=int(returns.get("episodes") or 0),
            alpha=[dict(a) for a in row.get("alpha") or []],
            health=dict(row.get("health") or {}),
            diagnostics=dict(row.get("diagnostics") or {}),
            recorded_model=dict(row.get("trained_model") or {}),
        )

    @property
    def equivariance(self) -> dict[str, float]:
        """Equivariance error of the trained policy (empty if not computed)."""
        return self.diagnostics.get("equivariance") or {}

    @property
    def model_kept(self) -> bool:
        """Whether the run folder still holds ``model.zip`` (else its :data:`MODEL_RECORD`, or no
        folder at all: a run read from its record)."""
        return (self.path / "model.zip").is_file()

    @property
    def model_file(self) -> str:
        """What the run folder holds of the trained model: ``model.zip`` or :data:`MODEL_RECORD`
        (for a run read from its record: what its folder held when the record was written)."""
        if self.path.is_dir():
            return "model.zip" if self.model_kept else MODEL_RECORD
        return str(self.recorded_model.get("file") or MODEL_RECORD)

    def model_identity(self) -> dict[str, Any]:
        """``file``, ``sha256`` and ``bytes`` of the trained model: hashed from ``model.zip``, read
        from the :data:`MODEL_RECORD` that replaced it, else as recorded."""
        model_path = self.path / "model.zip"
        if model_path.is_file():
            return {
                "file": "model.zip",
                "sha256": run_records.sha256_of(model_path),
                "bytes": model_path.stat().st_size,
            }
        record_path = self.path / MODEL_RECORD
        if record_path.is_file():
            kept = json.loads(record_path.read_text())
            return {
                "file": MODEL_RECORD,
                "sha256": kept.get("model_sha256"),
                "bytes": kept.get("model_bytes"),
            }
        return dict(self.recorded_model)

    @property
    def agent_steps(self) -> int:
        """Agent-steps the run actually trained for."""
        return int(self.config.get("num_timesteps") or self.config.get("n_timesteps") or 0)

    def alpha_summary(self) -> dict[str, float]:
        """Initial and final mean/min/max alpha, and the shares of :data:`~sb3_penguin.callbacks.ALPHA_SHARES`
        where every rollout logged them (empty for models without a logged alpha)."""
        if not self.alpha:
            return {}
        tail = self.alpha[-max(1, math.ceil(FINAL_FRACTION * len(self.alpha))) :]
        keys = ("mean", "min", "max", *(k for k in ALPHA_SHARES if all(k in row for row in self.alpha)))
        summary = {f"alpha_first_{k}": self.alpha[0][k] for k in keys}
        summary.update({f"alpha_final_{k}": float(np.mean([row[k] for row in tail])) for k in keys})
        return summary


def read_monitor(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The agent-steps consumed when each episode of a VecMonitor CSV ended and the per-agent
    episode returns (empty arrays without the file)."""
    if not path.is_file():
        return np.zeros(0, dtype=int), np.zeros(0)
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
    """``step, mean, min, max`` per rollout from a run's ``progress.csv`` (graph policies only), and
    the shares of :data:`~sb3_penguin.callbacks.ALPHA_SHARES` where it logged them."""
    if not path.is_file():
        return []
    rows = []
    with path.open() as handle:
        for row in csv.DictReader(handle):
            if row.get("symmetry_score/mean") not in (None, ""):
                entry = {
                    "step": float(row["time/total_timesteps"]),
                    **{k: float(row[f"symmetry_score/{k}"]) for k in ("mean", "min", "max")},
                }
                # runs trained before the shares were logged have none
                entry |= {
                    k: float(row[f"symmetry_score/{k}"])
                    for k in ALPHA_SHARES
                    if row.get(f"symmetry_score/{k}")
                }
                rows.append(entry)
    return rows


#: The ``progress.csv`` columns that training health reads, by :func:`read_progress`'s keys.
PROGRESS_COLUMNS = {
    "timesteps": "time/total_timesteps",
    "elapsed": "time/time_elapsed",
    "value_losses": "train/value_loss",
    "approx_kls": "train/approx_kl",
}


def read_progress(path: Path) -> dict[str, np.ndarray]:
    """The :data:`PROGRESS_COLUMNS` of a run's ``progress.csv``, one value per row (NaN where a row
    has none; empty arrays without the file)."""
    columns: dict[str, list[float]] = {key: [] for key in PROGRESS_COLUMNS}
    if path.is_file():
        with path.open() as handle:
            for row in csv.DictReader(handle):
                for key, column in PROGRESS_COLUMNS.items():
                    value = row.get(column)
                    columns[key].append(math.nan if value in (None, "") else float(value))
    return {key: np.asarray(values, dtype=float) for key, values in columns.items()}


def update_rollouts(timesteps: np.ndarray) -> np.ndarray:
    """The agent-steps ``(start, end]`` of the rollout that the update logged in each ``progress.csv``
    row trained on.

    SB3's ``learn`` dumps a row once it has collected a rollout and before it trains on it, so a
    row's ``train/`` values are those of the update on the previous row's rollout: with
    ``time/total_timesteps`` ``t`` in the row and ``t_prev`` in the row before, the rollout
    ``(t_prev - (t - t_prev), t_prev]``. The row that training dumps after its last update has no
    ``t``; its rollout ends at ``t_prev`` and is as long as the one before it.

    :param timesteps: ``time/total_timesteps`` of each row (NaN in a row without it).
    :return: ``(rows, 2)`` array of ``start, end``; NaN in the first row (no update before it).
    """
    t = np.asarray(timesteps, dtype=float)
    rollouts = np.full((t.size, 2), np.nan)
    if t.size < 2:
        return rollouts
    ends = t[:-1]
    before = np.concatenate(([0.0], t[:-2]))
    lengths = np.where(np.isnan(t[1:]), ends - before, t[1:] - ends)
    rollouts[1:, 0] = ends - lengths
    rollouts[1:, 1] = ends
    return rollouts


def value_loss_ratios(
    value_losses: np.ndarray, timesteps: np.ndarray, episode_steps: np.ndarray, episode_returns: np.ndarray
) -> np.ndarray:
    """Each update's PPO value loss over the mean squared return ``G^2`` of the episodes that ended
    in the rollout it trained on (:func:`update_rollouts`), that mean at least
    :data:`RETURN_SCALE_FLOOR`. :func:`value_network_diverged` compares it with
    :data:`DIVERGED_RATIO`.

    :param value_losses: ``train/value_loss`` of each ``progress.csv`` row (NaN in a row without it).
    :param timesteps: ``time/total_timesteps`` of the same rows (NaN in a row without it).
    :param episode_steps: agent-steps consumed when each episode ended, ascending (:func:`read_monitor`).
    :param episode_returns: the return of each of those episodes.
    :return: one ratio per update (per row with a value loss); NaN where no episode ended in the
        rollout (no return to compare with).
    """
    losses = np.asarray(value_losses, dtype=float)
    logged = ~np.isnan(losses)
    rollouts = update_rollouts(timesteps)[logged]
    steps = np.asarray(episode_steps, dtype=float)
    squares = np.concatenate(([0.0], np.cumsum(np.square(np.asarray(episode_returns, dtype=float)))))
    # Episodes ending in (start, end]: indices [first, last) of the ascending end steps.
    first = np.searchsorted(steps, rollouts[:, 0], side="right")
    last = np.searchsorted(steps, rollouts[:, 1], side="right")
    count = last - first
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_square = (squares[last] - squares[first]) / count
    reference = np.where(count > 0, np.maximum(mean_square, RETURN_SCALE_FLOOR), np.nan)
    return losses[logged] / reference


def training_health(
    timesteps: np.ndarray,
    value_losses: np.ndarray,
    approx_kls: np.ndarray,
    episode_steps: np.ndarray,
    episode_returns: np.ndarray,
    elapsed: np.ndarray | None = None,
) -> dict[str, float]:
    """Training health of a run from its logged columns and its episodes: the PPO value loss of the
    first and the last update and its largest, the largest and the last of
    :func:`value_loss_ratios` (which :func:`value_network_diverged` reads), the fraction of updates
    after which the policy had not moved (``approx_kl`` below :data:`STALLED_KL`), the number of
    updates that moved it far (above :data:`JUMP_KL`), the largest ``approx_kl``, and, where logged,
    ``training_seconds``: SB3's last ``time/time_elapsed`` (from the start of ``learn`` to the last
    rollout, start-up and saving excluded).

    :param timesteps: ``time/total_timesteps`` of each ``progress.csv`` row (NaN in a row without it).
    :param value_losses: ``train/value_loss`` of the same rows.
    :param approx_kls: ``train/approx_kl`` of the same rows.
    :param episode_steps: agent-steps consumed when each episode ended, ascending (:func:`read_monitor`).
    :param episode_returns: the return of each of those episodes.
    :param elapsed: ``time/time_elapsed`` of the rows, if logged.
    :return: empty when no update was logged.
    """
    losses = np.asarray(value_losses, dtype=float)
    kls = np.asarray(approx_kls, dtype=float)
    kls = kls[~np.isnan(kls)]
    if not np.any(~np.isnan(losses)) or not kls.size:
        return {}
    ratios = value_loss_ratios(losses, timesteps, episode_steps, episode_returns)
    judged = ratios[~np.isnan(ratios)]
    seconds = np.asarray(elapsed if elapsed is not None else [], dtype=float)
    seconds = seconds[~np.isnan(seconds)]
    logged = losses[~np.isnan(losses)]
    return {
        **({"training_seconds": float(seconds[-1])} if seconds.size else {}),
        "first_value_loss": float(logged[0]),
        "final_value_loss": float(logged[-1]),
        "max_value_loss": float(logged.max()),
        "max_value_ratio": float(judged.max()) if judged.size else math.nan,
        "final_value_ratio": float(ratios[-1]),
        "stalled_fraction": float(np.mean(np.abs(kls) < STALLED_KL)),
        "jumps": int(np.sum(kls > JUMP_KL)),
        "max_approx_kl": float(kls.max()),
        "updates": int(kls.size),
    }


def read_health(path: Path, monitor: Path | None = None) -> dict[str, float]:
    """:func:`training_health` of a run's ``progress.csv`` and the episodes of its ``monitor.csv``.

    :param path: the ``progress.csv``.
    :param monitor: the VecMonitor CSV (default: ``monitor.csv`` beside ``path``); without it no
        ratio can be judged (NaN).
    :return: empty when the file has no ``train/`` columns (no update was logged).
    """
    steps, returns = read_monitor(path.with_name("monitor.csv") if monitor is None else monitor)
    return training_health(**read_progress(path), episode_steps=steps, episode_returns=returns)


def collapsed(final_return: float, median: float, random: float) -> bool:
    """Whether a run collapsed: its final return is below ``random + 0.5 (median - random)``, less
    than halfway from random actions (``random``) to its cell's median final return (``median``).

    On the medium grid the sorted scores have a natural gap there (the runs below it reach 0.41 of
    the normalised return at most, the next is 0.61).
    """
    return final_return < random + 0.5 * (median - random)


def value_network_diverged(health: dict[str, float], at_end: bool = False) -> bool:
    """Whether a run's value loss was ever (or, with ``at_end``, at its last update) more than
    :data:`DIVERGED_RATIO` times the mean squared episode return of the rollout it trained on,
    from :func:`read_health`."""
    ratio = health["final_value_ratio"] if at_end else health["max_value_ratio"]
    return bool(ratio > DIVERGED_RATIO)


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
        cell=dict(cell or {}),
    )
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
    record.health = training_health(
        **read_progress(run_dir / "progress.csv"), episode_steps=steps, episode_returns=returns
    )
    return record


def discover_runs(out: Path, recorded: bool = True) -> list[RunRecord]:
    """Every finished run under ``<out>/runs`` (interrupted and staged runs are not read) and,
    with ``recorded``, every run of ``<out>/records.jsonl.gz`` whose folder is not there, in the
    order of their run folders.

    A finished run folder that is there is read from its files, never from its record.
    """
    records = []
    for run_dir in sorted((Path(out) / "runs").glob("*/*/*")):
        if run_dir.is_dir() and is_finished(run_dir):
            records.append(load_run(run_dir))
    if recorded:
        present = {(r.condition, r.model, r.seed) for r in records}
        for key, row in run_records.recorded(out).items():
            if key not in present:
                records.append(RunRecord.from_record(row, Path(out)))
    return sorted(records, key=lambda r: r.path)


def _cache_path(out: Path, record: RunRecord) -> Path:
    return Path(out) / "cache" / record.condition / record.model / f"{record.seed}.diagnostics.json"


def diagnostics_of(out: Path, record: RunRecord, refresh: bool = False) -> dict[str, Any]:
    """Every diagnostic of a run that needs its model (:func:`~sb3_penguin.experiments.reproduce.diagnostics.run_diagnostics`).

    With the model: from ``<out>/cache/`` unless the model is newer, the cache is of another
    :data:`~sb3_penguin.experiments.reproduce.diagnostics.DIAGNOSTICS_VERSION`, or ``refresh``.
    Without it (removed): what its :data:`MODEL_RECORD` holds, if of this version.
    A failure is printed and the run has no diagnostics.
    """
    model_path = record.path / "model.zip"
    if not record.path.is_dir():  # a run read from its record: what the record holds
        kept = record.diagnostics
        if kept and kept.get("version") != DIAGNOSTICS_VERSION:
            print(
                f"{record.path}: recorded diagnostics of version {kept.get('version')}, not "
                f"{DIAGNOSTICS_VERSION}: none for this run"
            )
            return {}
        return kept
    if not model_path.is_file():
        record_path = record.path / MODEL_RECORD
        kept = json.loads(record_path.read_text()).get("diagnostics", {}) if record_path.is_file() else {}
        if kept.get("version") != DIAGNOSTICS_VERSION:
            print(
                f"{record.path}: model removed and its recorded diagnostics are of version "
                f"{kept.get('version')}, not {DIAGNOSTICS_VERSION}: none for this run"
            )
            return {}
        return kept
    path = _cache_path(out, record)
    if not refresh and path.is_file() and path.stat().st_mtime >= model_path.stat().st_mtime:
        cached = json.loads(path.read_text())
        if cached.get("version") == DIAGNOSTICS_VERSION:
            return cached
    try:
        value = run_diagnostics(model_path, record.condition, record.env_id, record.env_kwargs)
    except Exception as error:  # noqa: BLE001 - a diagnostic, reported as missing
        print(f"diagnostics of {record.path} failed: {error!r}")
        return {}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(value))
    return value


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


def random_key(env_id: str, env_kwargs: dict[str, Any]) -> str:
    """The key of an env's random-action return (in the cache, and to match the records)."""
    return json.dumps([env_id, env_kwargs], sort_keys=True)


def random_returns(
    out: Path, records: list[RunRecord], refresh: bool = False, known: dict[str, float] | None = None
) -> dict[str, float]:
    """Random-action return of every condition (cached in ``<out>/cache/random_actions.json``,
    keyed by env ID and keyword arguments; recomputed with ``refresh``).

    :param known: returns already known, by :func:`random_key` (those that ``records.jsonl.gz``
        holds): taken before the cache and before computing, unless ``refresh``.
    """

    path = Path(out) / "cache" / "random_actions.json"
    cache = json.loads(path.read_text()) if path.is_file() and not refresh else {}
    if not refresh:
        cache.update(known or {})
    for record in records:
        key = random_key(record.env_id, record.env_kwargs)
        if key not in cache:
            try:
                cache[key] = random_action_return(record.env_id, record.env_kwargs)
            except Exception as error:  # noqa: BLE001 - reference line only
                print(f"random-action return of {record.condition} failed: {error!r}")
                cache[key] = None
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(cache, indent=1))
    return {
        r.condition: cache[random_key(r.env_id, r.env_kwargs)]
        for r in records
        if cache.get(random_key(r.env_id, r.env_kwargs)) is not None
    }


@dataclass
class Summary:
    """The rliable statistics of a results folder (see :mod:`~sb3_penguin.experiments.reproduce.statistics`).

    :param normalisers: ``{condition: {"low", "high", "low_is"}}`` (:func:`~sb3_penguin.experiments.reproduce.statistics.normalisers`).
    :param cells: ``{metric: {(condition, model): IQM interval}}`` of the raw returns.
    :param cell_scores: ``{metric: {(condition, model): mean, median, share below}}`` of the same
        returns; the share (of :data:`FAILURE_METRIC` only) is of the seeds below the condition's
        random-action return.
    :param suites: ``{suite: conditions}`` that the aggregates use.
    :param aggregate: ``{metric: {(suite, model): IQM interval}}`` of the normalised returns over a
        suite's conditions.
    :param aggregate_scores: ``{metric: {(suite, model): mean, median, share below}}`` of the same
        runs x conditions; the share (of :data:`FAILURE_METRIC` only) is of the scores below 0, the
        normaliser's ``low``.
    :param improvement: ``{(suite or condition, model): P(reference model > model)}`` of the final return.
    :param profiles: ``{suite: {"taus": [...], model: (profile, low, high)}}`` of the normalised final return.
    :param notes: what was left out, and why.
    """

    normalisers: dict[str, dict[str, Any]] = field(default_factory=dict)
    cells: dict[str, dict[tuple[str, str], Interval]] = field(default_factory=dict)
    cell_scores: dict[str, dict[tuple[str, str], Descriptive]] = field(default_factory=dict)
    suites: dict[str, list[str]] = field(default_factory=dict)
    aggregate: dict[str, dict[tuple[str, str], Interval]] = field(default_factory=dict)
    aggregate_scores: dict[str, dict[tuple[str, str], Descriptive]] = field(default_factory=dict)
    improvement: dict[tuple[str, str], Interval] = field(default_factory=dict)
    profiles: dict[str, dict[str, Any]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """Plain data (``statistics.json``)."""
        return {
            "method": {
                "point_estimate": "IQM (rliable.metrics.aggregate_iqm)",
                "interval": f"{statistics.CONFIDENCE:.0%} stratified bootstrap (rliable.library.get_interval_estimates, "
                f"percentile), {statistics.BOOTSTRAP_REPS} replications, numpy RandomState({statistics.BOOTSTRAP_SEED})",
                "normalisation": "(return - low) / (high - low) per condition; high: best cell's mean final return; "
                "low: random-action return (else the worst cell's mean)",
                "descriptive": "mean and median of the scores of each IQM; share_below (final return only): per cell "
                "the share of seeds below the condition's random-action return (null without one), in the "
                "aggregates the share of runs x conditions below 0 (the normaliser's low)",
            },
            "normalisers": self.normalisers,
            "cells": {
                metric: [
                    {
                        "condition": c,
                        "model": m,
                        **interval.as_dict(),
                        **self._scores(self.cell_scores, metric, (c, m)),
                    }
                    for (c, m), interval in table.items()
                ]
                for metric, table in self.cells.items()
            },
            "suites": self.suites,
            "aggregate": {
                metric: [
                    {
                        "suite": s,
                        "model": m,
                        **interval.as_dict(),
                        **self._scores(self.aggregate_scores, metric, (s, m)),
                    }
                    for (s, m), interval in table.items()
                ]
                for metric, table in self.aggregate.items()
            },
            "probability_of_improvement": [
                {"over": m, "of": REFERENCE_MODEL, "where": where, **interval.as_dict()}
                for (where, m), interval in self.improvement.items()
            ],
            "performance_profiles": {
                suite: {
                    "taus": [float(t) for t in data["taus"]],
                    **{
                        m: {"profile": value[0].tolist(), "low": value[1].tolist(), "high": value[2].tolist()}
                        for m, value in data.items()
                        if m != "taus"
                    },
                }
                for suite, data in self.profiles.items()
            },
            "notes": self.notes,
        }

    @staticmethod
    def _scores(
        scores: dict[str, dict[tuple[str, str], Descriptive]], metric: str, key: tuple[str, str]
    ) -> dict[str, float]:
        found = scores.get(metric, {}).get(key)
        return {} if found is None else found.as_dict()


@dataclass
class Results:
    """Everything aggregation computed, as used by the plots and ``results.md``."""

    out: Path
    records: list[RunRecord]
    metrics: dict[str, dict[tuple[str, str], dict[int, float]]]
    heatmaps: dict[int, np.ndarray]
    random: dict[str, float]
    claims: list[ClaimResult]
    summary: Summary = field(default_factory=Summary)
    #: How the report is made: ``preset``, ``command``, ``written`` (date and time) and
    #: ``aggregated_by`` (:func:`aggregated_by`); what is missing is taken as now, by this code.
    made: dict[str, Any] = field(default_factory=dict)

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
        decoy = r.diagnostics.get("decoy_alpha")
        if decoy:
            metrics["alpha_on_objectives"][key][r.seed] = decoy["objective"]
            metrics["alpha_on_decoys"][key][r.seed] = decoy["decoy"]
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


def provenance(results: Results) -> dict[str, Any]:
    """Where the runs of a results folder came from: git commits, dirty trees, versions, lock hashes,
    hosts, CPU models and the grid's workers (from each run's ``config.yml`` and ``cell.yml``), and
    what aggregated them."""

    def tally(values: list[Any]) -> dict[str, int]:
        counts: dict[str, int] = defaultdict(int)
        for value in values:
            counts[str(value)] += 1
        return dict(sorted(counts.items(), key=lambda item: -item[1]))

    versions = [r.config.get("versions", {}) for r in results.records]
    packages = sorted(
        {
            k
            for v in versions
            for k in v
            if k not in ("git_commit", "lock_sha256", "differs_from_lock", "lock_note")
        }
    )
    differ = sorted({name for v in versions for name in (v.get("differs_from_lock") or {})})
    return {
        "runs": len(results.records),
        "git_commits": tally([v.get("git_commit", "unknown") for v in versions]),
        "git_dirty_runs": sum(bool(r.cell.get("git_dirty")) for r in results.records),
        "lock_sha256": tally([v.get("lock_sha256") for v in versions]),
        "packages_differing_from_lock": differ,
        "versions": {name: tally([v.get(name) for v in versions]) for name in packages},
        "hosts": tally([r.cell.get("host", "unknown") for r in results.records]),
        "cpu_models": tally([r.config.get("cpu") or "not recorded" for r in results.records]),
        "workers": tally([r.cell.get("workers", "not recorded") for r in results.records]),
        "models_kept": sum(r.model_kept for r in results.records),
        "aggregated_by": results.made.get("aggregated_by") or aggregated_by(results.out),
        "report": {key: results.made.get(key) for key in ("preset", "command", "written")},
    }


def aggregated_by(out: Path) -> dict[str, Any]:
    """The commit, tree state and versions of the code that aggregates ``out`` now."""
    from sb3_penguin.experiments.provenance import git_dirty, imported_at_commit, lock_record, package_version

    return {
        "git_commit": imported_at_commit(),
        "git_dirty": git_dirty(exclude=out),
        **{
            name: package_version(name) for name in ("sb3-penguin", "rliable", "numpy", "scipy", "matplotlib")
        },
        "lock_sha256": lock_record().get("lock_sha256"),
    }


def write_tables(results: Results) -> None:
    """``curves.csv``, ``alpha.csv``, ``runs.csv``, ``summary.csv``, ``alpha_heatmap.csv``,
    ``claims.json``, ``statistics.json``, ``provenance.json``."""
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
                **{f"alpha_{k}": a[k] for k in ALPHA_SHARES if k in a},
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
                "alpha_on_objectives": (r.diagnostics.get("decoy_alpha") or {}).get("objective"),
                "alpha_on_decoys": (r.diagnostics.get("decoy_alpha") or {}).get("decoy"),
                **r.health,
                "git_commit": r.config.get("versions", {}).get("git_commit"),
                "model_file": r.model_file,
                "run_dir": str(r.path.relative_to(out)),
            }
        )
    base_cols = ["condition", "env", "model", "policy", "seed"]
    _write_csv(out / "curves.csv", [*base_cols, "step", "return"], curves)
    # The shares' columns only where some run logged them, so older folders' tables keep their form.
    shares = [k for k in ALPHA_SHARES if any(k in a for r in results.records for a in r.alpha)]
    share_cols = [f"alpha_{k}" for k in shares]
    _write_csv(
        out / "alpha.csv", [*base_cols, "step", "alpha_mean", "alpha_min", "alpha_max", *share_cols], alphas
    )
    alpha_cols = [f"alpha_{when}_{k}" for when in ("first", "final") for k in ("mean", "min", "max", *shares)]
    run_cols = [*base_cols, "agent_steps", "episodes", "final_return", "auc", "equivariance_error"]
    _write_csv(
        out / "runs.csv",
        [
            *run_cols,
            "relative_equivariance_error",
            *alpha_cols,
            "alpha_on_objectives",
            "alpha_on_decoys",
            "first_value_loss",
            "final_value_loss",
            "max_value_loss",
            "max_value_ratio",
            "final_value_ratio",
            "stalled_fraction",
            "jumps",
            "max_approx_kl",
            "updates",
            "training_seconds",
            "git_commit",
            "model_file",
            "run_dir",
        ],
        runs,
    )
    summary = []
    for (condition, model), records in sorted(results.cells().items()):
        row: dict[str, Any] = {"condition": condition, "model": model, "seeds": len(records)}
        for metric in ("final_return", "auc", "equivariance_error", "alpha_final_mean", "alpha_final_min"):
            stat = results.stat(metric, condition, model)
            row[f"{metric}_mean"], row[f"{metric}_se"] = stat.mean, stat.se
        for metric in ("final_return", "auc"):
            interval = results.summary.cells.get(metric, {}).get((condition, model))
            if interval is not None:
                row[f"{metric}_iqm"], row[f"{metric}_iqm_low"], row[f"{metric}_iqm_high"] = (
                    interval.estimate,
                    interval.low,
                    interval.high,
                )
            scores = results.summary.cell_scores.get(metric, {}).get((condition, model))
            if scores is not None:
                row[f"{metric}_median"] = scores.median
                if metric == FAILURE_METRIC and np.isfinite(scores.share_below):
                    row[f"{metric}_share_below_random"] = scores.share_below
        summary.append(row)
    metric_cols = [
        f"{m}_{s}"
        for m in ("final_return", "auc", "equivariance_error", "alpha_final_mean", "alpha_final_min")
        for s in ("mean", "se")
    ]
    # Each IQM with its interval, then the median (the mean is the column ``<metric>_mean``) and,
    # of the final return, the share of seeds below random actions.
    iqm_cols = [
        f"{m}_{s}"
        for m in ("final_return", "auc")
        for s in (
            "iqm",
            "iqm_low",
            "iqm_high",
            "median",
            *(("share_below_random",) if m == FAILURE_METRIC else ()),
        )
    ]
    _write_csv(out / "summary.csv", ["condition", "model", "seeds", *metric_cols, *iqm_cols], summary)
    axis = heatmap_axis()
    heat_rows = [
        {"seed": seed, "x": float(x), "y": float(y), "alpha": float(grid[iy, ix])}
        for seed, grid in sorted(results.heatmaps.items())
        for iy, y in enumerate(axis)
        for ix, x in enumerate(axis)
    ]
    _write_csv(out / "alpha_heatmap.csv", ["seed", "x", "y", "alpha"], heat_rows)
    (out / "claims.json").write_text(_json([c.as_dict() for c in results.claims]))
    (out / "statistics.json").write_text(_json(results.summary.as_dict()))
    (out / "provenance.json").write_text(_json(provenance(results)))


def _finite(value: Any) -> Any:
    # JSON has no NaN: write null.
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, np.generic):
        return _finite(value.item())
    return value


def _json(value: Any) -> str:
    return json.dumps(_finite(value), indent=1) + "\n"


def normalise(
    table: dict[tuple[str, str], dict[int, float]], normalisers: dict[str, dict[str, Any]]
) -> dict[tuple[str, str], dict[int, float]]:
    """``(value - low) / (high - low)`` of every cell whose condition has a normaliser."""
    out = {}
    for (condition, model), values in table.items():
        if condition in normalisers:
            low, high = normalisers[condition]["low"], normalisers[condition]["high"]
            out[(condition, model)] = {seed: (value - low) / (high - low) for seed, value in values.items()}
    return out


def summarise(
    metrics: dict[str, dict[tuple[str, str], dict[int, float]]], random: dict[str, float]
) -> Summary:
    """The rliable statistics of ``metrics`` (final return and AUC): per cell, per suite, profiles
    and the probability of improvement of :data:`REFERENCE_MODEL` over every other model."""
    summary = Summary()
    finals = metrics.get("final_return", {})
    cell_means: dict[str, dict[str, float]] = defaultdict(dict)
    for (condition, model), values in finals.items():
        cell_means[condition][model] = float(np.mean(list(values.values())))
    summary.normalisers = statistics.normalisers(cell_means, random)
    for condition in sorted(set(cell_means) - set(summary.normalisers)):
        summary.notes.append(f"{condition}: every cell has the same mean final return, so it has no scale")
    for metric in ("final_return", "auc"):
        table = metrics.get(metric, {})
        cell_scores = {
            key: np.array([[v] for _, v in sorted(values.items())]) for key, values in sorted(table.items())
        }
        summary.cells[metric] = statistics.iqm_intervals(cell_scores)
        summary.cell_scores[metric] = {
            (condition, model): Descriptive.of(
                scores, random.get(condition) if metric == FAILURE_METRIC else None
            )
            for (condition, model), scores in cell_scores.items()
            if scores.size
        }
    normalised = {
        metric: normalise(metrics.get(metric, {}), summary.normalisers) for metric in ("final_return", "auc")
    }
    for suite, members in SUITES.items():
        conditions = [c for c in members if c in summary.normalisers]
        if not conditions:
            continue
        models = sorted({m for c, m in finals if c in conditions and m != HAND_ALPHA_MODEL})
        complete = [m for m in models if all((c, m) in finals for c in conditions)]
        left_out = sorted(set(models) - set(complete))
        if left_out:
            summary.notes.append(
                f"{suite}: {', '.join(left_out)} left out of the aggregates (no runs on every one of {', '.join(conditions)})"
            )
        if not complete:
            continue
        summary.suites[suite] = conditions
        matrices: dict[str, dict[str, np.ndarray]] = {}
        for metric in ("final_return", "auc"):
            matrices[metric] = {}
            for model in complete:
                x, _, used = improvement_matrices(normalised, metric, model, model, conditions)
                if used == conditions and x.shape[0]:
                    matrices[metric][model] = x
            intervals = statistics.iqm_intervals(matrices[metric])
            summary.aggregate.setdefault(metric, {}).update({(suite, m): i for m, i in intervals.items()})
            # 0 is each condition's normaliser low: random actions, or the worst cell's mean.
            zero = 0.0 if metric == FAILURE_METRIC else None
            summary.aggregate_scores.setdefault(metric, {}).update(
                {(suite, m): Descriptive.of(x, zero) for m, x in matrices[metric].items() if x.size}
            )
        scores = matrices["final_return"]
        if scores:
            low = min(0.0, min(float(v.min()) for v in scores.values()))
            high = max(1.0, max(float(v.max()) for v in scores.values()))
            taus = np.linspace(low, high, PROFILE_POINTS)
            summary.profiles[suite] = {"taus": taus, **statistics.performance_profiles(scores, taus)}
        if REFERENCE_MODEL in complete:
            for other in (m for m in complete if m != REFERENCE_MODEL):
                x, y, used = improvement_matrices(metrics, "final_return", REFERENCE_MODEL, other, conditions)
                if used:
                    summary.improvement[(suite, other)] = statistics.probability_of_improvement(x, y)
    # Per condition: every model that shares the condition with the reference model.
    for condition, model in sorted(finals):
        if model in (REFERENCE_MODEL, HAND_ALPHA_MODEL) or (condition, REFERENCE_MODEL) not in finals:
            continue
        if not any(condition in members for members in SUITES.values()):
            continue
        x, y, used = improvement_matrices(metrics, "final_return", REFERENCE_MODEL, model, (condition,))
        if used:
            summary.improvement[(condition, model)] = statistics.probability_of_improvement(x, y)
    return summary


def collect(out: Path, diagnostics: bool = True, refresh: bool = False) -> Results:
    """Read and compute everything (without writing): runs, metrics, heatmaps, statistics, claims.

    :param out: the results folder.
    :param diagnostics: compute (or read) the diagnostics that need the trained models, and the
        random-action returns.
    :param refresh: recompute every cached diagnostic and random-action return.
    """
    out = Path(out)
    records = discover_runs(out)
    stored = run_records.read_records(out)
    heatmaps: dict[int, np.ndarray] = {}
    for record in records:
        # A run read from its record has its recorded diagnostics, whatever ``diagnostics`` says.
        if diagnostics or not record.path.is_dir():
            record.diagnostics = diagnostics_of(out, record, refresh)
        if (
            record.condition == SAFETY_CONDITION
            and record.model == "penguin"
            and "heatmap" in record.diagnostics
        ):
            heatmaps[record.seed] = np.asarray(record.diagnostics["heatmap"])
    metrics = _metrics(records, heatmaps)
    known = {
        random_key(row["env_id"], row.get("env_kwargs") or {}): float(row["random_action_return"])
        for row in stored
        if row.get("random_action_return") is not None
    }
    randoms = random_returns(out, records, refresh, known) if diagnostics else {}
    summary = summarise(metrics, randoms)
    return Results(out, records, metrics, heatmaps, randoms, check_claims(metrics), summary)


def write_run_records(results: Results) -> Path:
    """``records.jsonl.gz``: the record of every run of ``results``
    (:mod:`~sb3_penguin.experiments.reproduce.records`), in the order of their run folders."""
    rows = [
        run_records.to_record(
            record,
            results.out,
            record.model_identity(),
            results.random.get(record.condition),
        )
        for record in results.records
    ]
    return run_records.write_records(results.out, rows)
