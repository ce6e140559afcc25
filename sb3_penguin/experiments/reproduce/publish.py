"""Write a results folder's outputs: the tables, the figures and ``results.md``, in that order."""

from __future__ import annotations

from pathlib import Path

from sb3_penguin.experiments.reproduce.aggregation import Results, collect, write_tables
from sb3_penguin.experiments.reproduce.plots import plot_all
from sb3_penguin.experiments.reproduce.report import write_report


def aggregate(
    out: Path, preset_name: str | None = None, command: str | None = None, diagnostics: bool = True
) -> Results:
    """Write every table, figure and ``results.md`` for the finished runs under ``out``.

    :param out: the results folder.
    :param preset_name: shown in ``results.md``.
    :param command: the command that made the folder, shown in ``results.md``.
    :param diagnostics: compute equivariance errors, heatmaps and random-action returns (slow-ish:
        each loads the trained model).
    """
    results = collect(out, diagnostics)
    write_tables(results)
    figures = plot_all(results)
    write_report(results, figures, preset_name, command)
    return results
