"""The MCAP file from the JSONL, line by line (what the MCAP writer process does).

The JSONL holds every sample the MCAP holds: the JSON payloads, the decoded MAVLink
fields and the frames' bytes, with the receive and publish times.
"""
from __future__ import annotations

from pathlib import Path

import mavguide.telemetry.keys as keys
from mavguide.telemetry.decode import dumps, loads
from mavguide.telemetry.mcap_log import McapLog, sequence_of

__all__ = ["replay", "feed_line", "is_closed_mcap"]

MCAP_MAGIC = b"\x89MCAP0\r\n"


def is_closed_mcap(path: Path) -> bool:
    """True if the file ends with the MCAP magic (a writer finished it: summary and footer)."""
    size = path.stat().st_size
    if size < 2 * len(MCAP_MAGIC):
        return False
    with open(path, "rb") as f:
        f.seek(size - len(MCAP_MAGIC))
        return f.read() == MCAP_MAGIC


def replay(jsonl: Path, mcap: McapLog) -> int:
    """Feed every JSONL line with an MCAP message into ``mcap``; return the samples fed."""
    count = 0
    with open(jsonl, "rb") as f:
        for line in f:
            count += feed_line(line, mcap)
    return count


def feed_line(line: bytes, mcap: McapLog) -> int:
    """Feed one JSONL line into ``mcap``; 1 if it held an MCAP sample, else 0."""
    try:
        r = loads(line)
    except ValueError:
        return 0
    return 1 if type(r) is dict and _feed(r, mcap) else 0


def _feed(r: dict, mcap: McapLog) -> bool:
    key, rx, ts, payload = r.get("key"), r.get("rx"), r.get("ts"), r.get("payload")
    if not isinstance(key, str) or not isinstance(rx, float) or "encoding" in r:
        return False
    vehicle, topic = keys.split_key(key)
    seq = sequence_of(r.get("src"))
    zid, eid = r.get("zid"), r.get("eid")
    mcap.origin = (zid if isinstance(zid, str) else None, eid if type(eid) is int else None)
    frame = r.get("frame")
    if isinstance(frame, str):  # undecodable frames too: the raw channel has every frame
        try:
            packet = bytes.fromhex(frame)
        except ValueError:
            return False
        fields = payload if isinstance(payload, dict) else None
        mcap.mavlink_sample(key, vehicle, rx, ts, seq, packet, fields, None if fields is None else dumps(fields))
        return True
    if "error" in r or "payload" not in r:  # JSON that did not decode is not in the MCAP
        return False
    mcap.json_sample(key, vehicle, topic, rx, ts, seq, dumps(payload), payload)
    return True
