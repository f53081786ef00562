"""The logger's primary file, ``telemetry.raw``: every sample as received, nothing decoded.

The receive loop of ``mavguide log`` only appends here; the JSONL, CSV and tlog
files are derived from it by a follower process (:mod:`~mavguide.telemetry.derive`).
Layout: a header (``MAGIC``, then the JSONL's line count when the file was created,
u64 little-endian: the JSONL lines no record of this file stands for), then records:
``RECORD`` (payload, key, encoding, source and zid lengths, the publisher's entity id;
receive and publish times, NaN for none; a source or zid of length ``NONE`` is none),
then the key, encoding, source, zid and payload bytes.  ``zid`` and ``eid`` are the
publishing session's Zenoh id and its publisher's entity id, from the sample's source
info (``docs/telemetry.md``, "Who published it").  Records reach the file whole, in one ``write`` per
flush, so a killed logger leaves whole records (a torn last one is cut off on
reopen, :func:`repair_raw`).
"""
from __future__ import annotations

import fcntl
import os
import struct
from collections.abc import Iterator
from pathlib import Path

from mavguide.telemetry.files import LogFileError

__all__ = ["RAW_NAME", "RawAppender", "RawRecord", "parse_records", "repair_raw", "read_base", "count_lines", "NONE"]

RAW_NAME = "telemetry.raw"
MAGIC = b"MGRAW2\n\0"
HEADER = struct.Struct("<8sQ")
RECORD = struct.Struct("<IIIIIIdd")
NONE = 0xFFFFFFFF  # the length of an absent source or zid, the eid of an absent source info
#: Bytes of records held in memory before they are written (bounded memory under a burst).
MAX_HELD_BYTES = 1 << 20

#: ``(key, rx, ts, encoding, payload, source, zid, eid)``: the arguments of :meth:`LogWriter.write`.
RawRecord = tuple[str, float, "float | None", str, bytes, "str | None", "str | None", "int | None"]


def count_lines(path: Path) -> int:
    """Newline-terminated lines of ``path`` (0 if it does not exist)."""
    if not path.exists():
        return 0
    count = 0
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            count += block.count(b"\n")
    return count


def parse_records(data: bytes | memoryview, pos: int = 0) -> Iterator[tuple[int, RawRecord]]:
    """``(end, record)`` for each whole record of ``data`` from ``pos`` (a torn last one is left)."""
    size = len(data)
    head = RECORD.size
    unpack = RECORD.unpack_from
    while pos + head <= size:
        n_payload, n_key, n_enc, n_src, n_zid, eid, rx, ts = unpack(data, pos)
        start = pos + head
        src_len = 0 if n_src == NONE else n_src
        zid_len = 0 if n_zid == NONE else n_zid
        end = start + n_key + n_enc + src_len + zid_len + n_payload
        if end > size:
            return
        key = str(data[start:start + n_key], "utf-8")
        start += n_key
        encoding = str(data[start:start + n_enc], "utf-8")
        start += n_enc
        source = None if n_src == NONE else str(data[start:start + n_src], "utf-8")
        start += src_len
        zid = None if n_zid == NONE else str(data[start:start + n_zid], "utf-8")
        start += zid_len
        yield end, (key, rx, ts if ts == ts else None, encoding, bytes(data[start:end]), source, zid,  # NaN: none
                    None if eid == NONE else eid)
        pos = end


def read_base(path: Path) -> int | None:
    """The JSONL line count in the header of ``path`` (None: no such file or too short)."""
    if not path.exists():
        return None
    with open(path, "rb") as f:
        data = f.read(HEADER.size)
    if len(data) < HEADER.size:
        return None
    magic, base = HEADER.unpack(data)
    if magic.startswith(b"MGRAW") and magic != MAGIC:
        raise LogFileError(f"{path}: written by another version of mavguide log ({magic[:6].decode()}); "
                           "move it away or log to another directory")
    if magic != MAGIC:
        raise LogFileError(f"{path}: not a file written by mavguide log; move it away or log to another directory")
    return base


def repair_raw(path: Path) -> int:
    """Cut a torn last record off ``path``; return the bytes removed."""
    data = path.read_bytes()
    end = HEADER.size
    for stop, _ in parse_records(memoryview(data), HEADER.size):
        end = stop
    torn = len(data) - end
    if torn:
        with open(path, "r+b") as f:
            f.truncate(end)
    return torn


class RawAppender:
    """The receive loop's file: locked, whole records only, one ``write`` per flush.

    ``jsonl_lines`` is the JSONL's line count, written in the header of a new file.

    Raises
    ------
    LogFileError
        Another logger holds the file, or it is not ours.
    """

    def __init__(self, path: Path, jsonl_lines: int):
        self.path = path
        self.repaired = 0
        self._fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_APPEND, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(self._fd)
            raise LogFileError(f"{path.parent}: another mavguide log is writing there") from None
        try:
            if read_base(path) is None:  # new (or torn inside its header)
                os.ftruncate(self._fd, 0)
                os.write(self._fd, HEADER.pack(MAGIC, jsonl_lines))
            else:
                self.repaired = repair_raw(path)
        except BaseException:
            os.close(self._fd)
            raise
        self._held: list[bytes] = []
        self.held_bytes = 0
        self.size = os.fstat(self._fd).st_size  # bytes written

    def write(self, key: bytes, rx: float, ts: float, encoding: bytes, payload: bytes, source: bytes | None,
              zid: bytes | None, eid: int) -> None:
        """Hold one record (``ts``: NaN for none; ``eid``: ``NONE`` for none); written whole at the next
        :meth:`flush`.

        The caller flushes once ``held_bytes`` passes ``MAX_HELD_BYTES``.
        """
        # The parts are joined at the flush: no bytes are copied per sample here.
        parts = [b"", key, encoding]
        size = RECORD.size + len(key) + len(encoding) + len(payload)
        if source is not None:
            parts.append(source)
            size += len(source)
        if zid is not None:
            parts.append(zid)
            size += len(zid)
        parts[0] = RECORD.pack(len(payload), len(key), len(encoding), NONE if source is None else len(source),
                               NONE if zid is None else len(zid), eid, rx, ts)
        parts.append(payload)
        self._held += parts
        self.held_bytes += size

    def flush(self) -> bool:
        """Write the held records; True if there were any."""
        if not self._held:
            return False
        data = b"".join(self._held)
        self._held.clear()
        self.held_bytes = 0
        self.size += len(data)
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view):]
        return True

    def close(self) -> None:
        """Flush, fsync, close (and release the lock)."""
        try:
            self.flush()
            os.fsync(self._fd)
        finally:
            os.close(self._fd)
