"""The logger's files: JSON Lines, CSV and .tlog, with crash repair on reopen.

Each writer appends whole records to a buffered file; the logger flushes them
regularly.  A killed process can leave at most one torn record at the end of a
file (the tail of a buffer written out in part); :func:`repair_text` and
:func:`repair_tlog` cut it off before a new logger appends.  Every record that
was complete stays as it was.
"""
from __future__ import annotations

import csv
import io
import json
import os
import struct
from pathlib import Path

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

    _file = None

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()


class TextAppender(_Appender):
    """A buffered append-only text file; writes whole lines only."""

    def __init__(self, path: Path):
        self.path = path
        self.repaired = repair_text(path)
        self._file = open(path, "a", encoding="utf-8", newline="")

    def write(self, line: str) -> None:
        self._file.write(line)


class TlogAppender(_Appender):
    """A buffered append-only .tlog."""

    def __init__(self, path: Path):
        self.path = path
        self.repaired = repair_tlog(path)
        self._file = open(path, "ab")

    def write(self, stamp_s: float, packet: bytes) -> None:
        self._file.write(tlog_record(stamp_s, packet))


def flatten(value, prefix: str = "", out: dict | None = None) -> dict:
    """Flatten nested dicts and lists: ``{"p": [1, 2]}`` -> ``{"p.0": 1, "p.1": 2}``.

    Empty lists and dicts stay as values.
    """
    out = {} if out is None else out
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


def _cell(value) -> str:
    kind = type(value)
    if kind is float:
        return repr(value)
    if kind is str:
        # One record per line, always: escape line breaks.
        if "\n" in value or "\r" in value:
            return value.replace("\r", "\\r").replace("\n", "\\n")
        return value
    if value is None:
        return ""
    if kind is bool:
        return "true" if value else "false"
    return json.dumps(value) if kind in (list, dict) else str(value)


class CsvAppender(_Appender):
    """One CSV per topic: ``rx``, ``ts``, the flattened fields of the first row, ``extra``.

    The columns are fixed by the file's header (the first row's fields, or the
    existing header when appending); fields a later row adds go, as JSON, in
    the ``extra`` column, so nothing is lost and every row has every column.
    """

    def __init__(self, path: Path):
        self.path = path
        self.repaired = repair_text(path)
        self.columns: list[str] | None = self._read_header()
        self._known: set[str] = set(self.columns[2:-1]) if self.columns else set()
        self._file = open(path, "a", encoding="utf-8", newline="")
        self._buf = io.StringIO()
        self._csv = csv.writer(self._buf, lineterminator="\n")

    def _read_header(self) -> list[str] | None:
        if not self.path.exists() or self.path.stat().st_size == 0:
            return None
        with open(self.path, encoding="utf-8", newline="") as f:
            header = next(csv.reader(f), None)
        if not header or header[:2] != ["rx", "ts"] or header[-1] != "extra":
            raise LogFileError(f"{self.path}: not a CSV written by mavguide log; "
                               "move it away or log to another directory")
        return header

    def write(self, rx: float, ts: float | None, payload: dict) -> None:
        flat = flatten(payload)
        if self.columns is None:
            self.columns = ["rx", "ts", *flat, "extra"]
            self._known = set(flat)
            self._emit(self.columns)
        known = self.columns[2:-1]
        extra = {k: v for k, v in flat.items() if k not in self._known}
        row = [repr(rx), "" if ts is None else repr(ts)]
        row += [_cell(flat.get(k)) for k in known]
        row.append(json.dumps(extra, default=repr) if extra else "")
        self._emit(row)

    def _emit(self, row: list[str]) -> None:
        self._csv.writerow(row)
        self._file.write(self._buf.getvalue())
        self._buf.seek(0)
        self._buf.truncate()

