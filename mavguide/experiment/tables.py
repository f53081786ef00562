"""The output folder of ``mavguide experiment``: ``results.csv`` and ``convergence.csv``, appended as rows
finish, in the resumable results folder of :mod:`mavguide.results_folder` (a rerun resumes)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mavguide.experiment.settings import Settings
from mavguide.results_folder import CsvTable as Table
from mavguide.results_folder import FolderError, ResultsFolder
from mavguide.results_folder import open_folder as open_results_folder

__all__ = ["CONVERGENCE_FIELDS", "RESULT_FIELDS", "CsvTable", "FolderError", "make_tables", "open_folder"]

RESULT_FIELDS = (
    "scenario", "case", "solver", "wind_model", "status", "outcome", "message", "T", "cost", "compute_s",
    "iterations", "nodes", "eps_r", "eps_v", "eps_rx", "eps_ry", "eps_rz", "eps_vx", "eps_vy",
    "eps_vz", "x0", "y0", "z0", "vx0", "vy0", "vz0", "land_x", "land_y",
)
RESULT_KEY = ("scenario", "case", "solver", "wind_model")
CONVERGENCE_FIELDS = (
    "sweep", "variant", "N", "M", "case", "status", "outcome", "T", "iterations",
    "compute_s", "eps_r", "eps_v",
)
CONVERGENCE_KEY = ("sweep", "variant", "N", "M", "case")
INT_FIELDS = ("case", "status", "iterations", "nodes", "N", "M")
TEXT_FIELDS = ("scenario", "solver", "wind_model", "outcome", "message", "sweep", "variant")


@dataclass(frozen=True)
class CsvTable(Table):
    """A table of the experiment: its text and integer columns by name."""

    text_fields: tuple[str, ...] = TEXT_FIELDS
    int_fields: tuple[str, ...] = INT_FIELDS


def make_tables(out: Path) -> dict[str, Table]:
    return {
        "results": CsvTable(out / "results.csv", RESULT_FIELDS, RESULT_KEY),
        "convergence": CsvTable(out / "convergence.csv", CONVERGENCE_FIELDS, CONVERGENCE_KEY),
    }


def open_folder(out: Path, settings: Settings) -> ResultsFolder:
    """Prepare ``out`` for ``settings`` (new or resumed); raise :class:`FolderError` if it cannot be."""
    return open_results_folder(out, settings.to_json(), make_tables(out), "a run")
