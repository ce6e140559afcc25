"""Command line of the reproduction grid (what ``make reproduce`` runs).

Examples::

    python -m sb3_penguin.experiments.reproduce --preset quick --workers 2          # make reproduce PRESET=quick
    python -m sb3_penguin.experiments.reproduce --preset paper --dry-run            # list the runs and the budget
    python -m sb3_penguin.experiments.reproduce --preset paper --envs Spread-v0,Tag-v0 --seeds 0-2
    python -m sb3_penguin.experiments.reproduce --preset paper --backend ray --ray-address auto
    python -m sb3_penguin.experiments.reproduce --preset quick --aggregate-only     # redo tables and figures

Interrupt at any time (Ctrl-C): finished runs stay, running ones are saved as interrupted and
restart from scratch (moved aside, never deleted) the next time the same command runs.
"""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys
import threading
from collections import Counter
from pathlib import Path

from sb3_penguin.experiments.reproduce.presets import PRESETS, Preset, estimate_minutes, filtered
from sb3_penguin.experiments.reproduce.publish import aggregate
from sb3_penguin.experiments.reproduce.runner import BACKENDS, PlanError, Terminated, run_grid


def _list(text: str | None) -> list[str] | None:
    return None if text is None else [item.strip() for item in text.split(",") if item.strip()]


def _seeds(text: str | None) -> list[int] | None:
    if text is None:
        return None
    seeds: list[int] = []
    for item in _list(text) or []:
        low, _, high = item.partition("-")
        seeds += list(range(int(low), int(high) + 1)) if high else [int(low)]
    return seeds


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of :func:`main`."""
    parser = argparse.ArgumentParser(
        prog="python -m sb3_penguin.experiments.reproduce",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--preset", default="quick", choices=sorted(PRESETS))
    parser.add_argument("--out", type=Path, default=None, help="results folder (default results/<preset>)")
    parser.add_argument("--workers", type=int, default=2, help="runs at a time (default 2)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads per run (default 1)")
    parser.add_argument(
        "--backend", default="local", choices=BACKENDS, help="process pool or one Ray task per run"
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        help="Ray cluster to join ('auto', 'ray://host:10001'); default: a one-node Ray",
    )
    parser.add_argument(
        "--envs", default=None, help="comma-separated env IDs to keep (default: the preset's)"
    )
    parser.add_argument("--models", default=None, help="comma-separated models to keep")
    parser.add_argument("--seeds", default=None, help="seeds, e.g. 0,1 or 0-4")
    parser.add_argument("--steps", type=int, default=None, help="override the agent-steps of every run")
    parser.add_argument(
        "--dry-run", action="store_true", help="list the runs and the time estimate, train nothing"
    )
    parser.add_argument(
        "--aggregate-only", action="store_true", help="only rebuild tables, figures and results.md"
    )
    parser.add_argument("--no-aggregate", action="store_true", help="train only")
    parser.add_argument(
        "--no-diagnostics",
        action="store_true",
        help="skip equivariance errors, heatmaps and random-action returns",
    )
    return parser


def describe(preset: Preset, workers: int) -> str:
    """The runs of a preset per model and the estimated wall-clock time."""
    runs = preset.runs()
    per_model = Counter(run.model for run in runs)
    lines = [
        f"preset {preset.name}: {len(runs)} runs ({', '.join(f'{m} {n}' for m, n in sorted(per_model.items()))})",
        f"  {preset.description}",
        f"  estimated {estimate_minutes(runs, workers):.0f} min on {workers} worker(s) at the measured MPE speeds "
        "(highway speeds are not measured)",
    ]
    return "\n".join(lines)


def _terminate(signum: int, frame: object) -> None:
    raise Terminated(f"signal {signum}")


def main(argv: list[str] | None = None) -> int:
    """Run (or resume) a preset's grid and aggregate it; returns the exit status."""
    args = build_parser().parse_args(argv)
    if threading.current_thread() is not threading.main_thread():
        return _run(args, argv)
    # `kill <pid>` takes the same path as Ctrl-C: running runs are saved as interrupted.
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return _run(args, argv)
    except KeyboardInterrupt:
        print(
            "Interrupted. Finished runs are kept; interrupted ones are moved aside and restarted "
            "when the same command runs again.",
            file=sys.stderr,
        )
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)


def _run(args: argparse.Namespace, argv: list[str] | None) -> int:
    preset = filtered(
        PRESETS[args.preset], _list(args.envs), _list(args.models), _seeds(args.seeds), args.steps
    )
    out = args.out or Path("results") / args.preset
    print(describe(preset, args.workers), flush=True)
    if args.dry_run:
        for run in preset.runs():
            print(f"  {run.condition}/{run.model}/{run.seed}: {run.steps} agent-steps")
        return 0
    failed = 0
    if not args.aggregate_only:
        try:
            results = run_grid(
                preset.runs(),
                out,
                args.workers,
                args.threads,
                backend=args.backend,
                ray_address=args.ray_address,
            )
        except PlanError as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        failed = sum(result.status == "failed" for result in results)
    if not args.no_aggregate:
        command = os.environ.get(
            "REPRODUCE_COMMAND", ""
        ).strip() or "python -m sb3_penguin.experiments.reproduce " + " ".join(
            shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])
        )
        results_ = aggregate(out, args.preset, command, diagnostics=not args.no_diagnostics)
        print(f"{len(results_.records)} finished runs aggregated under {out}: see {out / 'results.md'}")
        for claim in results_.claims:
            print(f"  {claim.key} {claim.verdict}: {claim.claim}")
    if failed:
        print(
            f"{failed} run(s) failed: see {out / 'grid.log'}; rerun the same command to retry them",
            file=sys.stderr,
        )
        return 1
    return 0
