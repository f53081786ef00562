"""The exported CSV and .tlog files.

The appenders keep their records in memory until :meth:`flush`, then write them
in one call.  :class:`AppenderPool` keeps at most ``max_open`` CSV and tlog files open (the
least recently used is closed, and reopened in append mode when needed) and
creates at most ``max_files`` of them.
"""
from __future__ import annotations

import csv
import json
import logging
import os
import struct
from collections import OrderedDict
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any

from mavguide.telemetry.record.csvrow import NUMBERS, Shape, cell, shaped_row

log = logging.getLogger(__name__)

TLOG_STAMP = struct.Struct(">Q")  # microseconds since the Unix epoch, big-endian
def tlog_record(stamp_s: float, packet: bytes) -> bytes:
    """One .tlog record: 8-byte big-endian µs timestamp, then the packet."""
    return TLOG_STAMP.pack(int(round(stamp_s * 1e6))) + packet


class _Appender:
    """What every log file shares: flush often, fsync and close at the end."""

    _file: IO[Any]  # opened by each subclass's __init__ (text or binary)

    def flush(self) -> None:
        self._file.flush()

    def close(self, sync: bool = True) -> None:
        """Flush and close; ``sync``: fsync first (the pool's evictions do not, for speed)."""
        self.flush()
        if sync:
            os.fsync(self._file.fileno())
        self._file.close()


class _HeldAppender(_Appender):
    """An appender whose records reach the file only on :meth:`flush`."""

    _joiner: str | bytes  # joins the held records: str for text files, bytes for binary
    _held: list
    held_bytes: int

    def _hold(self, record) -> None:
        self._held.append(record)
        self.held_bytes += len(record)

    def flush(self) -> None:
        if self._held:
            self._file.write(self._joiner.join(self._held))
            self._held.clear()
            self.held_bytes = 0
        self._file.flush()


class TlogAppender(_HeldAppender):
    """An append-only .tlog."""

    _joiner = b""

    def __init__(self, path: Path):
        self.path = path
        self._file = open(path, "ab")
        self._held: list[bytes] = []
        self.held_bytes = 0

    def write(self, stamp_s: float, packet: bytes) -> None:
        self._hold(tlog_record(stamp_s, packet))


def flatten(value, prefix: str = "", out: dict | None = None) -> dict:
    """Flatten nested dicts and lists: ``{"p": [1, 2]}`` -> ``{"p.0": 1, "p.1": 2}``.

    Empty lists and dicts stay as values.
    """
    out = {} if out is None else out
    items: Iterable[tuple[Any, Any]]
    if type(value) is dict and value:
        items = value.items()
    elif type(value) is list and value:
        items = enumerate(value)
    else:
        out[prefix or "value"] = value
        return out
    for k, v in items:
        name = f"{prefix}.{k}" if prefix else str(k)
        if (type(v) is dict or type(v) is list) and v:  # one level of calls per nesting level
            flatten(v, name, out)
        else:
            out[name] = v
    return out


#: The CSV columns after the payload's: the publishing session and its publisher.
IDENTITY_COLUMNS = ("zid", "eid")


class CsvAppender(_HeldAppender):
    """One CSV per topic: ``rx``, ``ts``, the flattened fields of the first row, ``zid``, ``eid``, ``extra``.

    ``zid`` and ``eid`` name the publishing session and its publisher (empty when the
    sample carried no source info).  The columns are fixed by the file's header (the
    first row's fields); fields a later row adds go, as JSON, in the ``extra`` column,
    so nothing is lost and every row has every column.  ``columns=...`` reopens a file
    this process closed.
    """

    _joiner = ""

    def __init__(self, path: Path, columns: list[str] | None = None):
        self.path = path
        self.columns: list[str] | None = columns
        self._cells = self.columns[2:-3] if self.columns else []
        self._known: set[str] = set(self._cells)
        self._file = open(path, "a", encoding="utf-8", newline="")
        self._held: list[str] = []
        self.held_bytes = 0
        self._shape: Shape | None = None  # set by the first row this appender writes in the columns' order
        self._csv = csv.writer(_HeldRows(self), lineterminator="\n")  # rows straight into the held list

    def write(self, rx: float, ts: float | None, payload: dict, zid: str | None = None,
              eid: int | None = None) -> None:
        self.write_row(f"{rx!r},{'' if ts is None else repr(ts)},", payload, zid, eid)

    def write_row(self, times: str, payload: dict, zid: str | None = None, eid: int | None = None) -> None:
        """:meth:`write` with ``rx`` and ``ts`` as the row's text already: ``"<rx>,<ts>,"``."""
        if self._shape is not None:
            line = shaped_row(self._shape, times, payload, (zid, eid))
            if line is not None:
                self._hold(line)
                return
        head = times.split(",", 2)[:2]
        identity = ["" if zid is None else zid, "" if eid is None else eid]
        flat = flatten(payload)
        if self.columns is None:
            self.columns = ["rx", "ts", *flat, *IDENTITY_COLUMNS, "extra"]
            self._known = set(flat)
            self._cells = list(flat)
            self._csv.writerow(self.columns)
        if self._shape is None and list(flat) == self._cells:
            self._shape = Shape.of(payload)  # later rows shaped like this one take the short way
        # Numbers go to the csv writer as they are (it writes floats with repr, like cell).
        row = head + [v if type(v) in NUMBERS else cell(v) for v in map(flat.get, self._cells)] + identity
        if flat.keys() == self._known:
            row.append("")
        else:
            extra = {k: v for k, v in flat.items() if k not in self._known}
            row.append(json.dumps(extra, default=repr) if extra else "")
        self._csv.writerow(row)

class _HeldRows:
    """The csv writer's file: each row it writes is held by the appender."""

    __slots__ = ("write",)

    def __init__(self, appender: _HeldAppender):
        self.write = appender._hold


class AppenderPool:
    """The CSV and tlog appenders of one directory, few of them open at once.

    Parameters
    ----------
    out : Path
        The directory.
    max_open : int
        Most files open at once; the least recently used is flushed and
        closed, and reopened in append mode on its next record (records are
        never lost or reordered: one thread writes, a file is flushed before
        it is closed).
    max_files : int
        Most distinct files created; a record for a further file is refused
        (:meth:`get` returns None) and a warning is logged once.
    """

    def __init__(self, out: Path, max_open: int, max_files: int):
        self.out = out
        self.max_open = max_open
        self.max_files = max_files
        self._open: OrderedDict[str, CsvAppender | TlogAppender] = OrderedDict()
        self._columns: dict[str, list[str] | None] = {}  # every file known: its CSV header
        self.refused = 0

    def get(self, name: str) -> CsvAppender | TlogAppender | None:
        """The appender of file ``name``, opened if needed; None when refused."""
        appender = self._open.get(name)
        if appender is not None:
            self._open.move_to_end(name)
            return appender
        if name not in self._columns and len(self._columns) >= self.max_files:
            if not self.refused:
                log.warning("file limit of %d reached: %s and further new files refused; "
                            "their samples are in the JSONL only", self.max_files, name)
            self.refused += 1
            return None
        while len(self._open) >= self.max_open:
            self._close(self._open.popitem(last=False)[1], sync=False)
        path = self.out / name
        appender = TlogAppender(path) if name.endswith(".tlog") else CsvAppender(path, self._columns.get(name))
        self._columns[name] = getattr(appender, "columns", None)
        self._open[name] = appender
        return appender

    def _close(self, appender: CsvAppender | TlogAppender, sync: bool) -> None:
        appender.close(sync=sync)
        self._columns[appender.path.name] = getattr(appender, "columns", None)

    def flush(self) -> None:
        """Write every held record."""
        for appender in self._open.values():
            appender.flush()

    def close(self) -> None:
        """Flush, fsync and close every open file."""
        while self._open:
            self._close(self._open.popitem(last=False)[1], sync=True)
