"""Crash recovery of ``mavguide log``: the CSV and tlog records a killed logger never wrote.

The logger flushes its JSONL before its CSV and tlog files, so on disk those
never hold a record whose JSONL line is missing; a kill can only leave them
behind.  :func:`missing_records` compares the JSONL written since the last
checkpoint with the last record of each file and yields what the files lack,
rebuilt from the JSONL lines: a CSV row from the decoded JSON payload, a tlog
record from the ``frame`` bytes (a line written without them cannot be restored).
"""
from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import mavguide.telemetry.keys as keys
from mavguide.telemetry.files import is_whole_frame, last_csv_row, last_tlog_record


def csv_name(key: str, vehicle: str | None, topic: str) -> str:
    """The CSV file of a JSON key."""
    base = f"{vehicle}.{topic}" if vehicle else key
    return keys.safe_chunk(base.replace("/", ".")) + ".csv"


def missing_records(out: Path, jsonl: Path, start: int) -> Iterator[tuple[str, tuple | None]]:
    """``(file, write arguments)`` of each record the files in ``out`` lack, in order.

    Only the JSONL from byte ``start`` is read (twice: first to find, per file,
    the line of the last record the file holds, then to yield the lines after
    it).  The arguments are ``(rx, ts, payload, zid, eid)`` for a CSV, ``(stamp, packet)``
    for a tlog, and None for a frame whose bytes the JSONL does not hold.
    """
    last: dict[str, tuple | None] = {}
    done: dict[str, int] = {}
    for i, (name, kind, match, _) in enumerate(_derived_lines(jsonl, start)):
        if name not in last:
            last[name] = _last_record(out / name)
        if _same(last[name], kind, match):
            done[name] = i
    for i, (name, _, _, args) in enumerate(_derived_lines(jsonl, start)):
        if i > done.get(name, -1):
            yield name, args


def _same(last: tuple | None, kind: str, match: tuple) -> bool:
    """True if a JSONL line is the file's last record (a frame without bytes: by its stamp)."""
    if last is None:
        return False
    if kind == "lost":
        return last[0] == "tlog" and last[1][0] == match[0]
    return (kind, match) == last


def _last_record(path: Path) -> tuple | None:
    """``(kind, match)`` of the last record of a CSV or tlog, as :func:`_derived` gives it."""
    if not path.exists():
        return None
    if path.suffix == ".tlog":
        found = last_tlog_record(path.read_bytes())
        return None if found is None else ("tlog", found)
    row = last_csv_row(path)
    return None if row is None or len(row) < 2 else ("csv", (row[0], row[1]))


def _derived_lines(jsonl: Path, start: int) -> Iterator[tuple[str, str, tuple, tuple | None]]:
    """``(file, kind, match, write arguments)`` of each JSONL line from ``start`` with a record."""
    with open(jsonl, "rb") as f:
        f.seek(start)
        for line in f:
            try:
                record = json.loads(line)
            except ValueError:
                continue
            found = _derived(record) if isinstance(record, dict) else None
            if found is not None:
                yield found


def _derived(r: dict) -> tuple[str, str, tuple, tuple | None] | None:
    """The file and record of one JSONL line, as ``LogWriter.write`` made them."""
    key, payload, rx, ts = r.get("key"), r.get("payload"), r.get("rx"), r.get("ts")
    if not isinstance(key, str) or not isinstance(rx, float) or "encoding" in r \
            or not (ts is None or isinstance(ts, float)):
        return None
    vehicle, topic = keys.split_key(key)
    frame = r.get("frame")
    mavlink = frame is not None or (topic.startswith("mavlink/") and isinstance(payload, dict)
                                    and "mavpackettype" in payload)
    if not mavlink:
        if not isinstance(payload, dict):
            return None
        match = (repr(rx), "" if ts is None else repr(ts))  # as the CSV writes them
        zid, eid = r.get("zid"), r.get("eid")
        identity = (zid if isinstance(zid, str) else None, eid if type(eid) is int else None)
        return csv_name(key, vehicle, topic), "csv", match, (rx, ts, payload, *identity)
    if not vehicle:
        return None
    name = f"{vehicle}.tlog"
    stamp = r.get("tlog_t")  # the vehicle's clock (see logger.VehicleClock)
    if not isinstance(stamp, float):
        stamp = ts if ts is not None else rx
    stamp_us = int(round(stamp * 1e6))
    try:
        packet = bytes.fromhex(frame) if isinstance(frame, str) else None
    except ValueError:
        packet = None
    if packet is None:  # written by a logger that did not keep the bytes
        return name, "lost", (stamp_us, None), None
    if not is_whole_frame(packet):
        return None
    return name, "tlog", (stamp_us, packet), (stamp, packet)
