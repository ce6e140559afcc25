"""Reproduce the paper: a resumable experiment grid, its aggregation, figures and claims check.

``make reproduce PRESET=quick|medium|paper [WORKERS=N] [EXECUTOR=local|ray]`` runs
:func:`~sb3_penguin.experiments.reproduce.cli.main`.
The pieces, in the order data flows:

- :mod:`~sb3_penguin.experiments.reproduce.presets`: named grids (:data:`PRESETS`) of :class:`Run` cells
  and their budgets;
- :mod:`~sb3_penguin.experiments.reproduce.runner`: :func:`run_grid` on a process pool or Ray, resumable;
- :mod:`~sb3_penguin.experiments.reproduce.diagnostics`: what needs a trained model (equivariance
  error, alpha heatmaps, alpha on decoys);
- :mod:`~sb3_penguin.experiments.reproduce.aggregation`: curves, alpha statistics, the diagnostics
  of every run (cached), the statistics summary;
- :mod:`~sb3_penguin.experiments.reproduce.statistics`: rliable's interval estimates and Welch's tests;
- :mod:`~sb3_penguin.experiments.reproduce.claims`: the paper's claims as tests with a stated rule;
- :mod:`~sb3_penguin.experiments.reproduce.plots`, :mod:`~sb3_penguin.experiments.reproduce.report`: PNGs and ``results.md``;
- :mod:`~sb3_penguin.experiments.reproduce.publish`: :func:`aggregate` writes them all.
"""

from sb3_penguin.experiments.reproduce.cli import main
from sb3_penguin.experiments.reproduce.presets import PRESETS, Preset, Run, Sweep, estimate_minutes, filtered
from sb3_penguin.experiments.reproduce.publish import aggregate
from sb3_penguin.experiments.reproduce.runner import PlanError, check_plan, execute_run, is_finished, run_grid

__all__ = [
    "PRESETS",
    "PlanError",
    "Preset",
    "Run",
    "Sweep",
    "aggregate",
    "check_plan",
    "estimate_minutes",
    "execute_run",
    "filtered",
    "is_finished",
    "main",
    "run_grid",
]
