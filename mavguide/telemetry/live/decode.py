"""Decoding received samples: raw MAVLink frames to fields, JSON payloads to dicts.

The JSON encoder and decoder are chosen by measurement (``tools/bench_telemetry.py
--codecs`` prints it): orjson, ahead of msgspec and far ahead of the standard library
on the mix of a landing (decoding JSON samples and encoding decoded MAVLink fields).

MAVLink frames are decoded per message id with what pymavlink's generated class of
that id holds (its ``struct`` unpacker, field order, array lengths, CRC extra) and
pymavlink's own CRC: the fields of :meth:`MAVLink_message.to_dict` without building a
message object, about four times faster.  Any frame this path does not accept (an
unknown id, a bad length or CRC, a short header) goes to pymavlink's ``decode``,
so errors and unknown messages read exactly as pymavlink words them.
"""
from __future__ import annotations

import struct
from collections.abc import Callable
from operator import itemgetter
from typing import Any

import orjson

from mavguide.mavlink.framing import frame_header

__all__ = ["MavlinkDecoder", "loads", "dumps", "CODEC"]

CODEC = "orjson"  # measured against json and msgspec: tools/bench_telemetry.py --codecs
#: JSON bytes (or str) to Python values; raises ValueError (orjson.JSONDecodeError) when invalid.
loads: Callable[[bytes | str], Any] = orjson.loads

_CRC = struct.Struct("<H")


def _jsonable(value):
    """JSON form of what pymavlink's to_dict can hold besides JSON types."""
    if isinstance(value, (bytes, bytearray)):
        return value.hex()
    return repr(value)


def dumps(value) -> bytes:
    """Compact JSON bytes; NaN and infinities become null, bytes become hex."""
    return orjson.dumps(value, default=_jsonable, option=orjson.OPT_NON_STR_KEYS)


class _Layout:
    """One message id's payload, from its pymavlink class: unpack, reorder, name the fields."""

    __slots__ = ("name", "crc_extra", "size", "unpack", "fields", "get", "chars", "arrays", "cls")

    def __init__(self, cls: Any) -> None:
        self.name: str = cls.msgname
        self.crc_extra = bytes((cls.crc_extra,))
        self.size: int = cls.unpacker.size
        self.unpack = cls.unpacker.unpack_from
        self.fields: list[str] = list(cls.fieldnames)
        lengths, orders = cls.lengths, cls.orders
        # Where each field (declaration order) starts in the unpacked tuple (wire order).
        starts = [sum(lengths[:order]) for order in orders]
        self.get = itemgetter(*starts) if len(starts) > 1 else (lambda t, i=starts[0]: (t[i],))
        # A char field is turned into text by the class's constructor, in more than one way:
        # messages with one are built by their class, as pymavlink's decode does.
        self.chars = [k for k, kind in enumerate(cls.fieldtypes) if kind == "char"]
        self.cls = cls
        # An array other than char[] becomes a list: (field index, start, length).
        self.arrays = [(k, start, lengths[order]) for k, (start, order) in enumerate(zip(starts, orders, strict=True))
                       if lengths[order] > 1 and cls.fieldtypes[k] != "char"]

    def fields_of(self, frame: bytes, start: int, end: int) -> dict:
        """``to_dict`` of the message whose payload is ``frame[start:end]`` (zero-extended to full
        length, as pymavlink does)."""
        if end - start < self.size:
            frame, start = frame[start:end] + bytes(self.size - (end - start)), 0
        t = self.unpack(frame, start)
        values = list(self.get(t))
        for k, first, n in self.arrays:
            values[k] = list(t[first:first + n])
        if self.chars:
            for k in self.chars:
                values[k] = values[k].rstrip(b"\x00")
            return self.cls(*values).to_dict()
        out: dict[str, Any] = {"mavpackettype": self.name}
        out.update(zip(self.fields, values, strict=True))
        return out


class MavlinkDecoder:
    """Decode single raw MAVLink frames (MAVLink 1 or 2, the project's dialect)."""

    def __init__(self) -> None:
        from mavguide.mavlink.dialect import mavlink
        self._mav = mavlink.MAVLink(None)
        self._map = mavlink.mavlink_map
        crc = mavlink.x25crc
        # pymavlink's CRC function itself when it has one (fastcrc), else its x25crc class.
        self._crc = mavlink.mcrf4xx or (lambda data, start: crc(data).crc)
        self._layouts: dict[int, _Layout] = {}

    def decode(self, packet: bytes) -> dict:
        """The message's fields (with ``mavpackettype``).

        Raises
        ------
        ValueError
            Not one valid frame (bad magic, length or CRC).
        """
        fields = self._fast(packet)
        if fields is not None:
            return fields
        try:
            msg = self._mav.decode(bytearray(packet))
        except Exception as exc:  # pymavlink raises its own MAVError and others
            raise ValueError(f"undecodable MAVLink frame: {exc}") from None
        return msg.to_dict()

    def _fast(self, packet: bytes) -> dict | None:
        """The fields of a well-formed frame of a known id; None for anything else (pymavlink decides)."""
        found = frame_header(packet)
        if found is None:
            return None
        header, msgid, end = found
        layout = self._layouts.get(msgid)
        if layout is None:
            cls = self._map.get(msgid)
            if cls is None:
                return None
            layout = self._layouts[msgid] = _Layout(cls)
        if self._crc(packet[1:end] + layout.crc_extra, 0xFFFF) != _CRC.unpack_from(packet, end)[0]:
            return None
        return layout.fields_of(packet, header, end)
