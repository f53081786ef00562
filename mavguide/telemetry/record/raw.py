"""The recording, ``telemetry.raw``: every sample as received, nothing decoded.

The receive loop of ``mavguide log`` only appends here; the JSONL, CSV, tlog and MCAP
files are exports of it (:mod:`~mavguide.telemetry.record.export`).  Layout: ``MAGIC``, then
records.  A record is ``RECORD`` (the ``SYNC`` marker; the CRC-32 of the record's bytes
after it; payload, key, encoding, source and zid lengths; the publisher's entity id;
receive and publish times, NaN for none), then the key, encoding, source, zid and
payload bytes.  A source or zid of length ``NONE`` is none; ``zid`` and ``eid`` are
the publishing session's Zenoh id and its publisher's entity id (``docs/telemetry.md``,
"Who published it").

Records reach the file whole, in one ``write`` per flush.  :func:`read_records` checks
each record's marker, lengths and CRC; at a damaged one (a torn end, a bad length, a
zeroed block) it skips to the next ``SYNC`` that starts a valid record, so damage costs
only the damaged records.  A restarted logger appends to the file as it is.
"""
from __future__ import annotations

import fcntl
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

__all__ = ["JSONL_NAME", "LOCK_NAME", "MCAP_NAME", "NONE", "RAW_NAME", "LogFileError", "RawAppender", "RawRecord",
           "ReadStats", "lock_folder", "parse_record", "read_records"]

RAW_NAME, JSONL_NAME, MCAP_NAME = "telemetry.raw", "telemetry.jsonl", "telemetry.mcap"
LOCK_NAME = ".mavguide-log.lock"  # the output folder's lock: one logger or export at a time
MAGIC = b"MGRAW3\n\0"
SYNC = b"\xa5MG\x5a"
RECORD = struct.Struct("<4sIIIIIIIdd")
FIELDS = struct.Struct("<IIIIIIdd")  # RECORD after the marker and the CRC: what the CRC covers with the body
CRC = struct.Struct("<I")
NONE = 0xFFFFFFFF  # the length of an absent source or zid, the eid of an absent source info
#: Bytes of records held in memory before they are written (bounded memory under a burst).
MAX_HELD_BYTES = 1 << 20
#: The largest record recorded (and read back): a reader's memory is bounded by it.
MAX_RECORD = 64 << 20
READ_BLOCK = 1 << 20

#: ``(key, rx, ts, encoding, payload, source, zid, eid)``: one received sample.
RawRecord = tuple[str, float, "float | None", str, bytes, "str | None", "str | None", "int | None"]


class LogFileError(Exception):
    """A file in the output directory that is not the logger's, or a directory another logger holds."""


@dataclass
class ReadStats:
    """What :func:`read_records` met: damaged stretches skipped and their bytes."""

    damaged: int = 0
    skipped_bytes: int = 0


def parse_record(buf: bytearray, pos: int) -> tuple[int, RawRecord | None]:
    """``(record size, record)`` at ``pos``; ``(0, None)`` if no valid record starts there,
    ``(size, None)`` if one may but ``buf`` holds only part of it."""
    sync, crc, n_pay, n_key, n_enc, n_src, n_zid, eid, rx, ts = RECORD.unpack_from(buf, pos)
    if sync != SYNC:
        return 0, None
    src_len, zid_len = (0 if n_src == NONE else n_src), (0 if n_zid == NONE else n_zid)
    size = RECORD.size + n_key + n_enc + src_len + zid_len + n_pay
    if size > MAX_RECORD:
        return 0, None
    if pos + size > len(buf):
        return size, None
    if zlib.crc32(memoryview(buf)[pos + 8:pos + size]) != crc:
        return 0, None
    texts, start = [], pos + RECORD.size
    for length in (n_key, n_enc, src_len, zid_len):
        texts.append(str(buf[start:start + length], "utf-8", "replace"))
        start += length
    key, encoding, source, zid = texts
    return size, (key, rx, None if ts != ts else ts, encoding, bytes(buf[start:pos + size]),
                  None if n_src == NONE else source, None if n_zid == NONE else zid, None if eid == NONE else eid)


def read_records(path: Path, stats: ReadStats | None = None) -> Iterator[tuple[int, RawRecord]]:
    """``(offset, record)`` of every valid record of the recording at ``path``, in order, reading
    ``READ_BLOCK`` at a time.

    Damaged stretches are skipped (counted in ``stats``).  Memory stays below
    ``READ_BLOCK + MAX_RECORD`` whatever the file's size.

    Raises
    ------
    LogFileError
        The file is not a recording of ``mavguide log``.
    """
    stats = ReadStats() if stats is None else stats
    with open(path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise LogFileError(f"{path}: not a recording of mavguide log; move it away or log to another directory")
        buf, pos, eof, need, skipping = bytearray(), 0, False, RECORD.size, False
        base = len(MAGIC)  # the file offset of buf[0]
        while True:
            if len(buf) - pos < need and not eof:
                del buf[:pos]
                base, pos = base + pos, 0
                block = f.read(max(READ_BLOCK, need - len(buf)))
                eof = not block
                buf += block
                continue
            if len(buf) - pos < RECORD.size:
                if len(buf) > pos:
                    stats.damaged += not skipping
                    stats.skipped_bytes += len(buf) - pos
                return
            size, record = parse_record(buf, pos)
            if record is not None:
                yield base + pos, record
                pos, need, skipping = pos + size, RECORD.size, False
            elif size and not eof:
                need = size  # the record's rest is further in the file
            else:
                stats.damaged += not skipping
                pos, need, skipping = _resync(buf, pos, stats), RECORD.size, True


def _resync(buf: bytearray, pos: int, stats: ReadStats) -> int:
    """Where the next ``SYNC`` after a damaged record at ``pos`` starts (or the buffer's last bytes)."""
    found = buf.find(SYNC, pos + 1)
    if found < 0:
        found = max(pos + 1, len(buf) - len(SYNC) + 1)
    stats.skipped_bytes += found - pos
    return found


def lock_folder(out: Path) -> int:
    """The folder's lock, held (one logger or export at a time); its descriptor.

    Raises
    ------
    LogFileError
        Another logger or export holds it.
    """
    fd = os.open(out / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise LogFileError(f"{out}: another mavguide log is writing there") from None
    return fd


class RawAppender:
    """The receive loop's file, appended to (the caller holds the folder's lock): whole records only, one
    ``write`` per flush.  ``continued``: the bytes a previous logger left.

    Raises
    ------
    LogFileError
        The file is not a recording.
    """

    def __init__(self, path: Path):
        self.path = path
        self.too_large = 0
        self._fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_APPEND, 0o644)
        self.continued = os.fstat(self._fd).st_size
        if self.continued < len(MAGIC):  # new, or torn inside its magic
            os.ftruncate(self._fd, 0)
            os.write(self._fd, MAGIC)
            self.continued = 0
        elif os.pread(self._fd, len(MAGIC), 0) != MAGIC:
            os.close(self._fd)
            raise LogFileError(f"{path}: not a recording of mavguide log; move it away or log to another directory")
        self._held: list[bytes] = []
        self.held_bytes = 0

    def write(self, key: bytes, rx: float, ts: float, encoding: bytes, payload: bytes, source: bytes | None,
              zid: bytes | None, eid: int) -> None:
        """Hold one record (``ts``: NaN for none; ``eid``: ``NONE`` for none); written whole at the next
        :meth:`flush`.  A record over ``MAX_RECORD`` is counted in ``too_large``, not written.

        The caller flushes once ``held_bytes`` passes ``MAX_HELD_BYTES``.
        """
        body = b"".join((key, encoding, source or b"", zid or b"", payload))
        size = RECORD.size + len(body)
        if size > MAX_RECORD:
            self.too_large += 1
            return
        fields = FIELDS.pack(len(payload), len(key), len(encoding), NONE if source is None else len(source),
                             NONE if zid is None else len(zid), eid, rx, ts)
        self._held += (SYNC, CRC.pack(zlib.crc32(body, zlib.crc32(fields))), fields, body)
        self.held_bytes += size

    def flush(self) -> None:
        """Write the held records."""
        if not self._held:
            return
        data = b"".join(self._held)
        self._held.clear()
        self.held_bytes = 0
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view):]

    def close(self) -> None:
        """Flush, fsync, close (and release the lock)."""
        try:
            self.flush()
            os.fsync(self._fd)
        finally:
            os.close(self._fd)
