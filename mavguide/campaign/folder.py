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
import math
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mavguide.campaign.dispersions import Dispersions, RunInputs
from mavguide.campaign.task import RESULT_FIELDS, RunResult
from mavguide.jsonfile import JsonFileError, read_json_object

__all__ = ["FORMAT", "CampaignFolder", "FolderError", "open_folder", "settings_json"]

FORMAT = 1
TEXT_FIELDS = ("status", "message", "wind", "wind_model")
INT_FIELDS = ("run", "plans", "saturated_steps", "node_exit", "plant_exit", "gust_seed", "vehicle_seed")


class FolderError(Exception):
    """The folder cannot hold this campaign (a one-line message)."""


def settings_json(seed: int, dispersions: Dispersions) -> dict[str, Any]:
    """What determines every number of a campaign (the run count does not: a rerun may extend it)."""
    return {"format": FORMAT, "seed": seed, "dispersions": dispersions.to_json()}


@dataclass(frozen=True)
class CampaignFolder:
    path: Path
    done: frozenset[int]  # runs with a row
    dropped: int  # torn lines repaired

    @property
    def results(self) -> Path:
        return self.path / "results.csv"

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
            handle = self.results.open("a", newline="")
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
        writer.writerow([to_text(result.row.get(name)) for name in RESULT_FIELDS])
        handle.flush()

    def read(self) -> list[dict[str, Any]]:
        with self.results.open(newline="") as handle:
            reader = csv.reader(handle)
            next(reader)
            return [parse(values) for values in reader]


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
    try:
        out.mkdir(parents=True, exist_ok=True)
        path = out / "settings.json"
        if path.exists():
            stored = read_json_object(path, f"--out {out}")
            if stored != settings:
                raise FolderError(f"{out} holds a campaign with other settings ({_differences(stored, settings)}); "
                                  "rerun with the same settings to resume, or use another --out")
        elif (out / "results.csv").exists():
            raise FolderError(f"{out} holds results but no settings.json; use another --out")
        else:
            path.write_text(json.dumps(settings, indent=2) + "\n")
        done, dropped = _repair(out / "results.csv")
    except JsonFileError as exc:
        raise FolderError(f"{exc}; use another --out") from None
    except UnicodeDecodeError:
        raise FolderError(f"{out / 'results.csv'} is not a text CSV; use another --out") from None
    except OSError as exc:
        raise FolderError(f"cannot write to {out}: {exc.strerror or exc}") from None
    return CampaignFolder(out, frozenset(done), dropped)


def _repair(path: Path) -> tuple[set[int], int]:
    """Keep the whole rows (the first of a run, should one appear twice); the runs present, lines dropped."""
    header = ",".join(RESULT_FIELDS) + "\n"
    if not path.exists():
        path.write_text(header)
        return set(), 0
    if not path.is_file():  # a FIFO would block the read
        raise FolderError(f"{path} is not a regular file; use another --out")
    text = path.read_bytes().decode()
    lines = text.splitlines(keepends=True)
    if not lines or lines[0] != header:
        raise FolderError(f"{path} does not have the expected header; use another --out")
    good, done, dropped = [header], set(), 0
    for line in lines[1:]:
        values = next(csv.reader([line]), []) if line.endswith("\n") else []
        run = _run_of(values)
        if run is None or run in done:
            dropped += 1
            continue
        good.append(line)
        done.add(run)
    if dropped:
        _rewrite(path, text, "".join(good))
    return done, dropped


def _rewrite(path: Path, text: str, kept: str) -> None:
    """``path`` holding ``kept`` rather than ``text``, losing nothing if the disk is full: a cut tail
    is truncated in place, anything else written beside and renamed over."""
    if text.startswith(kept):
        os.truncate(path, len(kept.encode()))
        return
    spare = path.with_name(path.name + ".repair")
    spare.write_text(kept)
    os.replace(spare, path)


def _run_of(values: list[str]) -> int | None:
    if len(values) != len(RESULT_FIELDS):
        return None
    try:
        parse(values)
        return int(values[0])
    except ValueError:
        return None


def parse(values: list[str]) -> dict[str, Any]:
    row: dict[str, Any] = {}
    for name, text in zip(RESULT_FIELDS, values, strict=True):
        if name in TEXT_FIELDS:
            row[name] = text
        elif name in INT_FIELDS:
            row[name] = int(text) if text else None
        else:
            row[name] = float(text) if text else math.nan
    return row


def to_text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value).replace("\n", " ").replace("\r", " ")


def _differences(stored: dict, current: dict, prefix: str = "") -> str:
    diffs = []
    for name in sorted(set(stored) | set(current)):
        a, b = stored.get(name), current.get(name)
        if isinstance(a, dict) and isinstance(b, dict):
            inner = _differences(a, b, f"{prefix}{name}.")
            diffs += [inner] if inner else []
        elif a != b:
            diffs.append(f"{prefix}{name}: {a!r} there, {b!r} now")
    return "; ".join(diffs)
