"""Decoding received samples: raw MAVLink frames to fields, JSON payloads to dicts.

The JSON encoder and decoder are chosen by measurement (``tools/bench_telemetry.py
--codecs`` prints it): orjson, ahead of msgspec and far ahead of the standard library
on the mix of a landing (decoding JSON samples and encoding decoded MAVLink fields); the encoder is
the publisher's, :func:`~mavguide.telemetry.network.keys.encode_json`.

MAVLink frames are decoded by :class:`~mavguide.mavlink.datagram.FrameDecoder` (pymavlink's, whose
errors name what is wrong with a frame).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import orjson

from mavguide.mavlink.datagram import FrameDecoder
from mavguide.telemetry.network.keys import JSON_ENCODING, MAVLINK_ENCODING, encode_json

__all__ = ["Decoded", "decode_sample", "CODEC"]

CODEC = "orjson"  # measured against json and msgspec: tools/bench_telemetry.py --codecs


@dataclass(frozen=True, slots=True)
class Decoded:
    """One sample decoded: ``kind`` (``json``, ``mavlink`` or ``other``), its ``value`` (the JSON value,
    the MAVLink fields; None when undecodable, with the reason in ``error``) and the value's compact
    JSON ``text`` on one line (a JSON payload as received when it is one line)."""

    kind: str
    value: Any = None
    text: bytes | None = None
    error: str | None = None


def decode_sample(encoding: str, payload: bytes, mav: FrameDecoder) -> Decoded:
    """The sample's payload decoded by its encoding (the recording's exports and the live view alike)."""
    if encoding.startswith(JSON_ENCODING):
        try:
            value = orjson.loads(payload)
        except ValueError as exc:  # invalid UTF-8 and invalid JSON alike
            return Decoded("json", error=f"invalid JSON: {exc}")
        # A pretty-printed payload must become one line.
        return Decoded("json", value, encode_json(value) if b"\n" in payload or b"\r" in payload else payload)
    if encoding.startswith(MAVLINK_ENCODING):
        try:
            fields = mav.decode(payload)
        except ValueError as exc:
            return Decoded("mavlink", error=str(exc))
        return Decoded("mavlink", fields, encode_json(fields))
    return Decoded("other")
