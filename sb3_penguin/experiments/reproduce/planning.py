"""Measure a preset's planning speeds on the machine that will train it.

A preset with :attr:`~sb3_penguin.experiments.reproduce.presets.Preset.speeds_file` is sized with
agent-steps per second measured here, not with the bench's single-process figures: the medium
grid trained 1.78 times as long as those planned (its report's training-time section), because
two runs sharing two cores, and whole runs rather than timed updates, are slower.

The measurement trains short runs of the preset's own cells through the grid runner itself
(:func:`~sb3_penguin.experiments.reproduce.runner.run_grid`, ``workers`` runs at a time, one
torch thread each), into a temporary folder:

- one cell per model and *representative condition*: the first of the preset's MPE conditions
  with each (scenario, graph size), since a condition's speed follows its node count (Decoy adds
  nodes) and its scenario; every other condition is planned at its representative's speed;
- ``workers`` seeds of each cell, started together, so that each speed is that of a run sharing
  the machine as it will in the grid;
- the speed of a run is its agent-steps per second of SB3's ``time/time_elapsed`` from the end of
  its first rollout to its last, which leaves out the start-up and the first rollout's one-time
  costs (imports, the kernel's first build, the path choice); the start-up per run is the median
  over runs of the wall time beyond that.

The runs with subprocess envs (the highway block) are not measured: each holds both cores and is
planned at :data:`~sb3_penguin.experiments.reproduce.presets.HIGHWAY_THROUGHPUT`, which was
measured so.

Run it with nothing else on the machine::

    python -m sb3_penguin.experiments.reproduce.planning --preset large --workers 2
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from sb3_penguin.experiments.provenance import cpu_model, imported_at_commit
from sb3_penguin.experiments.reproduce.aggregation import read_progress
from sb3_penguin.experiments.reproduce.presets import PRESETS, ROLLOUT_AGENT_STEPS, SPEEDS_DIR, Preset, Run
from sb3_penguin.experiments.reproduce.runner import run_grid

#: PPO updates of each measured run (the first is not timed). SB3 logs `time/time_elapsed` in whole
#: seconds, so the span of 29 updates (about 30 s for PEnGUiN) puts the rounding at a few percent.
DEFAULT_UPDATES = 30


def graph_size(env_id: str, env_kwargs: dict[str, Any] | None = None) -> int:
    """Nodes per agent's graph of an MPE condition (the last axis of its observation's mask)."""
    import gymnasium as gym

    import penguin_envs  # noqa: F401 - registers the IDs

    env = gym.make(env_id, **(env_kwargs or {}))
    try:
        space = env.observation_space
        if not isinstance(space, gym.spaces.Dict):
            raise ValueError(f"{env_id} has no graph observation (a Dict with a mask), so no graph size")
        shape = space["mask"].shape
        assert shape is not None  # a Box always has one
        return int(shape[-1])
    finally:
        env.close()


def representatives(runs: Sequence[Run]) -> dict[str, str]:
    """``{condition: the condition it is planned at}`` over the one-CPU runs: the first condition
    of each (scenario, graph size)."""
    from penguin_envs.mpe.config import get_variant

    chosen: dict[tuple[str, int], str] = {}
    planned_as: dict[str, str] = {}
    for run in runs:
        if run.cpus > 1 or run.condition in planned_as:
            continue
        key = (get_variant(run.env_id).base, graph_size(run.env_id, dict(run.env_kwargs)))
        planned_as[run.condition] = chosen.setdefault(key, run.condition)
    return planned_as


def measured_runs(preset: Preset, workers: int, updates: int) -> tuple[list[tuple[Run, str]], dict[str, str]]:
    """The short runs that measure ``preset``: ``workers`` seeds of the first run of each (model,
    representative condition) in the preset's plan, next to each other so that they run together.

    :return: ``([(run, the representative condition it measures)], planned_as)``.
    """
    runs = [run for run in preset.runs() if run.cpus == 1]
    planned_as = representatives(runs)
    cells: dict[tuple[str, str], Run] = {}
    for run in runs:
        cells.setdefault((run.model, planned_as[run.condition]), run)
    measured = [
        (replace(run, seed=seed, steps=updates * ROLLOUT_AGENT_STEPS[run.env_id]), condition)
        for (_, condition), run in cells.items()
        for seed in range(workers)
    ]
    return measured, planned_as


def run_speed(run_dir: Path) -> float:
    """Agent-steps per second of a finished run from the end of its first rollout to its last.

    :raises ValueError: with fewer than two logged rollouts.
    """
    progress = read_progress(run_dir / "progress.csv")
    keep = np.isfinite(progress["timesteps"]) & np.isfinite(progress["elapsed"])
    steps, elapsed = progress["timesteps"][keep], progress["elapsed"][keep]
    if steps.size < 2 or elapsed[-1] <= elapsed[0]:
        raise ValueError(f"{run_dir}: fewer than two timed rollouts in progress.csv; train more updates")
    return float((steps[-1] - steps[0]) / (elapsed[-1] - elapsed[0]))


def measure(
    preset: Preset, workers: int = 2, updates: int = DEFAULT_UPDATES, folder: Path | None = None
) -> dict[str, Any]:
    """Train the measuring runs of ``preset`` and return the planning-speeds record
    (:class:`~sb3_penguin.experiments.reproduce.presets.PlanningSpeeds`' file).

    :param folder: where the runs train (default: a temporary folder, removed afterwards).
    """
    measured, planned_as = measured_runs(preset, workers, updates)
    stands_for = {(run.condition, run.model, run.seed): condition for run, condition in measured}
    with tempfile.TemporaryDirectory(prefix="planning-") as scratch:
        out = Path(folder) if folder is not None else Path(scratch)
        results = run_grid(
            [run for run, _ in measured], out, workers=workers, threads=1, keep_models=preset.keep_models
        )
        failed = [r for r in results if r.status != "done"]
        if failed:
            raise RuntimeError(
                "planning runs failed: " + "; ".join(f"{r.run.directory(out)}: {r.message}" for r in failed)
            )
        rows: list[dict[str, Any]] = []
        for result in results:
            run = result.run
            speed = run_speed(run.directory(out))
            rows.append(
                {
                    "model": run.model,
                    "condition": stands_for[(run.condition, run.model, run.seed)],
                    "trained_on": run.condition,
                    "seed": run.seed,
                    "agent_steps": run.steps,
                    "agent_steps_per_s": speed,
                    "wall_s": result.seconds,
                    "start_up_s": result.seconds - run.steps / speed,
                }
            )
    speeds: dict[str, dict[str, float]] = {}
    for model, condition in dict.fromkeys((row["model"], row["condition"]) for row in rows):
        values = [r["agent_steps_per_s"] for r in rows if r["model"] == model and r["condition"] == condition]
        speeds.setdefault(model, {})[condition] = round(float(np.median(values)), 1)
    return {
        "preset": preset.name,
        "workers": workers,
        "updates": updates,
        "speeds": speeds,
        "planned_as": planned_as,
        "overhead_s": round(float(np.median([row["start_up_s"] for row in rows])), 1),
        "cpu": cpu_label(),
        "git_commit": imported_at_commit(),
        "measured": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "runs": rows,
    }


def cpu_label() -> str:
    """The CPU's model name and the vector ISA the native kernels build for."""
    from sb3_penguin.edge_kernel import native_isa

    return f"{cpu_model()} ({native_isa() or 'generic vectors'})"


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: measure a preset's planning speeds and write them where the preset reads them."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--preset", required=True, choices=sorted(n for n, p in PRESETS.items() if p.speeds_file)
    )
    parser.add_argument("--workers", type=int, default=2, help="runs at a time (as the grid will train)")
    parser.add_argument("--updates", type=int, default=DEFAULT_UPDATES, help="PPO updates per measuring run")
    parser.add_argument("--output", type=Path, default=None, help="default: the preset's file under speeds/")
    args = parser.parse_args(argv)
    if args.workers < 1 or args.updates < 2:
        parser.error(
            f"--workers must be at least 1 and --updates at least 2, got {args.workers} and {args.updates}"
        )
    imported_at_commit()
    preset = PRESETS[args.preset]
    record = measure(preset, args.workers, args.updates)
    record["command"] = "python -m sb3_penguin.experiments.reproduce.planning " + shlex.join(
        list(argv if argv is not None else sys.argv[1:])
    )
    output = args.output or SPEEDS_DIR / preset.speeds_file
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(json.dumps(record, indent=1) + "\n")
    for model, by_condition in record["speeds"].items():
        print(f"{model}: " + ", ".join(f"{c} {s:,.0f}" for c, s in by_condition.items()) + " agent-steps/s")
    print(f"start-up {record['overhead_s']:.1f} s per run; {record['cpu']}; written to {output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
