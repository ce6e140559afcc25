"""The first grid runner's command line, now a thin alias of :mod:`sb3_penguin.reproduce`.

Same presets (``learning-check``, ``smoke``, plus ``quick`` and ``paper``), same run layout
``<out>/runs/<env>/<policy>/<seed>/`` and the same ``summary.md``, ``curves.csv`` and
``curves.png``, with everything :func:`sb3_penguin.reproduce.aggregate` adds.

Example (the learning check of the policy issue)::

    python -m sb3_penguin.grid --preset learning-check --workers 2
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from sb3_penguin.reproduce.aggregation import aggregate, read_monitor
from sb3_penguin.reproduce.diagnostics import random_action_return
from sb3_penguin.reproduce.presets import PRESETS, Run, filtered
from sb3_penguin.reproduce.runner import PlanError, execute_run, is_finished, run_grid

__all__ = [
    "PRESETS",
    "Run",
    "aggregate",
    "is_finished",
    "main",
    "random_action_return",
    "read_monitor",
    "run_grid",
]


def _execute(run: Run, out: Path, threads: int) -> str:
    """The first runner's worker function (one run, skipped if finished)."""
    result = execute_run(run, out, threads)
    return f"{result.status} {result.message}"


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point (the first runner's flags)."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--preset", default="learning-check", choices=sorted(PRESETS))
    parser.add_argument("--out", type=Path, default=None, help="results folder (default results/<preset>)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1, help="torch threads per worker")
    parser.add_argument("--steps", type=int, default=None, help="override the preset's agent-steps per run")
    args = parser.parse_args(argv)
    preset = filtered(PRESETS[args.preset], steps=args.steps)
    out = args.out or Path("results") / args.preset
    try:
        results = run_grid(preset.runs(), out, args.workers, args.threads)
    except PlanError as error:
        sys.exit(f"error: {error}")
    summary = aggregate(out, args.preset, "python -m sb3_penguin.grid " + " ".join(argv or sys.argv[1:]))
    if (out / "learning_curves.png").is_file():
        shutil.copyfile(out / "learning_curves.png", out / "curves.png")  # the first runner's name
    print((out / "summary.md").read_text())
    print(f"{len(summary.records)} runs aggregated under {out}")
    if any(result.status == "failed" for result in results):
        sys.exit(1)


if __name__ == "__main__":
    main()
