"""Compare the runs of ``results/kl-check/runs`` (PPO with ``target_kl``) with the same cells of
``results/medium/runs`` (without it) and print ``results.md``. Run by ``run.sh``."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np

from sb3_penguin.experiments.reproduce.aggregation import (
    DIVERGED_RATIO,
    JUMP_KL,
    RunRecord,
    load_run,
    value_network_diverged,
)
from sb3_penguin.experiments.reproduce.claims import model_name

HERE = Path(__file__).resolve().parent
BASELINE = HERE.parent / "medium" / "runs"


def train_column(run_dir: Path, column: str) -> list[float]:
    with (run_dir / "progress.csv").open() as handle:
        return [float(r[column]) for r in csv.DictReader(handle) if r.get(column)]


def first_difference(baseline: Path, run_dir: Path) -> str:
    """The first update (1-based) whose logged value loss differs between the two runs."""
    pairs = zip(train_column(baseline, "train/value_loss"), train_column(run_dir, "train/value_loss"))
    for update, (a, b) in enumerate(pairs, start=1):
        if a != b:
            return str(update)
    return "none"


STOP = re.compile(r"Early stopping at step (\d+) due to reaching max kl: ([0-9.e+-]+)")


def early_stops(run_dir: Path) -> str:
    """SB3's early stops, and those in the first epoch with their largest ``approx_kl``: an update
    has 2 minibatches per epoch, so a stop in epoch 0 follows a single optimizer step."""
    stops = [STOP.search(line) for line in (run_dir / "train.log").read_text().splitlines()]
    stops = [(int(m.group(1)), float(m.group(2))) for m in stops if m]
    first = [kl for epoch, kl in stops if epoch == 0]
    return f"{len(stops)} | {len(first)}" + (f" ({max(first):.2g})" if first else "")


def describe(run_dir: Path) -> tuple[RunRecord, str, bool, bool]:
    """The run, its table cells, whether its value network diverged and whether any update jumped."""
    record = load_run(run_dir)
    health = record.health
    diverged = value_network_diverged(health)
    text = "no"
    if diverged:
        text = "yes, " + ("still at the end" if value_network_diverged(health, at_end=True) else "recovered")
    cells = [
        f"{record.final_return:.2f}",
        f"{health['max_approx_kl']:.2g}",
        f"{health['jumps']}/{health['updates']}",
        text,
    ]
    return record, " | ".join(cells), diverged, health["jumps"] > 0


def main() -> None:
    target_kl = set()
    lines = []
    differences = []
    counts = np.zeros((2, 2), dtype=int)  # [without, with] x [diverged, jumped]
    for run_dir in sorted((HERE / "runs").glob("*/*/*")):
        condition, model, seed = run_dir.parts[-3:]
        baseline = BASELINE / condition / model / seed
        if not (baseline / "config.yml").is_file():
            raise SystemExit(f"{baseline} is missing: train that cell of the medium grid first")
        base, base_text, *base_flags = describe(baseline)
        new, new_text, *new_flags = describe(run_dir)
        target_kl.add(str(new.config["hyperparams"].get("target_kl")))
        counts += np.array([base_flags, new_flags], dtype=int)
        differences.append(new.final_return - base.final_return)
        lines.append(
            f"| {condition} | {model_name(model)} | {seed} | {base_text} | {new_text} | {early_stops(run_dir)} | {first_difference(baseline, run_dir)} |"
        )
    header = [
        "# PPO with SB3's KL early stop (`target_kl`)",
        "",
        f"Each row: one cell of the medium grid, trained as in `results/medium/runs/` (left, no KL control) and "
        f"again with `target_kl: {', '.join(sorted(target_kl))}` added to the zoo YAML (right; SB3 ends an update's "
        "epochs once a minibatch's `approx_kl` exceeds 1.5 x target_kl). Same seed, budget and code otherwise; "
        "training is deterministic at one thread, so the two runs are identical up to the first update the early "
        "stop cuts short (the last column: the first update whose value loss differs). Final return: the mean over the last 10% of agent-steps; jumps: updates whose "
        f"`train/approx_kl` exceeded {JUMP_KL:g}; diverged: an update's value loss was more than {DIVERGED_RATIO:g} "
        "times the mean squared return of the episodes of the rollout it trained on (the training-health rule of "
        "the reproduction reports). Made by `bash results/kl-check/run.sh`.",
        "",
        "| condition | model | seed | final return | max approx_kl | jumps | value network diverged "
        "| final return, target_kl | max approx_kl | jumps | value network diverged | early stops | of them after one step (largest approx_kl) | first update that differs |",
        "|---" * 14 + "|",
    ]
    footer = [
        "",
        f"Final return with target_kl minus without: mean {np.mean(differences):+.2f}, "
        f"per run {', '.join(f'{d:+.2f}' for d in differences)}.",
        f"Runs with a diverged value network: {counts[0, 0]} of {len(differences)} without target_kl, "
        f"{counts[1, 0]} with it; runs with at least one jump: {counts[0, 1]} without, {counts[1, 1]} with.",
    ]
    print("\n".join(header + lines + footer))


if __name__ == "__main__":
    main()
