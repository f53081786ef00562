"""The exported files besides the JSONL: a CSV per JSON topic, a tlog per vehicle, the MCAP.

:class:`FilePool` keeps at most ``max_open`` CSV and tlog files open (the least recently used is
closed, and reopened in append mode on its next record: one thread writes, so records are never
lost or reordered) and creates at most ``max_files`` of them.  :class:`McapSink` writes the channels
of :class:`~mavguide.telemetry.live.view.TelemetryView` with the ``mcap`` package's Writer (zstd
chunks, a summary and an index), each message with its log time, publish time and sequence.
"""
from __future__ import annotations

import csv
import json
import logging
import os
import struct
from collections import OrderedDict
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from mavguide.telemetry.live.view import Channel

__all__ = ["CsvFile", "FilePool", "McapSink", "flatten", "tlog_record"]

log = logging.getLogger(__name__)

TLOG_STAMP = struct.Struct(">Q")  # microseconds since the Unix epoch, big-endian
BUFFER = 65536  # bytes each open file buffers
CHUNK_SIZE = 1 << 20  # bytes of an MCAP chunk


def tlog_record(stamp_s: float, packet: bytes) -> bytes:
    """One .tlog record: 8-byte big-endian µs timestamp, then the packet."""
    return TLOG_STAMP.pack(int(round(stamp_s * 1e6))) + packet


def flatten(value: Any, prefix: str | None = None, out: dict | None = None) -> dict:
    """Flatten nested dicts and lists: ``{"p": [1, 2]}`` -> ``{"p.0": 1, "p.1": 2}``; empty ones stay values
    (a payload that is no container at all: ``value``)."""
    out = {} if out is None else out
    if not ((type(value) is dict or type(value) is list) and value):
        out["value" if prefix is None else prefix] = value
        return out
    for k, v in (value.items() if type(value) is dict else enumerate(value)):
        flatten(v, f"{prefix}.{k}" if prefix else str(k), out)
    return out


def cell(value: Any) -> Any:
    """A CSV cell: numbers as they are (the csv writer writes a float's repr), the rest as text."""
    kind = type(value)
    if kind is float or kind is int:
        return value
    if kind is str:  # one record per line, always: line breaks escaped
        return value.replace("\r", "\\r").replace("\n", "\\n") if "\n" in value or "\r" in value else value
    if value is None:
        return ""
    if kind is bool:
        return "true" if value else "false"
    return json.dumps(value) if kind in (list, dict) else str(value)


class CsvFile:
    """One CSV: ``rx``, ``ts``, the flattened fields of the first row, ``zid``, ``eid`` and ``extra``: the
    fields a later row has beyond the header, as JSON.  ``columns``: the header of a file reopened."""

    def __init__(self, path: Path, columns: dict[str, None] | None = None):
        self.file: IO[str] = open(path, "a", encoding="utf-8", newline="", buffering=BUFFER)
        self.columns = columns
        self._csv = csv.writer(self.file, lineterminator="\n")

    def write(self, rx: float, ts: float | None, payload: dict, zid: str | None = None,
              eid: int | None = None) -> None:
        flat = flatten(payload)
        if self.columns is None:
            self.columns = dict.fromkeys(flat)
            self._csv.writerow(["rx", "ts", *flat, "zid", "eid", "extra"])
        columns = self.columns
        extra = {k: v for k, v in flat.items() if k not in columns} if flat.keys() != columns.keys() else None
        self._csv.writerow([repr(rx), "" if ts is None else repr(ts), *map(cell, map(flat.get, columns)),
                            "" if zid is None else zid, "" if eid is None else eid,
                            json.dumps(extra, default=repr) if extra else ""])

    def close(self) -> None:
        self.file.close()


class FilePool:
    """The CSV and tlog files of one folder, at most ``max_open`` open and ``max_files`` made."""

    def __init__(self, out: Path, max_open: int, max_files: int):
        self.out, self.max_open, self.max_files = out, max_open, max_files
        self._open: OrderedDict[str, CsvFile | IO[bytes]] = OrderedDict()
        self._columns: dict[str, dict[str, None] | None] = {}  # every file made: its CSV header
        self.refused = 0

    def get(self, name: str) -> Any:
        """The file ``name``, opened if needed: a :class:`CsvFile` (``*.csv``) or a binary file appended to
        (``*.tlog``, written :func:`tlog_record` by record); None (counted) past ``max_files``."""
        file = self._open.get(name)
        if file is not None:
            self._open.move_to_end(name)
            return file
        if name not in self._columns and len(self._columns) >= self.max_files:
            if not self.refused:
                log.warning("file limit of %d reached: %s and further new files refused; "
                            "their samples are in the JSONL only", self.max_files, name)
            self.refused += 1
            return None
        while len(self._open) >= self.max_open:
            self._close(*self._open.popitem(last=False))
        path = self.out / name
        file = open(path, "ab", buffering=BUFFER) if name.endswith(".tlog") else CsvFile(path, self._columns.get(name))
        self._columns.setdefault(name, None)
        self._open[name] = file
        return file

    def _close(self, name: str, file: CsvFile | IO[bytes], sync: bool = False) -> None:
        if isinstance(file, CsvFile):
            self._columns[name] = file.columns
        handle: IO = file.file if isinstance(file, CsvFile) else file
        handle.flush()
        if sync:
            os.fsync(handle.fileno())
        handle.close()

    def close(self) -> None:
        """Flush, fsync and close every open file."""
        while self._open:
            self._close(*self._open.popitem(last=False), sync=True)


class McapSink:
    """An MCAP file (``path``, created or replaced) of the view's channels.  MCAP has no per-message
    metadata: each topic has one channel per publisher, ``origin`` (``(zid, eid)`` of the sample being
    written), named in its metadata ``zenoh.zid`` and ``zenoh.eid``."""

    def __init__(self, path: Path):
        self._file = open(path, "wb")
        self._writer = Writer(self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="mavguide")
        self._ids: dict[tuple[str, tuple[str | None, int | None]], int] = {}
        self._schemas: dict[tuple[str, str, bytes], int] = {}  # a schema is shared by its publishers' channels
        self.origin: tuple[str | None, int | None] = (None, None)

    def emit(self, channel: Channel, log_ns: int, pub_ns: int, seq: int, data: bytes) -> None:
        cid = self._ids.get((channel.topic, self.origin))
        if cid is None:
            cid = self._ids[(channel.topic, self.origin)] = self._register(channel)
        self._writer.add_message(cid, log_ns, data, pub_ns, seq)

    def _register(self, channel: Channel) -> int:
        schema_id = 0
        if channel.schema_encoding:
            schema = (channel.schema_name, channel.schema_encoding, channel.schema_data)
            schema_id = self._schemas.get(schema) or self._schemas.setdefault(
                schema, self._writer.register_schema(*schema))
        zid, eid = self.origin
        metadata = {"zenoh.zid": zid or "", "zenoh.eid": "" if eid is None else str(eid)}
        return self._writer.register_channel(channel.topic, channel.message_encoding, schema_id, metadata)

    def close(self) -> None:
        """Write the last chunk, the summary and the footer; fsync; close."""
        try:
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()
