"""Settings of ``mavguide experiment``: what determines the numbers, and the solvers compared.

Every other module of the experiment imports its names from here; this module
imports none of them, and no numerics (``--help`` reads it).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

from mavguide.defaults import WIND_MODEL, WIND_MODEL_NAMES

SETTINGS_FORMAT = 2  # 2: the wind model, the split reference

# Random stream of the convergence cases: apart from the scenarios' 0, 1, 2.
CONVERGENCE_STREAM = 10

SOLVERS = ("alg1-paper", "alg1-default", "reference", "reference-split")
ALG1_VARIANTS = ("alg1-paper", "alg1-default")
#: ``reference``: one collocation across the gust jumps (our bvp4c); ``reference-split``: one
#: segment per gust piece (:func:`~mavguide.reference.bvp.solve_reference_split`), the accurate one.
REFERENCE_SOLVERS = ("reference", "reference-split")
SOLVER_LABELS = {
    "alg1-paper": "Alg. 1, paper variant",
    "alg1-default": "Alg. 1, our default",
    "reference": "reference (solve_bvp)",
    "reference-split": "split reference",
}

# Outcome of a row: "ok" (converged / ran its N iterations), "not_converged"
# (reference: tolerance not met, last iterate kept and evaluated, like bvp4c's
# warning), "failed" (no usable solution: listed in the report, never dropped).
USABLE = ("ok", "not_converged")

# Upper bounds of the sizes. A run holds its task list in memory (about 170
# bytes a task: 9 per case of the tables, 4 per convergence case), so 1e5 of
# each take about 220 MB, and days of compute on two cores; beyond that, a
# typo (an extra zero) would exhaust the memory before the first case.
MAX_RUNS = 100_000
MAX_WORKERS = 256
MAX_N = 10_000  # linear solutions per plan (the paper sweeps 1..100)
MAX_M = 1_000_000  # time nodes per plan (the paper sweeps 10..1e4)


@dataclass(frozen=True)
class Preset:
    """Sizes of a run that a flag can override one by one."""

    runs: int
    convergence_runs: int
    n_values: tuple[int, ...]
    m_values: tuple[int, ...]


QUICK = Preset(runs=20, convergence_runs=20, n_values=(1, 2, 3, 5, 10, 20, 50, 100),
               m_values=(10, 30, 100, 300, 1000, 3000))
FULL = Preset(runs=1000, convergence_runs=1000,
              n_values=(1, 2, 3, 4, 5, 6, 8, 10, 15, 20, 30, 50, 70, 100),
              m_values=(10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000))


@dataclass(frozen=True)
class Settings:
    """Everything that determines the numbers; stored as ``settings.json``.

    The number of workers is not a setting: it changes no number.
    """

    runs: int
    seed: int
    scenarios: tuple[str, ...]
    convergence: bool
    convergence_runs: int
    n_values: tuple[int, ...]
    m_values: tuple[int, ...]
    table_N: int = 50  # Algorithm 1 for Tables 2-4 (the paper's choice)
    table_M: int = 1000
    sweep_M: int = 100  # M held fixed while N varies (Fig. 2)
    sweep_N: int = 100  # N held fixed while M varies (Fig. 3)
    convergence_scenario: str = "any"
    #: How the gusts enter the drag in every table; Algorithm 1 is also run under the other
    #: models on the gusty scenarios, for the report's wind-model comparison.
    wind_model: str = WIND_MODEL
    format: int = SETTINGS_FORMAT

    def __post_init__(self):
        if self.wind_model not in WIND_MODEL_NAMES:
            raise ValueError(f"unknown wind model {self.wind_model!r} (choose from {', '.join(WIND_MODEL_NAMES)})")

    @property
    def other_wind_models(self) -> tuple[str, ...]:
        return tuple(m for m in WIND_MODEL_NAMES if m != self.wind_model)

    def to_json(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}
