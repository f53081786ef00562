"""Decoding received samples: raw MAVLink frames to fields, JSON payloads to dicts.

The JSON encoder and decoder are chosen by measurement (``tools/bench_telemetry.py
--codecs`` prints it): orjson when installed, else the standard library.
"""
from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

try:  # orjson: the fastest on this job (see the module docstring); json works without it
    import orjson as _orjson
except ImportError:  # pragma: no cover - orjson is a dependency
    _orjson = None

__all__ = ["MavlinkDecoder", "loads", "dumps", "CODEC"]


def _jsonable(value):
    """JSON form of what pymavlink's to_dict can hold besides JSON types."""
    if isinstance(value, (bytes, bytearray)):
        return value.hex()
    return repr(value)


loads: Callable[[bytes | str], Any]
dumps: Callable[[Any], bytes]
if _orjson is not None:
    CODEC = "orjson"
    loads = _orjson.loads
    _OPTIONS = _orjson.OPT_NON_STR_KEYS

    def dumps(value) -> bytes:
        """Compact JSON bytes; values JSON has no type for are made plain (bytes as hex)."""
        return _orjson.dumps(value, default=_jsonable, option=_OPTIONS)
else:  # pragma: no cover
    CODEC = "json"
    loads = json.loads

    def dumps(value) -> bytes:
        return json.dumps(value, separators=(",", ":"), default=_jsonable).encode()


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
