"""The exported MCAP file (``telemetry.mcap``): the channels of :mod:`~mavguide.telemetry.live.view`.

Written with the ``mcap`` package's Writer, chunked and zstd-compressed, indexed
(seekable in every tool).  Every message carries ``log_time`` (the receive time, or
the vehicle's clock with ``--tlog-clock vehicle``) and ``publish_time`` (the
publisher's Zenoh timestamp; the receive time when there is none), in ns since the
Unix epoch, and ``sequence`` (the publisher's counter).  MCAP has no per-message
metadata, so the publisher's identity is the channel's: each topic gets one channel
per publisher (Zenoh session ``zid`` and publisher ``eid``, from the sample's source
info), whose metadata ``zenoh.zid`` and ``zenoh.eid`` name it (empty: the samples had
no source info).  With one publisher per topic, as in a landing, that is one channel
per topic.
"""
from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

from mcap.records import Channel as McapChannel
from mcap.records import Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from mavguide.telemetry.live.view import Channel, TelemetryView

__all__ = ["McapLog", "read_messages", "MCAP_NAME", "PROFILE"]

MCAP_NAME = "telemetry.mcap"
PROFILE = ""  # no ROS profile: JSON, protobuf and raw channels
CHUNK_SIZE = 1 << 20


class McapLog:
    """An MCAP file (``path``, created or replaced) fed sample by sample through :attr:`view`."""

    def __init__(self, path: Path):
        self.path = path
        self._file = open(path, "wb")
        self._writer = Writer(self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="mavguide")
        self._ids: dict[tuple[str, tuple[str | None, int | None]], int] = {}
        self._schemas: dict[tuple[str, str, bytes], int] = {}  # a schema is shared by its publishers' channels
        #: ``(zid, eid)`` of the sample being fed: the channel of every message it makes.
        self.origin: tuple[str | None, int | None] = (None, None)
        self._add = self._writer.add_message
        self.view = TelemetryView(self._emit)

    def _emit(self, channel: Channel, log_ns: int, pub_ns: int, seq: int, data: bytes) -> None:
        key = (channel.topic, self.origin)
        cid = self._ids.get(key)
        if cid is None:
            cid = self._ids[key] = self._register(channel)
        self._add(cid, log_ns, data, pub_ns, seq)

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

    def close(self) -> None:
        """Write the last chunk, the summary and the footer; fsync; close."""
        try:
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()


def read_messages(path: Path) -> Iterator[tuple[Schema | None, McapChannel, Message]]:
    """Every message of an MCAP file, in file order, with its channel and schema."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, McapChannel] = {}
    with open(path, "rb") as f:
        for record in StreamReader(f, validate_crcs=True).records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, McapChannel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels[record.channel_id]
                yield schemas.get(channel.schema_id), channel, record
