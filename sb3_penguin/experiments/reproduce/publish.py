"""Write a results folder's outputs: the run records, the tables, the figures and ``results.md``,
in that order; rebuild them from the committed files alone (:func:`rebuild_report`); or move a
folder's run folders out of it once its records hold everything its report reads (:func:`compact`)."""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

from sb3_penguin.experiments.reproduce.aggregation import (
    Results,
    aggregated_by,
    collect,
    write_run_records,
    write_tables,
)
from sb3_penguin.experiments.reproduce.plots import FIGURES, plot_all
from sb3_penguin.experiments.reproduce.records import RECORDS_FILE, read_records
from sb3_penguin.experiments.reproduce.report import write_report
from sb3_penguin.experiments.reproduce.runner import PlanError, grid_lock, keeps_model, remove_model
from sb3_penguin.experiments.train import remove_empty_parents

#: Where :func:`compact` moves run folders: ``<RAW_ROOT>/<results folder>/runs/...`` (git-ignored).
RAW_ROOT = Path("logs") / "raw"
#: A results folder's git-ignored working state (:mod:`~sb3_penguin.experiments.reproduce.runner`).
WORKING_STATE = ("cache", "staging", "incomplete", ".lock")
#: The tables that a folder's records alone determine: :func:`compact` moves nothing unless a rebuild
#: from the records gives each of them byte for byte. ``results.md`` and ``provenance.json`` also
#: count the run folders present, so they are rewritten after the move.
RECORDED_TABLES = (
    RECORDS_FILE,
    "curves.csv",
    "alpha.csv",
    "runs.csv",
    "summary.csv",
    "alpha_heatmap.csv",
    "claims.json",
    "statistics.json",
)


class CompactError(RuntimeError):
    """A results folder whose run folders cannot leave it as it is."""


def remove_models(results: Results, keep_models: str) -> int:
    """Replace the ``model.zip`` of every run that ``keep_models`` does not keep by its record
    (:func:`~sb3_penguin.experiments.reproduce.runner.remove_model`), with the diagnostics
    aggregation computed. A run without diagnostics keeps its model.

    :return: how many models were removed.
    """
    removed = 0
    for record in results.records:
        if record.model_kept and not keeps_model(record.seed, keep_models):
            if not record.diagnostics:
                print(f"{record.path}: no diagnostics computed, so its model stays")
                continue
            remove_model(
                record.path,
                record.condition,
                record.env_id,
                record.env_kwargs,
                diagnostics=record.diagnostics,
                reason=f"keep_models={keep_models}",
            )
            removed += 1
    return removed


def aggregate(
    out: Path,
    preset_name: str | None = None,
    command: str | None = None,
    diagnostics: bool = True,
    refresh: bool = False,
    keep_models: str = "all",
) -> Results:
    """Write every table, figure and ``results.md`` for the finished runs under ``out``.

    Everything is computed from the run folders, or, for a run whose folder left the tree, read
    from its record (``records.jsonl.gz``, which this rewrites for every run); only the
    diagnostics that need a trained model (and the random-action returns) come from
    ``<out>/cache/`` when it is up to date.

    :param out: the results folder.
    :param preset_name: shown in ``results.md``.
    :param command: the command that made the folder, shown in ``results.md``.
    :param diagnostics: compute equivariance errors, heatmaps, decoy alphas and random-action
        returns (slow-ish: each loads the trained model).
    :param refresh: recompute those instead of reading the cache.
    :param keep_models: ``"all"``, ``"seed0"`` or ``"none"``: after the diagnostics are computed, the
        models of the other runs are replaced by their records (``model_removed.json``).
    """
    keeps_model(0, keep_models)  # an unknown policy fails before anything is computed
    out = Path(out)
    results = collect(out, diagnostics, refresh)
    removed = remove_models(results, keep_models) if diagnostics else 0
    if removed:
        print(
            f"removed {removed} model files (keep_models={keep_models}); their diagnostics are in their records"
        )
    results.made = {
        "preset": preset_name,
        "command": command,
        "written": time.strftime("%Y-%m-%d %H:%M"),
        "aggregated_by": aggregated_by(out),
    }
    if diagnostics:
        write_run_records(results)
    else:
        print(f"--no-diagnostics: {out / RECORDS_FILE} is left as it was (a record holds the diagnostics)")
    write_outputs(results)
    return results


def write_outputs(results: Results, figures: bool = True) -> None:
    """The tables, the figures (or, without ``figures``, the list of those the folder holds) and
    ``results.md`` of ``results``."""
    write_tables(results)
    if figures:
        made = plot_all(results)
        for name, path in made.items():
            # A figure the runs give no data for would show runs that are not there.
            if path is None and (results.out / name).is_file():
                (results.out / name).unlink()
    else:
        made = {name: (results.out / name if (results.out / name).is_file() else None) for name in FIGURES}
    write_report(results, made, results.made.get("preset"), results.made.get("command"))


def made_by(out: Path) -> dict[str, Any]:
    """How ``<out>/provenance.json`` says the folder's report was made: ``preset``, ``command``,
    ``written`` and ``aggregated_by``.

    :raises FileNotFoundError: without ``provenance.json``.
    """
    provenance = json.loads((Path(out) / "provenance.json").read_text())
    return {**(provenance.get("report") or {}), "aggregated_by": provenance.get("aggregated_by") or {}}


def rebuild_report(out: Path, figures: bool = True) -> Results:
    """Rebuild the tables, the figures and ``results.md`` of a results folder from what it holds:
    its runs (``records.jsonl.gz``, and any run folder still there), ``plan.yml`` and
    ``provenance.json``, which gives the header (the command, the date, the aggregating commit).
    Nothing is trained, no model is loaded and no env is stepped for a recorded run.

    On a folder whose raw runs left the tree this writes what the committed files say; run on the
    committed files, it gives the committed report (``tests/test_records.py``).

    :param out: the results folder.
    :param figures: draw the figures; without, ``results.md`` lists the figures the folder holds.
    """
    out = Path(out)
    made = made_by(out)
    results = collect(out, diagnostics=True)
    results.made = made
    write_run_records(results)
    write_outputs(results, figures)
    return results


def compact_copy(out: Path, target: Path) -> Path:
    """Copy ``out`` to ``target`` without its run folders and its working state: what a compacted
    results folder holds.

    :return: ``target``.
    """
    shutil.copytree(Path(out), target, ignore=shutil.ignore_patterns("runs", *WORKING_STATE))
    return target


def raw_folder(out: Path, raw_root: Path = RAW_ROOT) -> Path:
    """Where :func:`compact` moves the run folders of ``out``: ``<raw_root>/<out>``, with ``out``
    relative to the working directory and below ``results/`` (``results/medium`` gives
    ``logs/raw/medium``, as the stability screen names its raw folder), else ``<raw_root>/<out's name>``."""
    resolved = Path(out).resolve()
    try:
        relative = resolved.relative_to(Path.cwd().resolve())
    except ValueError:
        relative = Path(resolved.name)
    if relative.parts[:1] == ("results",) and len(relative.parts) > 1:
        relative = relative.relative_to("results")
    return Path(raw_root) / relative


def compact(out: Path, raw_root: Path = RAW_ROOT) -> list[Path]:
    """Move every run folder of the results folder ``out`` (``runs/<condition>/<model>/<seed>/``:
    ``config.yml``, ``cell.yml``, ``monitor.csv``, ``progress.csv``, the tensorboard events and the
    model) to :func:`raw_folder`, leaving the records, the tables, the figures and ``results.md``.

    Nothing moves unless every run folder is recorded in ``records.jsonl.gz`` and a rebuild from
    the records alone (:func:`rebuild_report` on a :func:`compact_copy`) gives each of
    :data:`RECORDED_TABLES` as the folder holds it. After the move, ``results.md`` and
    ``provenance.json`` are rebuilt (they count the run folders and models in the folder).

    :param out: a results folder that :func:`aggregate` wrote, with diagnostics.
    :param raw_root: where the run folders go.
    :return: the run folders, where they are now.
    :raises CompactError: naming what is missing or differs, or a grid that holds the folder's
        lock; then nothing has moved.
    """
    out = Path(out)
    try:
        with grid_lock(out):
            return _compact(out, raw_root)
    except PlanError as error:  # the lock is held: a grid is training into the folder
        raise CompactError(str(error)) from error


def _compact(out: Path, raw_root: Path) -> list[Path]:
    recorded = {row["run_dir"] for row in read_records(out)}
    if not recorded:
        raise CompactError(f"{out} has no {RECORDS_FILE}: aggregate it first (--aggregate-only)")
    run_dirs = sorted(path for path in (out / "runs").glob("*/*/*") if path.is_dir())
    unrecorded = [path for path in run_dirs if path.relative_to(out).as_posix() not in recorded]
    if unrecorded:
        raise CompactError(
            f"{len(unrecorded)} run folders of {out} are not in its {RECORDS_FILE} (first: {unrecorded[0]}): "
            "aggregate it first (--aggregate-only); an unfinished run has no record"
        )
    with tempfile.TemporaryDirectory() as tmp:
        copy = compact_copy(out, Path(tmp) / out.name)
        rebuild_report(copy, figures=False)
        differ = [
            name
            for name in RECORDED_TABLES
            if (out / name).is_file() and (copy / name).read_bytes() != (out / name).read_bytes()
        ]
    if differ:
        raise CompactError(
            f"{out}: rebuilt from {RECORDS_FILE} alone, {', '.join(differ)} differ from the folder's: "
            "aggregate it again (--aggregate-only) and compact then"
        )
    target = raw_folder(out, raw_root)
    clashes = [path for path in run_dirs if (target / path.relative_to(out)).exists()]
    if clashes:
        raise CompactError(f"{target / clashes[0].relative_to(out)} exists already: move it away first")
    moved = []
    for path in run_dirs:
        destination = target / path.relative_to(out)
        destination.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(path, destination)
        remove_empty_parents(path.parent, out)
        moved.append(destination)
    if run_dirs:
        rebuild_report(out, figures=False)
    return moved
