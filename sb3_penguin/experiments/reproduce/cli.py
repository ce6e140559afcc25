"""Command line of the reproduction grid (what ``make reproduce`` runs).

Examples::

    python -m sb3_penguin.experiments.reproduce --preset quick --workers 2          # make reproduce PRESET=quick
    python -m sb3_penguin.experiments.reproduce --preset paper --dry-run            # the runs and the budget
    python -m sb3_penguin.experiments.reproduce --preset paper --envs Spread-v0,Tag-v0 --seeds 0-2
    python -m sb3_penguin.experiments.reproduce --preset paper --executor ray --ray-address auto
    python -m sb3_penguin.experiments.reproduce --preset medium --dry-run            # plan, hours, CPU-hours, cap
    python -m sb3_penguin.experiments.reproduce --preset quick --resume logs/reproduce/quick-20250101-120000
    python -m sb3_penguin.experiments.reproduce --preset quick --out results/quick --aggregate-only
    python -m sb3_penguin.experiments.reproduce --preset medium --out results/medium --aggregate-only --compact

Each invocation without --out or --resume trains into a NEW folder
<root>/<preset>-<YYYYmmdd-HHMMSS> (root: --root, else $REPRODUCE_ROOT, else logs/reproduce),
so the committed results/<preset> (published results) are never reused silently. --compact moves
a folder's run folders (raw logs and models) to the git-ignored logs/raw/ once its records.jsonl.gz
gives the same tables: a committed folder keeps only its records, tables, figures and results.md.

Interrupt at any time (Ctrl-C): finished runs stay, running ones are saved as interrupted and
restart from scratch (moved aside, never deleted) when the folder is resumed with --resume DIR.
"""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import yaml

from penguin_envs.families import MPE_IDS
from sb3_penguin.experiments.provenance import imported_at_commit
from sb3_penguin.experiments.reproduce import records as run_records
from sb3_penguin.experiments.reproduce.presets import (
    PRESETS,
    ROLLOUT_AGENT_STEPS,
    Preset,
    Run,
    _plain,
    cpu_hours,
    estimate_minutes,
    filtered,
    largest_budget,
    stored_spec,
)
from sb3_penguin.experiments.reproduce.publish import CompactError, aggregate, compact, raw_folder
from sb3_penguin.experiments.reproduce.runner import (
    EXECUTORS,
    KEEP_MODELS,
    RAY_ADDRESS_VARIABLE,
    PlanError,
    Terminated,
    run_grid,
    run_is_finished,
)
from sb3_penguin.experiments.run_config import DeprecatedOption
from sb3_penguin.experiments.train import ALGORITHMS

#: Where new results folders go unless --root or $REPRODUCE_ROOT says otherwise (git-ignored).
DEFAULT_ROOT = Path("logs") / "reproduce"
ROOT_VARIABLE = "REPRODUCE_ROOT"


class FolderError(RuntimeError):
    """The results folder asked for cannot be used as asked."""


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
    folder = parser.add_mutually_exclusive_group()
    folder.add_argument(
        "--out",
        type=Path,
        default=None,
        help="an explicit results folder, new or existing (an existing one is resumed); "
        "default: a new <root>/<preset>-<YYYYmmdd-HHMMSS>",
    )
    folder.add_argument(
        "--resume",
        type=Path,
        default=None,
        metavar="DIR",
        help="resume (or aggregate) an existing results folder of this preset",
    )
    parser.add_argument(
        "--root",
        type=Path,
        default=None,
        help=f"where new results folders go (default ${ROOT_VARIABLE}, else {DEFAULT_ROOT})",
    )
    parser.add_argument("--workers", type=int, default=2, help="runs at a time (default 2)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads per run (default 1)")
    parser.add_argument(
        "--executor", default="local", choices=EXECUTORS, help="process pool or one Ray task per run"
    )
    parser.add_argument(
        "--backend", dest="executor", choices=EXECUTORS, action=DeprecatedOption, replacement="--executor"
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        help=f"Ray cluster to join ('auto', 'ray://host:10001'); default ${RAY_ADDRESS_VARIABLE}, "
        "else a one-node Ray on this machine",
    )
    parser.add_argument(
        "--envs", default=None, help="comma-separated env IDs to keep (default: the preset's)"
    )
    parser.add_argument("--models", default=None, help="comma-separated models to keep")
    parser.add_argument("--seeds", default=None, help="seeds, e.g. 0,1 or 0-4")
    parser.add_argument("--steps", type=int, default=None, help="override the agent-steps of every run")
    parser.add_argument(
        "--algo",
        default=None,
        choices=list(ALGORITHMS),
        help="the algorithm of every run: ppo (SB3's PPO, the default) or rllib_ppo (RLlib's PPO loss, the paper's)",
    )
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="the target folder, the runs already finished there, the runs to train and their "
        "estimated time; creates and trains nothing",
    )
    parser.add_argument(
        "--aggregate-only",
        action="store_true",
        help="only rebuild tables, figures and results.md of the folder given by --out or --resume",
    )
    parser.add_argument(
        "--compact",
        action="store_true",
        help="after aggregating, move the run folders (raw logs and models) to logs/raw/<folder>/ (results/X: "
        "logs/raw/X), once a "
        "rebuild from records.jsonl.gz alone gives the same tables; the folder keeps its records, tables, "
        "figures and results.md",
    )
    parser.add_argument("--no-aggregate", action="store_true", help="train only")
    parser.add_argument(
        "--no-diagnostics",
        action="store_true",
        help="skip equivariance errors, heatmaps, decoy alphas and random-action returns",
    )
    parser.add_argument(
        "--refresh",
        action="store_true",
        help="recompute the cached diagnostics and random-action returns (<out>/cache) instead of reading them",
    )
    parser.add_argument(
        "--keep-models",
        default=None,
        choices=KEEP_MODELS,
        help="which finished runs keep model.zip: all, seed0 (seed 0 of each cell) or none; the others keep "
        "their diagnostics in model_removed.json (default: the preset's; medium: seed0, others: all)",
    )
    return parser


def describe(preset: Preset, workers: int, estimate: bool = True) -> str:
    """The runs of a preset per model and (``estimate``) the estimated wall-clock time of all of them,
    their CPU-hours and, for a preset with a cap, whether it fits."""
    runs = preset.runs()
    per_model = Counter(run.model for run in runs)
    lines = [
        f"preset {preset.name}: {len(runs)} runs ({', '.join(f'{m} {n}' for m, n in sorted(per_model.items()))})",
        f"  {preset.description}",
        f"  algorithm: {preset.algo or 'ppo'} (--algo)",
    ]
    if estimate:
        speeds, note = preset.planning()
        minutes = estimate_minutes(runs, workers, speeds)
        lines.append(
            f"  whole plan: estimated {minutes:.0f} min ({minutes / 60:.1f} h) on {workers} worker(s), "
            f"{cpu_hours(runs, speeds):.1f} CPU-hours{'' if speeds else ' at single-process speed'}, {note}"
        )
        lines += cap_lines(preset)
    return "\n".join(lines)


def cap_lines(preset: Preset) -> list[str]:
    """Whether a preset with a cap fits it, and the largest MPE budget that would."""
    if preset.cap_hours is None:
        return []
    runs = preset.runs()
    speeds, _ = preset.planning()
    hours = estimate_minutes(runs, preset.cap_workers, speeds) / 60
    fits = "fits" if hours <= preset.cap_hours else "DOES NOT FIT"
    lines = [f"  cap: {preset.cap_hours:g} h on {preset.cap_workers} workers: {fits} ({hours:.2f} h)"]
    mpe = sorted({run.env_id for run in runs if run.env_id in MPE_IDS})
    if mpe:
        budget = largest_budget(preset, mpe, preset.cap_hours, preset.cap_workers, speeds)
        rollout = ROLLOUT_AGENT_STEPS[mpe[0]]
        current = sorted({run.steps for run in runs if run.env_id in MPE_IDS})
        lines.append(
            f"  largest MPE budget that fits the cap at these speeds: {budget:,} agent-steps "
            f"({budget // rollout} updates of {rollout:,}); the plan's: {', '.join(f'{s:,}' for s in current)}"
        )
    return lines


def default_root(root: Path | None = None) -> Path:
    """The folder under which new results folders are made (``--root``, ``$REPRODUCE_ROOT``, ``logs/reproduce``)."""
    if root is not None:
        return Path(root)
    return Path(os.environ.get(ROOT_VARIABLE, "").strip() or DEFAULT_ROOT)


def new_folder(root: Path, preset_name: str) -> Path:
    """A folder name ``<root>/<preset>-<YYYYmmdd-HHMMSS>`` that does not exist yet (not created)."""
    base = Path(root) / f"{preset_name}-{time.strftime('%Y%m%d-%H%M%S')}"
    folder, index = base, 1
    while folder.exists():
        index += 1
        folder = base.with_name(f"{base.name}-{index}")
    return folder


def _key(spec: dict) -> tuple:
    return (spec.get("condition"), spec.get("model"), spec.get("seed"))


def _plan_of(specs: list[dict]) -> dict[tuple, dict]:
    return {_key(spec): spec for spec in specs}


def _contains(larger: dict[tuple, dict], smaller: dict[tuple, dict]) -> bool:
    return all(larger.get(key) == spec for key, spec in smaller.items())


def plan_problem(preset: Preset, out: Path) -> str | None:
    """Why ``out``'s ``plan.yml`` is not (a subset or superset of) ``preset``'s plan; None if it is.

    A folder without ``plan.yml`` is not checked here; its finished runs are still compared cell
    by cell before anything trains.
    """
    path = Path(out) / "plan.yml"
    if not path.is_file():
        return None
    try:
        stored = yaml.safe_load(path.read_text()) or []
        stored_plan = _plan_of([stored_spec(spec) for spec in stored])
    except (yaml.YAMLError, TypeError, AttributeError):
        return f"{path} is not a plan this program wrote"
    wanted = _plan_of(_plain([run.spec() for run in preset.runs()]))
    if _contains(wanted, stored_plan) or _contains(stored_plan, wanted):
        return None
    matches = [
        name
        for name, other in sorted(PRESETS.items())
        if _contains(_plan_of(_plain([run.spec() for run in other.runs()])), stored_plan)
    ]
    if matches:
        right = (
            f"it is a plan of preset {' or '.join(matches)}: pass --preset {matches[0]} "
            "(with the same --envs/--models/--seeds/--steps as when it was made)"
        )
    else:
        right = "it matches no preset as given: pass the --preset, --envs, --models, --seeds and --steps that made it"
    return (
        f"{out} holds another plan than preset {preset.name} with these options "
        f"({len(stored_plan)} cells in its plan.yml, {len(wanted)} asked for): {right}, "
        "or leave out --resume/--out to start a new folder"
    )


def resolve_folder(args: argparse.Namespace, preset: Preset) -> tuple[Path, bool]:
    """The results folder of this invocation and whether it is a new one.

    :raises FolderError: with what to pass instead.
    """
    if args.resume is not None:
        out = Path(args.resume)
        if not out.is_dir():
            raise FolderError(
                f"--resume {out}: no such folder; pass a results folder made earlier (ls "
                f"{default_root(args.root)}/{preset.name}-*), or leave out --resume to start a new one"
            )
        if (
            not (out / "plan.yml").is_file()
            and not (out / "runs").is_dir()
            and not (out / run_records.RECORDS_FILE).is_file()
        ):
            raise FolderError(
                f"--resume {out}: not a results folder (no plan.yml, no runs/, no {run_records.RECORDS_FILE}); pass a folder a grid "
                f"wrote, or --out {out} to start a grid there"
            )
    elif args.out is not None:
        out = Path(args.out)
        if args.aggregate_only and not out.is_dir():
            raise FolderError(
                f"--aggregate-only --out {out}: no such folder; pass a folder with finished runs"
            )
    elif args.aggregate_only:
        earlier = sorted(default_root(args.root).glob(f"{preset.name}-*"))
        hint = f" (your latest: --resume {earlier[-1]})" if earlier else ""
        raise FolderError(
            "--aggregate-only needs the folder to aggregate: pass --resume DIR for a folder of your own"
            f"{hint}, or --out results/{preset.name} for the committed results"
        )
    else:
        return new_folder(default_root(args.root), preset.name), True
    if out.exists() and not out.is_dir():
        raise FolderError(f"{out} is a file, not a results folder")
    problem = plan_problem(preset, out)
    if problem:
        raise FolderError(problem)
    return out, False


def _terminate(signum: int, frame: object) -> None:
    raise Terminated(f"signal {signum}")


def main(argv: list[str] | None = None) -> int:
    """Run (or resume) a preset's grid and aggregate it; returns the exit status."""
    imported_at_commit()  # the commit of the code this invocation runs, read once at its start
    args = build_parser().parse_args(argv)
    args.target = None
    if threading.current_thread() is not threading.main_thread():
        return _run(args, argv)
    # `kill <pid>` takes the same path as Ctrl-C: running runs are saved as interrupted.
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return _run(args, argv)
    except KeyboardInterrupt:
        where = f" in {args.target}" if args.target else ""
        again = f"--resume {args.target}" if args.target else "--resume DIR"
        print(
            f"Interrupted. Finished runs are kept{where}; interrupted ones are moved aside and restarted "
            f"with {again}.",
            file=sys.stderr,
        )
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)


def _resume_hint(preset_name: str, out: Path) -> str:
    return (
        f"resume it with: python -m sb3_penguin.experiments.reproduce --preset {preset_name} "
        f"--resume {out} (make reproduce PRESET={preset_name} RESUME={out})"
    )


def _run(args: argparse.Namespace, argv: list[str] | None) -> int:
    preset = filtered(
        PRESETS[args.preset], _list(args.envs), _list(args.models), _seeds(args.seeds), args.steps, args.algo
    )
    try:
        out, new = resolve_folder(args, preset)
    except FolderError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if args.compact and (args.no_aggregate or args.no_diagnostics):
        print(
            "error: --compact needs the aggregation with diagnostics (it writes the records)", file=sys.stderr
        )
        return 2
    runs = preset.runs()
    recorded = {} if new else run_records.recorded(out)
    finished = [run for run in runs if not new and run_is_finished(run, out, recorded)]
    pending: list[Run] = [run for run in runs if new or not run_is_finished(run, out, recorded)]
    print(describe(preset, args.workers, estimate=args.dry_run), flush=True)
    if new:
        note = " (not created: dry run)" if args.dry_run else ""
        print(f"new results folder {out}{note}")
    elif finished:
        print(f"resuming {out}: {len(finished)} of {len(runs)} runs already finished")
    elif out.is_dir():
        print(f"results folder {out}: 0 of {len(runs)} runs already finished")
    else:
        print(f"new results folder {out}{' (not created: dry run)' if args.dry_run else ''}")
    if not args.aggregate_only:
        speeds, note = preset.planning()
        minutes = estimate_minutes(pending, args.workers, speeds)
        print(
            f"  {len(finished)} of {len(runs)} runs already finished there, {len(pending)} to train: estimated "
            f"{minutes:.0f} min ({minutes / 60:.1f} h) on {args.workers} worker(s) {note}",
            flush=True,
        )
    keep_models = args.keep_models or preset.keep_models
    if args.dry_run:
        done = {run.directory(out) for run in finished}
        print(f"  model files kept: {keep_models}; runs in plan order:")
        for run in runs:
            state = "finished" if run.directory(out) in done else "to train"
            envs = f", subprocess envs ({run.cpus} CPUs)" if run.cpus > 1 else ""
            print(f"  {run.condition}/{run.model}/{run.seed}: {run.steps} agent-steps{envs} ({state})")
        return 0
    if new:
        out.mkdir(parents=True)
    args.target = out
    failed = 0
    if not args.aggregate_only:
        try:
            results = run_grid(
                runs,
                out,
                args.workers,
                args.threads,
                executor=args.executor,
                ray_address=args.ray_address,
                keep_models=keep_models,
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
        results_ = aggregate(
            out,
            args.preset,
            command,
            diagnostics=not args.no_diagnostics,
            refresh=args.refresh,
            keep_models=keep_models,
        )
        print(f"{len(results_.records)} finished runs aggregated under {out}: see {out / 'results.md'}")
        for claim in results_.claims:
            print(f"  {claim.key} {claim.verdict}: {claim.claim}")
        if args.compact:
            try:
                moved = compact(out)
            except CompactError as error:
                print(f"error: {error}", file=sys.stderr)
                return 2
            where = f" to {raw_folder(out)}" if moved else ""
            print(f"compacted {out}: {len(moved)} run folders moved{where}")
    print(f"results folder {out}; {_resume_hint(args.preset, out)}", flush=True)
    if failed:
        print(
            f"{failed} run(s) failed: see {out / 'grid.log'}; retry them with --resume {out}",
            file=sys.stderr,
        )
        return 1
    return 0
