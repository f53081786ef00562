"""The telemetry's wire format: key layout, encodings, schema versions, and the payloads' encoding
(:func:`encode_json`, the publisher's) and decoding (:func:`decode_sample`, the exports' and the live
view's).

The JSON codec is chosen by measurement (``tools/bench_telemetry.py --codecs`` prints it): orjson,
ahead of msgspec and far ahead of the standard library on the mix of a landing (decoding JSON samples,
encoding payloads and decoded MAVLink fields).  MAVLink frames are decoded by
:class:`~mavguide.mavlink.datagram.FrameDecoder` (pymavlink's, whose errors name what is wrong with a
frame).  See ``docs/telemetry.md`` for the documented layout and schemas.
"""
from __future__ import annotations

import dataclasses
import enum
import json
import math
import re
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import orjson

if TYPE_CHECKING:  # the callers make the decoder: the receive loop loads no pymavlink
    from mavguide.mavlink.datagram import FrameDecoder

PREFIX = "mavguide"
#: Liveliness tokens: ``mavguide/@alive/<role>/<name>/<zid>``.  The ``@alive`` chunk
#: is a verbatim chunk, so ``mavguide/**`` subscribers never match it by accident.
#: The session id makes every token distinct: Zenoh merges tokens of one key, so
#: a logger restarted under the same name would otherwise never be announced.
ALIVE = f"{PREFIX}/@alive"
ROLES = ("node", "bridge", "logger")
#: Each logger's queryable ``mavguide/@barrier/<name>/<zid>``: a query travels behind the
#: samples sent before it, so a logger's reply means it has received all of them.
BARRIER = f"{PREFIX}/@barrier"

JSON_ENCODING = "application/json"
MAVLINK_ENCODING = "application/x-mavlink"
CODEC = "orjson"  # measured against json and msgspec: tools/bench_telemetry.py --codecs

#: Schema version of each JSON topic; bump one when its fields change meaning.
SCHEMA_VERSIONS = {"state": 1, "setpoint": 1, "plan": 1, "event": 1}

_CHUNK = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]*")


def check_chunk(value: str, what: str) -> str:
    """Return ``value`` if it is usable as one key chunk, else raise ValueError.

    Letters, digits, ``_``, ``.`` and ``-``, not starting with ``.`` or ``-``:
    safe both as a Zenoh key chunk and as a file name.
    """
    if not isinstance(value, str) or not _CHUNK.fullmatch(value):
        raise ValueError(f"{what} must be letters, digits, '_', '.' or '-' "
                         f"(not starting with '.' or '-'), got {value!r}")
    return value


def safe_chunk(value: str) -> str:
    """``value`` with every character a key chunk cannot hold replaced by ``_``."""
    cleaned = re.sub(r"[^A-Za-z0-9_.\-]", "_", value)
    return cleaned if _CHUNK.fullmatch(cleaned) else f"_{cleaned}"


def topic_key(vehicle: str, topic: str) -> str:
    """``mavguide/<vehicle>/<topic>`` (a MAVLink message's topic: ``mavlink/<MESSAGE_NAME>``)."""
    return f"{PREFIX}/{vehicle}/{topic}"


def alive_key(role: str, name: str, zid: str) -> str:
    """Liveliness key ``mavguide/@alive/<role>/<name>/<zid>``."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {', '.join(ROLES)}, got {role!r}")
    return f"{ALIVE}/{role}/{check_chunk(name, 'name')}/{zid}"


def alive_name(key: str) -> str:
    """The ``<name>`` of a liveliness key."""
    return key.split("/")[3]


def split_key(key: str) -> tuple[str | None, str]:
    """``(vehicle, topic)`` of a ``mavguide/<vehicle>/<topic...>`` key.

    Keys outside that layout give ``(None, key)``.
    """
    parts = key.split("/", 2)
    if len(parts) == 3 and parts[0] == PREFIX and parts[1] and parts[2]:
        return parts[1], parts[2]
    return None, key


def split_source(source: str | None) -> tuple[str, int] | None:
    """``(publisher name, sequence number)`` of a sample's ``<name>/<seq>`` attachment (ASCII digits),
    or None."""
    name, _, seq = (source or "").rpartition("/")
    return (name, int(seq)) if name and seq.isascii() and seq.isdigit() else None


def _plain(value):
    """``value`` with numpy, dataclasses, enums, bytes (as hex) and non-finite floats made JSON-plain."""
    if isinstance(value, (bytes, bytearray)):  # the payload of a frame pymavlink cannot decode
        return value.hex()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.ndarray, np.generic)):
        return _plain(value.tolist())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _plain(dataclasses.asdict(value))
    if isinstance(value, enum.Enum):
        return _plain(value.value)  # as orjson writes an enum
    if value is None or isinstance(value, (str, int, bool)):
        return value
    raise TypeError(f"cannot encode {type(value).__name__} as JSON: {value!r:.60}")


def encode_json(value: Any) -> bytes:
    """Compact JSON bytes of ``value`` (a payload's fields, a decoded frame's, a JSON Schema); NaN and
    infinities become ``null``, bytes their hex.

    orjson first (the publisher's cost per message, ``tools/bench_telemetry.py --codecs``); what it
    refuses (a key that is not a string, an integer past 64 bits, bytes, a type it does not know)
    goes through :func:`_plain` and the standard library.

    Raises
    ------
    TypeError
        A value that has no JSON form.
    """
    try:
        # Copied to its own size: orjson's bytes keep the 4 KiB it wrote them into, and a publisher's
        # queue holds up to 65536 of them (measured: 393 MB for 100k state payloads, 24 MB copied).
        return bytes(memoryview(orjson.dumps(value, option=orjson.OPT_SERIALIZE_NUMPY)))
    except TypeError:  # orjson.JSONEncodeError
        return json.dumps(_plain(value), separators=(",", ":"), allow_nan=False).encode()


@dataclasses.dataclass(frozen=True, slots=True)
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
