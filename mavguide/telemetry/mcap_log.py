"""The logger's MCAP file (``telemetry.mcap``): the channels of :mod:`~mavguide.telemetry.view`.

Written with the ``mcap`` package's Writer, chunked and zstd-compressed.  A chunk
is closed and handed to the operating system at least every ``chunk_interval``
seconds (and at 1 MiB): a logger killed with SIGKILL leaves a file whose chunks
are whole up to the last one closed, which any MCAP reader reads up to there
(:func:`read_messages` with ``complete_only`` stops at the torn end).  On a clean
stop the file gets its summary and footer (indexed: seekable in every tool).

Every message carries ``log_time`` (the logger's receive time) and
``publish_time`` (the publisher's Zenoh timestamp; the receive time when there
is none), in ns since the Unix epoch, and ``sequence`` (the publisher's counter).
MCAP has no per-message metadata, so the publisher's identity is the channel's: each
topic gets one channel per publisher (Zenoh session ``zid`` and publisher ``eid``,
from the sample's source info), whose metadata ``zenoh.zid`` and ``zenoh.eid`` name
it (empty: the samples had no source info).  With one publisher per topic, as in a
landing, that is one channel per topic.

The JSONL is the record the logger trusts: a logger that finds an MCAP file at
start rebuilds it from the JSONL (:func:`rebuild`), so it always matches it.
"""
from __future__ import annotations

import fcntl
import os
import time
from collections.abc import Iterator
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel as McapChannel
from mcap.records import Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

import mavguide.telemetry.keys as keys
from mavguide.telemetry.view import Channel, TelemetryView

__all__ = ["McapLog", "read_messages", "MCAP_NAME", "PROFILE"]

MCAP_NAME = "telemetry.mcap"
PROFILE = ""  # no ROS profile: JSON, protobuf and raw channels
CHUNK_SIZE = 1 << 20


class McapLog:
    """An MCAP file fed sample by sample (one thread).

    Parameters
    ----------
    path : Path
        The file, created or replaced.
    chunk_interval : float
        Longest time, seconds, a message waits in the open chunk while
        :meth:`flush` is called (the logger calls it on its own flushes).
    """

    def __init__(self, path: Path, chunk_interval: float = 1.0):
        self.path = path
        self.chunk_interval = chunk_interval
        # One writer per file: a previous logger's writer may still be finishing it (its logger was
        # killed); wait for it, then start the file anew.
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        fcntl.flock(fd, fcntl.LOCK_EX)
        os.ftruncate(fd, 0)
        self._file = os.fdopen(fd, "wb")  # flushed to the OS as each chunk is closed (Writer.flush)
        self._writer = Writer(self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="mavguide")
        self._ids: dict[tuple[str, tuple[str | None, int | None]], int] = {}
        self._schemas: dict[tuple[str, str, bytes], int] = {}  # a schema is shared by its publishers' channels
        #: ``(zid, eid)`` of the sample being fed: the channel of every message it makes.
        self.origin: tuple[str | None, int | None] = (None, None)
        self._add = self._writer.add_message
        self._last_chunk = time.monotonic()
        self._pending = 0
        self.messages = 0
        self.view = TelemetryView(self._emit)

    def _emit(self, channel: Channel, log_ns: int, pub_ns: int, seq: int, data: bytes) -> None:
        key = (channel.topic, self.origin)
        cid = self._ids.get(key)
        if cid is None:
            cid = self._ids[key] = self._register(channel)
        self._add(cid, log_ns, data, pub_ns, seq)
        self._pending += 1

    def _register(self, channel: Channel) -> int:
        schema_id = 0
        if channel.schema_encoding:
            schema = (channel.schema_name, channel.schema_encoding, channel.schema_data)
            schema_id = self._schemas.get(schema, 0)
            if not schema_id:
                schema_id = self._schemas[schema] = self._writer.register_schema(*schema)
        zid, eid = self.origin
        metadata = {"zenoh.zid": zid or "", "zenoh.eid": "" if eid is None else str(eid)}
        return self._writer.register_channel(channel.topic, channel.message_encoding, schema_id, metadata)

    def json_sample(self, key: str, vehicle: str | None, topic: str, rx: float, ts: float | None,
                    seq: int, text: bytes, decoded) -> None:
        log_ns = int(rx * 1e9)
        self.view.json_sample(key, vehicle, topic, log_ns, log_ns if ts is None else int(ts * 1e9), seq,
                              text, decoded)

    def mavlink_sample(self, key: str, vehicle: str | None, rx: float, ts: float | None, seq: int,
                       frame: bytes, fields: dict | None, text: bytes | None) -> None:
        log_ns = int(rx * 1e9)
        name = key.rsplit("/", 1)[-1]
        self.view.mavlink_sample(key, vehicle, name, log_ns, log_ns if ts is None else int(ts * 1e9), seq,
                                 frame, fields, text)

    def flush(self) -> None:
        """Close the open chunk if it is older than ``chunk_interval``."""
        if self._pending and time.monotonic() - self._last_chunk >= self.chunk_interval:
            self._writer.flush()
            self.messages += self._pending
            self._pending = 0
            self._last_chunk = time.monotonic()

    def close(self) -> None:
        """Write the last chunk, the summary and the footer; fsync; close."""
        try:
            self._writer.finish()
            self.messages += self._pending
            self._pending = 0
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()


def sequence_of(source: str | None) -> int:
    """The publisher's sequence number from a sample's ``<name>/<seq>`` attachment (0 if none)."""
    if source:
        text = source.rpartition("/")[2]
        if text.isdigit():
            return int(text) & 0xFFFFFFFF
    return 0


def read_messages(path: Path, complete_only: bool = True
                  ) -> Iterator[tuple[Schema | None, McapChannel, Message]]:
    """Every message of an MCAP file, in file order, with its channel and schema.

    ``complete_only``: a file cut short (a killed logger) is read up to its last whole
    chunk instead of raising.
    """
    schemas: dict[int, Schema] = {}
    channels: dict[int, McapChannel] = {}
    with open(path, "rb") as f:
        records = StreamReader(f, validate_crcs=True).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except (McapError, ValueError, EOFError):
                if complete_only:
                    return
                raise
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, McapChannel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels[record.channel_id]
                yield schemas.get(channel.schema_id), channel, record


def derived_key(vehicle: str, topic: str) -> str:
    """The channel topic of a derived view topic (``view/pose`` ...)."""
    return keys.topic_key(vehicle, topic)
