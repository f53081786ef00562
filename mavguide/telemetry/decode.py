"""Decoding received samples: raw MAVLink frames to fields, JSON payloads to dicts.

The JSON encoder and decoder are chosen by measurement (``tools/bench_telemetry.py
--codecs`` prints it): orjson, ahead of msgspec and far ahead of the standard library
on the mix of a landing (decoding JSON samples and encoding decoded MAVLink fields).
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import orjson

__all__ = ["MavlinkDecoder", "loads", "dumps", "CODEC"]

CODEC = "orjson"  # measured against json and msgspec: tools/bench_telemetry.py --codecs
#: JSON bytes (or str) to Python values; raises ValueError (orjson.JSONDecodeError) when invalid.
loads: Callable[[bytes | str], Any] = orjson.loads


def _jsonable(value):
    """JSON form of what pymavlink's to_dict can hold besides JSON types."""
    if isinstance(value, (bytes, bytearray)):
        return value.hex()
    return repr(value)


def dumps(value) -> bytes:
    """Compact JSON bytes; NaN and infinities become null, bytes become hex."""
    return orjson.dumps(value, default=_jsonable, option=orjson.OPT_NON_STR_KEYS)


class MavlinkDecoder:
    """Decode single raw MAVLink frames (MAVLink 1 or 2, the project's dialect)."""

    def __init__(self):
        from mavguide.mavlink.dialect import mavlink
        self._mav = mavlink.MAVLink(None)

    def decode(self, packet: bytes) -> dict:
        """The message's fields (with ``mavpackettype``).

        Raises
        ------
        ValueError
            Not one valid frame (bad magic, length or CRC).
        """
        try:
            msg = self._mav.decode(bytearray(packet))
        except Exception as exc:  # pymavlink raises its own MAVError and others
            raise ValueError(f"undecodable MAVLink frame: {exc}") from None
        return msg.to_dict()
