"""Reproduce the paper: a resumable experiment grid, its aggregation, figures and claims check.

``make reproduce PRESET=quick|paper [WORKERS=N]`` runs :func:`~sb3_penguin.reproduce.cli.main`.
The pieces, in the order data flows:

- :mod:`~sb3_penguin.reproduce.presets`: named grids (:data:`PRESETS`) of :class:`Run` cells
  and their budgets;
- :mod:`~sb3_penguin.reproduce.runner`: :func:`run_grid` on a process pool or Ray, resumable;
- :mod:`~sb3_penguin.reproduce.aggregation`: curves, alpha statistics, equivariance errors,
  heatmaps (:func:`aggregate` writes everything);
- :mod:`~sb3_penguin.reproduce.claims`: the paper's claims as tests with a stated rule;
- :mod:`~sb3_penguin.reproduce.plots`, :mod:`~sb3_penguin.reproduce.report`: PNGs and ``results.md``.
"""

from sb3_penguin.reproduce.aggregation import aggregate
from sb3_penguin.reproduce.cli import main
from sb3_penguin.reproduce.presets import PRESETS, Preset, Run, Sweep, estimate_minutes, filtered
from sb3_penguin.reproduce.runner import PlanError, check_plan, execute_run, is_finished, run_grid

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
