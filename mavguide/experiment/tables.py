"""The output folder of ``mavguide experiment``: CSV tables appended as rows finish.

An interrupted run loses only the rows in flight; :func:`open_folder` checks
that a folder holds the same settings, repairs a torn last line and returns
the keys already present, so that a rerun resumes.
"""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mavguide.experiment.settings import Settings
from mavguide.jsonfile import JsonFileError, read_json_object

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


class FolderError(Exception):
    """The output folder cannot hold this run (a one-line message)."""


@dataclass(frozen=True)
class CsvTable:
    """An append-only CSV of rows with a key (the resume unit)."""

    path: Path
    fields: tuple[str, ...]
    key_fields: tuple[str, ...]

    def key(self, row: dict) -> tuple[str, ...]:
        return tuple(str(row[f]) for f in self.key_fields)

    def repair(self) -> tuple[set, int]:
        """Drop a torn or malformed tail; return the keys present and lines dropped."""
        if not self.path.exists():
            self.path.write_text(",".join(self.fields) + "\n")
            return set(), 0
        if not self.path.is_file():  # a FIFO would block the read
            raise FolderError(f"{self.path} is not a regular file; use another --out")
        text = self.path.read_text()
        lines = text.splitlines(keepends=True)
        if not lines or lines[0].rstrip("\r\n").split(",") != list(self.fields):
            raise FolderError(f"{self.path} does not have the expected header; use another --out")
        good, rows, dropped = [lines[0]], [], 0
        for line in lines[1:]:
            # A line without its newline was cut mid-write (Ctrl-C, kill, full disk).
            row = self._parse(line) if line.endswith("\n") else None
            if row is not None:
                good.append(line)
                rows.append(row)
            else:
                dropped += 1
        if dropped:
            self.path.write_text("".join(good))
        keys = {self.key(row) for row in rows}
        return keys, dropped

    def _parse(self, line: str) -> dict | None:
        values = next(csv.reader([line]), [])
        if len(values) != len(self.fields):
            return None
        try:
            return {f: from_text(f, v) for f, v in zip(self.fields, values, strict=True)}
        except ValueError:
            return None

    def read(self) -> list[dict]:
        """Every row, typed (floats, ints, text); missing numbers are NaN / None."""
        with self.path.open(newline="") as handle:
            reader = csv.reader(handle)
            next(reader)
            return [{f: from_text(f, v) for f, v in zip(self.fields, values, strict=True)} for values in reader]

    def open_append(self):
        return self.path.open("a", newline="")

    def cells(self, row: dict) -> list[str]:
        """The row as CSV cells in the table's field order (absent fields empty)."""
        return [to_text(row.get(f)) for f in self.fields]


def from_text(name: str, text: str):
    if name in TEXT_FIELDS:
        return text
    if name in INT_FIELDS:
        return int(text) if text else None
    return float(text) if text else float("nan")


def to_text(value) -> str:
    if value is None:
        return ""
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value).replace("\n", " ").replace("\r", " ")


def make_tables(out: Path) -> dict[str, CsvTable]:
    return {
        "results": CsvTable(out / "results.csv", RESULT_FIELDS, RESULT_KEY),
        "convergence": CsvTable(out / "convergence.csv", CONVERGENCE_FIELDS, CONVERGENCE_KEY),
    }


@dataclass(frozen=True)
class Folder:
    """An output folder ready to append to: its tables, the keys done, the lines repaired."""

    tables: dict[str, CsvTable]
    done: dict[str, set]  # table name -> keys of the rows present
    dropped: dict[str, int]  # table name -> torn lines dropped

    @property
    def rows_present(self) -> int:
        return sum(len(keys) for keys in self.done.values())


def open_folder(out: Path, settings: Settings) -> Folder:
    """Prepare ``out`` for ``settings`` (new or resumed); raise :class:`FolderError` if it cannot be."""
    prepare_folder(out, settings)
    tables = make_tables(out)
    done, dropped = {}, {}
    try:
        for name, table in tables.items():
            done[name], dropped[name] = table.repair()
    except UnicodeDecodeError:
        raise FolderError(f"{table.path} is not a text CSV; use another --out") from None
    except OSError as exc:
        raise FolderError(f"cannot write to {out}: {exc.strerror or exc}") from None
    return Folder(tables, done, dropped)


def prepare_folder(out: Path, settings: Settings) -> None:
    """Create ``out`` with ``settings.json``, or check that it holds the same settings."""
    path = out / "settings.json"
    try:
        out.mkdir(parents=True, exist_ok=True)
        if path.exists():
            stored = read_json_object(path, f"--out {out}")
            if stored != settings.to_json():
                raise FolderError(f"{out} holds a run with different settings "
                                  f"({_differences(stored, settings.to_json())}); "
                                  "rerun with the same settings to resume, or use another --out")
        elif (out / "results.csv").exists() or (out / "convergence.csv").exists():
            raise FolderError(f"{out} holds results but no settings.json; use another --out")
        else:
            path.write_text(json.dumps(settings.to_json(), indent=2) + "\n")
    except JsonFileError as exc:
        raise FolderError(f"{exc}; use another --out") from None
    except OSError as exc:
        raise FolderError(f"cannot write to {out}: {exc.strerror or exc}") from None


def _differences(stored: dict, current: dict) -> str:
    names = sorted(set(stored) | set(current))
    diffs = [f"{n}: {stored.get(n)!r} there, {current.get(n)!r} now" for n in names if stored.get(n) != current.get(n)]
    return "; ".join(diffs)
