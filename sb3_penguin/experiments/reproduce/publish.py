"""Write a results folder's outputs: the tables, the figures and ``results.md``, in that order."""

from __future__ import annotations

from pathlib import Path

from sb3_penguin.experiments.reproduce.aggregation import Results, collect, write_tables
from sb3_penguin.experiments.reproduce.plots import plot_all
from sb3_penguin.experiments.reproduce.report import write_report
from sb3_penguin.experiments.reproduce.runner import keeps_model, remove_model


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

    Everything is computed from the run folders; only the diagnostics that need a trained model
    (and the random-action returns) come from ``<out>/cache/`` when it is up to date.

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
    results = collect(out, diagnostics, refresh)
    removed = remove_models(results, keep_models) if diagnostics else 0
    if removed:
        print(
            f"removed {removed} model files (keep_models={keep_models}); their diagnostics are in their records"
        )
    write_tables(results)
    figures = plot_all(results)
    write_report(results, figures, preset_name, command)
    return results
