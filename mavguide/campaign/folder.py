"""The campaign folder: ``settings.json``, ``results.csv`` (one row per run) and ``runs/NNNNNN/``.

Rows are appended and flushed as runs end; :func:`open_folder` checks that the
folder holds the same settings, drops a torn last line and returns the runs
already done, so that a rerun of the command resumes without a row twice.
Beside each row, ``runs/NNNNNN/`` holds the run's ``inputs.json`` (enough to fly
it again), ``result.json`` (the plant's touchdown line, the node's summary, where the
wall time went, their messages), ``wind.json`` (the gusts flown) and, with
``--telemetry``, ``telemetry/`` (the node's telemetry log).
"""
from __future__ import annotations

import csv
import json
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mavguide.campaign.dispersions import Dispersions, RunInputs
from mavguide.campaign.task import RESULT_FIELDS, RunResult
from mavguide.jsonfile import read_json_object
from mavguide.results_folder import CsvTable, FolderError
from mavguide.results_folder import open_folder as open_results_folder

__all__ = ["FORMAT", "CampaignFolder", "FolderError", "open_folder", "settings_json"]

FORMAT = 1
TEXT_FIELDS = ("status", "message", "wind", "wind_model", "fault")
INT_FIELDS = ("run", "plans", "saturated_steps", "node_exit", "plant_exit", "gust_seed", "vehicle_seed")


def settings_json(seed: int, dispersions: Dispersions) -> dict[str, Any]:
    """What determines every number of a campaign (the run count does not: a rerun may extend it)."""
    return {"format": FORMAT, "seed": seed, "dispersions": dispersions.to_json()}


def results_table(out: Path) -> CsvTable:
    """``results.csv``: one row per run, keyed by the run number."""
    return CsvTable(out / "results.csv", RESULT_FIELDS, ("run",), TEXT_FIELDS, INT_FIELDS)


@dataclass(frozen=True)
class CampaignFolder:
    path: Path
    done: frozenset[int]  # runs with a row
    dropped: int  # torn lines repaired

    @property
    def table(self) -> CsvTable:
        return results_table(self.path)

    @property
    def results(self) -> Path:
        return self.table.path

    def run_dir(self, k: int) -> Path:
        return self.path / "runs" / f"{k:06d}"

    def inputs(self, k: int) -> RunInputs:
        path = self.run_dir(k) / "inputs.json"
        try:
            return RunInputs.from_json(read_json_object(path, f"run {k}"))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise FolderError(f"cannot read the inputs of run {k} from {path}: {exc}") from None

    @contextmanager
    def appending(self) -> Iterator[tuple[Any, Any]]:
        """``(csv writer, file)`` of ``results.csv`` open to append rows; a failed write is a FolderError."""
        try:
            handle = self.table.open_append()
        except OSError as exc:
            raise self.write_error(exc) from None
        failed = False
        try:
            yield csv.writer(handle, lineterminator="\n"), handle
        except BaseException:
            failed = True
            raise
        finally:
            try:
                handle.close()
            except OSError as exc:  # the row that did not fit: its torn line is dropped at the resume
                if not failed:
                    raise self.write_error(exc) from None

    def write_error(self, exc: OSError) -> FolderError:
        """The one line of a write that failed (a full disk): what is saved stays, a rerun resumes."""
        return FolderError(f"cannot write to {self.path}: {exc.strerror or exc}; the runs with a row in "
                           f"{self.results} are saved, rerun the same command to resume")

    def save(self, inputs: RunInputs, result: RunResult, writer, handle) -> None:
        """The run's files, then its row (the row is the mark of a finished run); FolderError if they
        cannot be written."""
        try:
            self._save(inputs, result, writer, handle)
        except OSError as exc:
            raise self.write_error(exc) from None

    def _save(self, inputs: RunInputs, result: RunResult, writer, handle) -> None:
        folder = self.run_dir(inputs.run)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "inputs.json").write_text(json.dumps(inputs.to_json(), indent=1) + "\n")
        (folder / "result.json").write_text(json.dumps(
            {"row": result.row, "touchdown": result.touchdown, "summary": result.summary,
             "timings": result.timings, "node_stderr": result.node_stderr, "plant_stderr": result.plant_stderr},
            indent=1, default=str) + "\n")
        if result.wind is not None:
            (folder / "wind.json").write_text(json.dumps(result.wind) + "\n")
        write_files(folder / "telemetry", result.files)
        writer.writerow(self.table.cells(result.row))
        handle.flush()

    def read(self) -> list[dict[str, Any]]:
        return self.table.read()


def write_files(folder: Path, files: dict[str, bytes]) -> None:
    """A run's files (its telemetry log, as the worker sent it) under ``folder``, by their relative paths."""
    for name, data in files.items():
        path = (folder / name).resolve()
        if folder.resolve() not in path.parents:
            raise FolderError(f"refusing to write {name!r} outside {folder}")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)


def open_folder(out: Path, settings: dict[str, Any]) -> CampaignFolder:
    """Prepare ``out`` for a campaign of ``settings`` (new or resumed)."""
    folder = open_results_folder(out, settings, {"results": results_table(out)}, "a campaign")
    return CampaignFolder(out, frozenset(int(key[0]) for key in folder.done["results"]), folder.dropped["results"])
