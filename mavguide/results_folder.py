"""The resumable results folder of the experiment and the campaign: ``settings.json`` and CSV tables.

Rows are appended and flushed as they finish, so a run that stops (Ctrl-C, kill -9, a full
disk) loses only the rows in flight. :func:`open_folder` checks that the folder holds the same
settings (or writes them), repairs each table (:meth:`CsvTable.repair`: a torn or malformed line
and the later copies of a key are dropped) and returns the keys present, so that a rerun of the
command resumes without a row twice.
"""
from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from mavguide.jsonfile import JsonFileError, read_json_object

__all__ = ["CsvTable", "FolderError", "ResultsFolder", "open_folder", "to_text"]


class FolderError(Exception):
    """The folder cannot hold these results (a one-line message)."""


@dataclass(frozen=True)
class CsvTable:
    """An append-only CSV of rows with a key (the resume unit); columns are numbers unless named text or int."""

    path: Path
    fields: tuple[str, ...]
    key_fields: tuple[str, ...]
    text_fields: tuple[str, ...] = ()
    int_fields: tuple[str, ...] = ()

    def key(self, row: dict[str, Any]) -> tuple[str, ...]:
        return tuple(str(row[f]) for f in self.key_fields)

    def value(self, name: str, text: str) -> Any:
        """The cell ``text`` of column ``name`` typed: text, an int (None if empty), a float (NaN if empty)."""
        if name in self.text_fields:
            return text
        if name in self.int_fields:
            return int(text) if text else None
        return float(text) if text else float("nan")

    def parse(self, values: list[str]) -> dict[str, Any]:
        return {f: self.value(f, v) for f, v in zip(self.fields, values, strict=True)}

    def cells(self, row: dict[str, Any]) -> list[str]:
        """The row as CSV cells in the table's field order (absent fields empty)."""
        return [to_text(row.get(f)) for f in self.fields]

    def read(self) -> list[dict[str, Any]]:
        """Every row, typed."""
        with self.path.open(newline="") as handle:
            reader = csv.reader(handle)
            next(reader)
            return [self.parse(values) for values in reader]

    def open_append(self) -> IO[str]:
        return self.path.open("a", newline="")

    def repair(self) -> tuple[set[tuple[str, ...]], int]:
        """Keep the whole rows (the first of a key, should one appear twice); the keys present, lines dropped."""
        header = ",".join(self.fields) + "\n"
        if not self.path.exists():
            self.path.write_text(header)
            return set(), 0
        if not self.path.is_file():  # a FIFO would block the read
            raise FolderError(f"{self.path} is not a regular file; use another --out")
        text = self.path.read_bytes().decode()
        lines = text.splitlines(keepends=True)
        if not lines or lines[0].rstrip("\r\n").split(",") != list(self.fields):
            raise FolderError(f"{self.path} does not have the expected header; use another --out")
        good, keys, dropped = [lines[0]], set(), 0
        for line in lines[1:]:
            # A line without its newline was cut mid-write (Ctrl-C, kill, full disk).
            key = self._key_of(line) if line.endswith("\n") else None
            if key is None or key in keys:
                dropped += 1
                continue
            good.append(line)
            keys.add(key)
        if dropped:
            _rewrite(self.path, text, "".join(good))
        return keys, dropped

    def _key_of(self, line: str) -> tuple[str, ...] | None:
        values = next(csv.reader([line]), [])
        if len(values) != len(self.fields):
            return None
        try:
            return self.key(self.parse(values))
        except ValueError:
            return None


def _rewrite(path: Path, text: str, kept: str) -> None:
    """``path`` holding ``kept`` rather than ``text``, losing nothing if the disk is full: a cut tail
    is truncated in place, anything else written beside and renamed over."""
    if text.startswith(kept):
        os.truncate(path, len(kept.encode()))
        return
    spare = path.with_name(path.name + ".repair")
    spare.write_text(kept)
    os.replace(spare, path)


def to_text(value: Any) -> str:
    """A CSV cell: empty for None, the exact ``repr`` of a float, text on one line."""
    if value is None:
        return ""
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value).replace("\n", " ").replace("\r", " ")


@dataclass(frozen=True)
class ResultsFolder:
    """A folder ready to append to: its tables, the keys done, the lines repaired."""

    path: Path
    tables: dict[str, CsvTable]
    done: dict[str, set[tuple[str, ...]]]  # table name -> keys of the rows present
    dropped: dict[str, int]  # table name -> torn lines dropped

    @property
    def rows_present(self) -> int:
        return sum(len(keys) for keys in self.done.values())


def open_folder(out: Path, settings: dict[str, Any], tables: dict[str, CsvTable], what: str) -> ResultsFolder:
    """Prepare ``out`` for ``settings`` (new or resumed); ``what`` names its kind in errors ("a campaign")."""
    try:
        _check_settings(out, settings, tables, what)
        done, dropped = {}, {}
        for name, table in tables.items():
            try:
                done[name], dropped[name] = table.repair()
            except UnicodeDecodeError:
                raise FolderError(f"{table.path} is not a text CSV; use another --out") from None
    except JsonFileError as exc:
        raise FolderError(f"{exc}; use another --out") from None
    except OSError as exc:
        raise FolderError(f"cannot write to {out}: {exc.strerror or exc}") from None
    return ResultsFolder(out, tables, done, dropped)


def _check_settings(out: Path, settings: dict[str, Any], tables: dict[str, CsvTable], what: str) -> None:
    """Create ``out`` with ``settings.json``, or check that it holds the same settings."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "settings.json"
    if path.exists():
        stored = read_json_object(path, f"--out {out}")
        if stored != settings:
            raise FolderError(f"{out} holds {what} with other settings ({_differences(stored, settings)}); "
                              "rerun with the same settings to resume, or use another --out")
    elif any(table.path.exists() for table in tables.values()):
        raise FolderError(f"{out} holds results but no settings.json; use another --out")
    else:
        path.write_text(json.dumps(settings, indent=2) + "\n")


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
