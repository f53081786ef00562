"""``mavguide experiment``: the paper's Section 5 Monte Carlo (Figs. 2-12, Tables 2-4).

Modules, each importing only those above it:

- :mod:`~mavguide.experiment.settings`: :class:`Settings`, the presets, the solvers compared;
- :mod:`~mavguide.experiment.cases`: the random cases and the tasks that solve them;
- :mod:`~mavguide.experiment.tables`: the CSV tables of the output folder and the resume;
- :mod:`~mavguide.experiment.pool`: the tasks on the Dask executor (:mod:`mavguide.executor`);
- :mod:`~mavguide.experiment.report`, :mod:`~mavguide.experiment.plots`: ``report.md``, the PNGs;
- :mod:`~mavguide.experiment.run`: :func:`run_experiment`, all of it in one call.

The command line is :mod:`mavguide.cli.experiment`.
"""
from mavguide.experiment.cases import BatchTask, Case, CaseTask, SweepTask, build_tasks, draw_case
from mavguide.experiment.pool import Progress
from mavguide.experiment.run import ExperimentResult, run_experiment
from mavguide.experiment.settings import (
    ALG1_VARIANTS,
    FULL,
    MAX_M,
    MAX_N,
    MAX_RUNS,
    MAX_WORKERS,
    QUICK,
    SOLVER_LABELS,
    SOLVERS,
    USABLE,
    Preset,
    Settings,
    alg1_options,
)
from mavguide.experiment.tables import CsvTable, FolderError

__all__ = [
    "ALG1_VARIANTS", "FULL", "MAX_M", "MAX_N", "MAX_RUNS", "MAX_WORKERS", "QUICK", "SOLVERS",
    "SOLVER_LABELS", "USABLE", "BatchTask", "Case", "CaseTask", "CsvTable", "ExperimentResult", "FolderError",
    "Preset", "Progress", "Settings", "SweepTask", "alg1_options", "build_tasks", "draw_case",
    "run_experiment",
]
