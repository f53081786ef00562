"""The logger's files: JSON Lines, CSV and .tlog, with crash repair on reopen.

The JSONL appender is an ordinary buffered file.  The CSV and tlog appenders
keep their records in memory until :meth:`flush`, which the logger calls only
after flushing the JSONL: on disk a CSV or tlog never holds a record whose
JSONL line is missing, so after a crash their missing tail can be rebuilt from
the JSONL.  A killed process can leave at most one torn record at the end of a
file (the tail of a write cut short); :func:`repair_text` and
:func:`repair_tlog` cut it off before a new logger appends.  Every record that
was complete stays as it was.

:class:`AppenderPool` keeps at most ``max_open`` CSV and tlog files open (the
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
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import IO, Any

from mavguide.telemetry.csvrow import NUMBERS, Shape, cell, shaped_row

log = logging.getLogger(__name__)

TLOG_STAMP = struct.Struct(">Q")  # microseconds since the Unix epoch, big-endian
MAVLINK1_MAGIC = 0xFE
MAVLINK2_MAGIC = 0xFD
MAX_FRAME = 280  # MAVLink 2: 10 header + 255 payload + 2 crc + 13 signature


class LogFileError(Exception):
    """An existing file in the output directory that cannot be appended to safely."""


def frame_length(buf: bytes, start: int = 0) -> int | None:
    """Length of the MAVLink frame starting at ``buf[start]``, or None.

    None when the byte there is no MAVLink magic, or the header is incomplete.
    The length may run past the end of ``buf`` (a torn frame).
    """
    if start >= len(buf):
        return None
    magic = buf[start]
    if magic == MAVLINK1_MAGIC:
        if start + 2 > len(buf):
            return None
        return 6 + buf[start + 1] + 2
    if magic == MAVLINK2_MAGIC:
        if start + 3 > len(buf):
            return None
        signed = buf[start + 2] & 0x01
        return 10 + buf[start + 1] + 2 + (13 if signed else 0)
    return None


def is_whole_frame(packet: bytes) -> bool:
    """True if ``packet`` is exactly one MAVLink frame by its magic and length."""
    return frame_length(packet) == len(packet)


def tlog_record(stamp_s: float, packet: bytes) -> bytes:
    """One .tlog record: 8-byte big-endian µs timestamp, then the packet."""
    return TLOG_STAMP.pack(int(round(stamp_s * 1e6))) + packet


def scan_tlog(data: bytes) -> tuple[int, int]:
    """``(records, end)``: whole records at the start of ``data`` and where they end."""
    pos = count = 0
    while pos + TLOG_STAMP.size < len(data):
        length = frame_length(data, pos + TLOG_STAMP.size)
        if length is None or pos + TLOG_STAMP.size + length > len(data):
            break
        pos += TLOG_STAMP.size + length
        count += 1
    return count, pos


def last_tlog_record(data: bytes) -> tuple[int, bytes] | None:
    """``(stamp_us, packet)`` of the last whole record in ``data``, or None."""
    pos, last = 0, None
    while pos + TLOG_STAMP.size < len(data):
        length = frame_length(data, pos + TLOG_STAMP.size)
        if length is None or pos + TLOG_STAMP.size + length > len(data):
            break
        last = pos
        pos += TLOG_STAMP.size + length
    if last is None:
        return None
    return TLOG_STAMP.unpack_from(data, last)[0], bytes(data[last + TLOG_STAMP.size:pos])


def last_line(path: Path) -> bytes | None:
    """The last newline-terminated line of ``path`` (without the newline), or None."""
    size = path.stat().st_size if path.exists() else 0
    if size == 0:
        return None
    with open(path, "rb") as f:
        pos, tail = size, b""
        while pos > 0:
            step = min(65536, pos)
            f.seek(pos - step)
            tail = f.read(step) + tail
            pos -= step
            body = tail[:-1] if tail.endswith(b"\n") else tail
            nl = body.rfind(b"\n")
            if nl >= 0 or pos == 0:
                return body[nl + 1:]
    return None


def last_csv_row(path: Path) -> list[str] | None:
    """The last data row of a CSV on disk (its header excluded), or None when it has none."""
    line = last_line(path)
    if line is None:
        return None
    row = next(csv.reader([line.decode("utf-8", "replace")]), None)
    return None if row is None or (row[:2] == ["rx", "ts"] and row[-1] == "extra") else row


def repair_tlog(path: Path) -> int:
    """Cut a torn last record off ``path``; return the bytes removed.

    Raises
    ------
    LogFileError
        The file holds something other than records, further from its end than
        one torn record can reach: not ours to truncate.
    """
    if not path.exists():
        return 0
    data = path.read_bytes()
    _, end = scan_tlog(data)
    torn = len(data) - end
    if torn > TLOG_STAMP.size + MAX_FRAME:
        raise LogFileError(f"{path}: not a .tlog (unreadable from byte {end} of {len(data)}); "
                           "move it away or log to another directory")
    if torn:
        with open(path, "r+b") as f:
            f.truncate(end)
    return torn


def repair_text(path: Path) -> int:
    """Cut a torn last line (no final newline) off ``path``; return the bytes removed."""
    if not path.exists():
        return 0
    size = path.stat().st_size
    if size == 0:
        return 0
    with open(path, "r+b") as f:
        f.seek(size - 1)
        if f.read(1) == b"\n":
            return 0
        # Walk back in blocks to the last newline.
        pos = size
        while pos > 0:
            step = min(65536, pos)
            f.seek(pos - step)
            block = f.read(step)
            nl = block.rfind(b"\n")
            if nl >= 0:
                end = pos - step + nl + 1
                break
            pos -= step
        else:
            end = 0
        f.truncate(end)
    return size - end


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


class TextAppender(_Appender):
    """A buffered append-only text file; writes whole lines only."""

    def __init__(self, path: Path):
        self.path = path
        self.repaired = repair_text(path)
        self._file = open(path, "a", encoding="utf-8", newline="")

    def write(self, line: str) -> None:
        self._file.write(line)

    def size(self) -> int:
        """Bytes on disk (call after :meth:`flush`)."""
        return os.fstat(self._file.fileno()).st_size


class LineAppender(_Appender):
    """A buffered append-only binary file of whole lines (the JSONL: bytes in, no re-encoding)."""

    def __init__(self, path: Path):
        self.path = path
        self.repaired = repair_text(path)
        self._file = open(path, "ab")
        self.write = self._file.write

    def size(self) -> int:
        """Bytes on disk (call after :meth:`flush`)."""
        return os.fstat(self._file.fileno()).st_size


class TlogAppender(_HeldAppender):
    """An append-only .tlog; ``repair=False`` when reopening a file this process closed."""

    _joiner = b""

    def __init__(self, path: Path, repair: bool = True):
        self.path = path
        self.repaired = repair_tlog(path) if repair else 0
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
    sample carried no source info); a file an older logger started, without them,
    keeps its columns.  The columns are fixed by the file's header (the first row's
    fields, or the existing header when appending); fields a later row adds go, as
    JSON, in the ``extra`` column, so nothing is lost and every row has every column.
    ``repair=False, columns=...`` reopens a file this process closed, without
    reading it again.
    """

    _joiner = ""

    def __init__(self, path: Path, repair: bool = True, columns: list[str] | None = None):
        self.path = path
        self.repaired = repair_text(path) if repair else 0
        self.columns: list[str] | None = columns or self._read_header()
        self._identity = self.columns is None or self.columns[-3:] == [*IDENTITY_COLUMNS, "extra"]
        self._cells = self.columns[2:-3 if self._identity else -1] if self.columns else []
        self._known: set[str] = set(self._cells)
        self._file = open(path, "a", encoding="utf-8", newline="")
        self._held: list[str] = []
        self.held_bytes = 0
        self._shape: Shape | None = None  # set by the first row this appender writes in the columns' order
        self._csv = csv.writer(_HeldRows(self), lineterminator="\n")  # rows straight into the held list

    def _read_header(self) -> list[str] | None:
        if not self.path.exists() or self.path.stat().st_size == 0:
            return None
        with open(self.path, encoding="utf-8", newline="") as f:
            header = next(csv.reader(f), None)
        if not header or header[:2] != ["rx", "ts"] or header[-1] != "extra":
            raise LogFileError(f"{self.path}: not a CSV written by mavguide log; "
                               "move it away or log to another directory")
        return header

    def write(self, rx: float, ts: float | None, payload: dict, zid: str | None = None,
              eid: int | None = None) -> None:
        self.write_row(f"{rx!r},{'' if ts is None else repr(ts)},", payload, zid, eid)

    def write_row(self, times: str, payload: dict, zid: str | None = None, eid: int | None = None) -> None:
        """:meth:`write` with ``rx`` and ``ts`` as the row's text already: ``"<rx>,<ts>,"``."""
        if self._shape is not None:
            line = shaped_row(self._shape, times, payload, (zid, eid) if self._identity else None)
            if line is not None:
                self._hold(line)
                return
        head = times.split(",", 2)[:2]
        identity = ["" if zid is None else zid, "" if eid is None else eid] if self._identity else []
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
        Most distinct files created (files already in ``out`` are always
        used); a record for a further file is refused (:meth:`get` returns
        None) and a warning is logged once.
    before_flush : callable
        Called before any appender writes its held records to its file: the
        logger flushes the JSONL there, so the JSONL leads on disk.
    """

    def __init__(self, out: Path, max_open: int, max_files: int,
                 before_flush: Callable[[], None]):
        self.out = out
        self.max_open = max_open
        self.max_files = max_files
        self._before_flush = before_flush
        self._open: OrderedDict[str, CsvAppender | TlogAppender] = OrderedDict()
        self._columns: dict[str, list[str] | None] = {}  # every file known: its CSV header
        self.refused = 0
        self.repaired: dict[str, int] = {}
        for path in sorted(out.glob("*.csv")) + sorted(out.glob("*.tlog")):
            self._add(path.name, repair=True)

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
        return self._add(name, repair=name not in self._columns)

    def _add(self, name: str, repair: bool) -> CsvAppender | TlogAppender:
        while len(self._open) >= self.max_open:
            _, oldest = self._open.popitem(last=False)
            self._close(oldest, sync=False)
        path = self.out / name
        appender: CsvAppender | TlogAppender
        if name.endswith(".tlog"):
            appender = TlogAppender(path, repair=repair)
        else:
            appender = CsvAppender(path, repair=repair, columns=self._columns.get(name))
        if appender.repaired:
            self.repaired[name] = appender.repaired
        self._columns[name] = getattr(appender, "columns", None)
        self._open[name] = appender
        return appender

    def _close(self, appender: CsvAppender | TlogAppender, sync: bool) -> None:
        if appender.held_bytes:
            self._before_flush()
        appender.close(sync=sync)
        self._columns[appender.path.name] = getattr(appender, "columns", None)

    def flush(self) -> None:
        """Write every held record (the caller has flushed the JSONL)."""
        for appender in self._open.values():
            appender.flush()

    def close(self) -> None:
        """Flush, fsync and close every open file."""
        self._before_flush()
        while self._open:
            self._close(self._open.popitem(last=False)[1], sync=True)

