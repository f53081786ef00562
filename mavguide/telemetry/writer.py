"""The file side of ``mavguide log`` (no Zenoh): one call per sample, every file.

Files in the output directory (formats in ``docs/telemetry.md``): ``telemetry.jsonl``
(one line per sample), ``<vehicle>.<topic>.csv`` per JSON topic, ``<vehicle>.tlog``
(raw MAVLink frames, stamped with the publish time or the vehicle's clock), ``telemetry.mcap`` (every
channel, :mod:`~mavguide.telemetry.mcap_log`) and ``.mavguide-log.lock`` (the
directory's lock, holding the recovery checkpoint).  Existing files are appended to,
after repairing a torn end; the MCAP is rebuilt from the JSONL.  The JSONL leads the
other files on disk, so a restarted logger rebuilds their tail from it.
"""
from __future__ import annotations

import fcntl
import json
import logging
import os
import time
from binascii import hexlify
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import mavguide.telemetry.keys as keys
from mavguide.defaults import LOG_MAX_FILES, LOG_MAX_KEYS, LOG_MAX_OPEN_FILES
from mavguide.telemetry.decode import MavlinkDecoder, dumps, loads
from mavguide.telemetry.files import AppenderPool, LineAppender, LogFileError, is_whole_frame
from mavguide.telemetry.mcap_follow import McapFollower
from mavguide.telemetry.mcap_log import MCAP_NAME
from mavguide.telemetry.recovery import csv_name, missing_records

__all__ = ["LogWriter", "LogStats", "VehicleClock", "JSONL_NAME", "LOCK_NAME", "MCAP_NAME", "TLOG_CLOCKS"]

log = logging.getLogger(__name__)

JSON_ENCODING, MAVLINK_ENCODING = keys.JSON_ENCODING, keys.MAVLINK_ENCODING

JSONL_NAME = "telemetry.jsonl"
LOCK_NAME = ".mavguide-log.lock"
#: Records the CSV and tlog appenders may hold in memory before a flush is forced.
MAX_HELD_RECORDS = 16384
TLOG_CLOCKS = ("wall", "vehicle")
#: A vehicle clock that goes back by more than this, seconds, is a restarted vehicle.
CLOCK_RESET = 1.0


@dataclass
class LogStats:
    """What a logger wrote.

    Attributes
    ----------
    total : int
        Samples written to the JSONL.
    counts : Counter
        Samples per key, for the first ``max_keys`` distinct keys.
    other_keys : int
        Samples of further keys (in ``total`` and the JSONL, not in ``counts``).
    errors : Counter
        Samples per key that could not be decoded (kept in the jsonl, raw).
    gaps : dict
        Per publisher name, sequence numbers never received.
    refused : int
        Samples not written to a CSV or tlog because the file limit was
        reached (they are in the JSONL).
    dropped : int
        Samples received but not written at all (a write failure stopped the
        logger): zero unless the logger failed.
    repaired : dict
        Per file, the bytes of a torn end cut off before appending.
    recovered : dict
        Crash recovery at start: ``restored`` (per file, records rebuilt from the
        JSONL), ``unrestorable`` (per tlog, frames the JSONL holds no bytes of) and
        ``mcap`` (samples of a torn MCAP rewritten from the JSONL).
    mcap_samples : int or None
        Samples in the MCAP once it is finished (None: no MCAP, or its writer failed).
    """

    total: int = 0
    counts: Counter = field(default_factory=Counter)
    other_keys: int = 0
    errors: Counter = field(default_factory=Counter)
    gaps: dict = field(default_factory=dict)
    refused: int = 0
    dropped: int = 0
    repaired: dict = field(default_factory=dict)
    recovered: dict = field(default_factory=dict)
    mcap_samples: int | None = None


class _Route:
    """What a key's samples share: its vehicle, its CSV's name, the start of its JSONL lines."""

    __slots__ = ("vehicle", "csv", "head")

    def __init__(self, vehicle: str | None, csv: str, head: str):
        self.vehicle, self.csv, self.head = vehicle, csv, head


class VehicleClock:
    """The tlog's time stamps: the vehicle's own clock (``time_boot_ms``), anchored at the
    receive time of its first stamped message.

    In lockstep the vehicle's clock runs faster than the wall; log tools reading the
    tlog then see the flight's real duration.  Messages without a stamp get the
    last stamp of their vehicle (the wall time before any).
    """

    def __init__(self) -> None:
        self._anchor: dict[str, tuple[float, float]] = {}  # vehicle -> (wall, vehicle s)
        self._last: dict[str, float] = {}

    def stamp(self, vehicle: str, wall: float, fields: dict | None) -> float:
        ms = fields.get("time_boot_ms") if fields is not None else None
        if type(ms) is not int:
            return self._last.get(vehicle, wall)
        vehicle_s = ms / 1000.0
        anchor = self._anchor.get(vehicle)
        if anchor is None or vehicle_s < anchor[1] + (self._last[vehicle] - anchor[0]) - CLOCK_RESET:
            anchor = self._anchor[vehicle] = (wall, vehicle_s)
        stamp = anchor[0] + (vehicle_s - anchor[1])
        # Frames arrive out of their clock's order (a setpoint echoes an older state's stamp): a
        # tlog's stamps never go back.
        stamp = max(stamp, self._last.get(vehicle, stamp))
        self._last[vehicle] = stamp
        return stamp


class LogWriter:
    """The file side of the logger (no Zenoh): one call per sample.

    Parameters
    ----------
    out : Path
        Output directory, created if needed.  One logger at a time per
        directory (enforced with a lock file).
    max_open : int
        Most CSV and tlog files open at once.
    max_files : int
        Most distinct CSV and tlog files (besides those already in ``out``).
    max_keys : int
        Most keys counted one by one (and publishers tracked for gaps).
    mcap : bool
        Also write ``telemetry.mcap``.
    chunk_interval : float
        Longest time, seconds, an MCAP chunk stays open.
    tlog_clock : str
        The tlog's time stamps: ``wall`` (the publish time) or ``vehicle`` (the
        vehicle's ``time_boot_ms``, :class:`VehicleClock`: for lockstep flights).

    Raises
    ------
    LogFileError
        Another logger holds the directory, or an existing file is not ours.
    """

    def __init__(self, out: Path, max_open=LOG_MAX_OPEN_FILES, max_files=LOG_MAX_FILES, max_keys=LOG_MAX_KEYS,
                 mcap: bool = True, chunk_interval: float = 1.0, tlog_clock: str = "wall"):
        if tlog_clock not in TLOG_CLOCKS:
            raise ValueError(f"tlog clock must be one of {', '.join(TLOG_CLOCKS)}, got {tlog_clock!r}")
        self.out = out
        self.max_keys = max_keys
        out.mkdir(parents=True, exist_ok=True)
        self._lock = os.open(out / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(self._lock)
            raise LogFileError(f"{out}: another mavguide log is writing there") from None
        self.stats = LogStats()
        self.last_sample = time.monotonic()
        self._last_seq: dict[str, int] = {}
        self._routes: dict[str, _Route] = {}
        self._zids: dict[str | None, str] = {}  # zid -> its JSON
        self._mavlink = MavlinkDecoder()
        self._clock = VehicleClock() if tlog_clock == "vehicle" else None
        self._held = 0
        self._unsaved = False
        self._mcap: McapFollower | None = None
        self._mcap_torn = False
        try:
            self._jsonl = LineAppender(out / JSONL_NAME)
        except BaseException:
            os.close(self._lock)
            raise
        if self._jsonl.repaired:
            self.stats.repaired[JSONL_NAME] = self._jsonl.repaired
        try:
            # Every file is repaired now, not when its first sample arrives: a file a
            # killed logger tore is readable again even if its topic never returns.
            self._files = AppenderPool(out, max_open, max_files, self._jsonl.flush)
        except BaseException:
            self._jsonl.close()
            os.close(self._lock)
            raise
        self.stats.repaired.update(self._files.repaired)
        self._recover(self._checkpoint())
        if mcap:
            self._open_mcap(chunk_interval)

    def write(self, key: str, rx: float, ts: float | None, encoding: str, payload: bytes,
              source: str | None, zid: str | None = None, eid: int | None = None) -> None:
        """Write one sample to the jsonl and to its CSV or tlog (the MCAP follows the JSONL).

        ``zid``, ``eid``: the publishing session and its publisher, from the sample's source info
        (None: the sample had none), kept in every record.
        """
        route = self._routes.get(key)
        if route is None:
            route = self._route(key)
        else:  # a key with a route is one of the first max_keys: counted one by one
            self.stats.counts[key] += 1
        self.stats.total += 1
        if source:
            self._track_seq(source)
        # The line is assembled by hand: this runs for every sample, and a JSON
        # payload is copied as received instead of being encoded a second time.
        zid_json = self._zids.get(zid)
        if zid_json is None:
            zid_json = _src_json(zid)
            if len(self._zids) < self.max_keys:
                self._zids[zid] = zid_json
        rx_text, ts_text = repr(rx), "" if ts is None else repr(ts)  # for the JSONL and the CSV
        head = (f'{route.head}{rx_text},"ts":{ts_text or "null"},"src":{_src_json(source)},'
                f'"zid":{zid_json},"eid":{"null" if eid is None else eid}').encode()
        if encoding.startswith(JSON_ENCODING):
            tail = self._write_json(key, route, f"{rx_text},{ts_text},", payload, zid, eid)
        elif encoding.startswith(MAVLINK_ENCODING):
            tail = self._write_mavlink(key, route, rx, ts, payload)
        else:
            try:
                tail = f',"encoding":{json.dumps(encoding)},"payload":{json.dumps(payload.decode())}'.encode()
            except UnicodeDecodeError:
                tail = f',"encoding":{json.dumps(encoding)},"payload_hex":"{payload.hex()}"'.encode()
        self._jsonl.write(head + tail + b"}\n")
        self._unsaved = True
        if self._held > MAX_HELD_RECORDS:
            self.flush()

    def _route(self, key: str) -> _Route:
        """A key's first sample: its route, kept for the first ``max_keys`` keys (the ones counted)."""
        counts = self.stats.counts
        if key in counts or len(counts) < self.max_keys:
            counts[key] += 1
        else:
            self.stats.other_keys += 1
        vehicle, topic = keys.split_key(key)
        route = _Route(vehicle, csv_name(key, vehicle, topic), f'{{"key":{json.dumps(key)},"rx":')
        if len(self._routes) < self.max_keys:
            self._routes[key] = route
        return route

    def _derived(self, name: str):
        appender = self._files.get(name)
        if appender is None:
            self.stats.refused += 1
        else:
            self._held += 1
        return appender

    def _write_json(self, key: str, route: _Route, times: str, payload: bytes, zid: str | None,
                    eid: int | None) -> bytes:
        """``times``: the CSV row's first two cells, ``rx`` and ``ts``, and their commas."""
        try:
            decoded = loads(payload)
        except ValueError as exc:  # invalid UTF-8 and invalid JSON alike
            return self._bad(key, payload, f"invalid JSON: {exc}")
        if b"\n" in payload or b"\r" in payload:  # pretty-printed: must become one line
            payload = dumps(decoded)
        if type(decoded) is dict:
            appender = self._derived(route.csv)
            if appender is not None:
                appender.write_row(times, decoded, zid, eid)
        return b',"payload":' + payload

    def _write_mavlink(self, key: str, route: _Route, rx: float, ts: float | None, payload: bytes) -> bytes:
        frame = b',"frame":"' + hexlify(payload) + b'"'  # the bytes, from which a tlog can be rebuilt
        try:
            fields = self._mavlink.decode(payload)
        except ValueError as exc:
            self.stats.errors[key] += 1
            fields = None
            tail = f',"payload":null,"error":{json.dumps(str(exc))}'.encode() + frame
        text = None if fields is None else dumps(fields)
        # The tlog keeps every whole frame, even one our dialect cannot decode;
        # never a fragment, which would make the rest of the file unreadable.
        # (A decoded frame is whole: both decoders check its length against its header.)
        vehicle = route.vehicle
        if vehicle and (fields is not None or is_whole_frame(payload)):
            stamp = ts if ts is not None else rx
            if self._clock is not None:
                stamp = self._clock.stamp(vehicle, stamp, fields)
                frame += b',"tlog_t":' + repr(stamp).encode()
            appender = self._derived(f"{vehicle}.tlog")
            if appender is not None:
                appender.write(stamp, payload)
        if text is None:
            return tail
        return b',"payload":' + text + frame

    def _bad(self, key: str, payload: bytes, why: str) -> bytes:
        self.stats.errors[key] += 1
        return f',"payload":null,"error":{json.dumps(why)},"payload_hex":"{payload.hex()}"'.encode()

    def _track_seq(self, source: str | None) -> None:
        name, _, seq_text = (source or "").rpartition("/")
        if not name or not seq_text.isdigit():
            return
        seq = int(seq_text)
        last = self._last_seq.get(name)
        if last is None and len(self._last_seq) >= self.max_keys:
            return
        # A sequence number that goes back is a restarted publisher, not a gap.
        if last is not None and seq > last + 1:
            self.stats.gaps[name] = self.stats.gaps.get(name, 0) + seq - last - 1
        self._last_seq[name] = seq

    def flush(self) -> None:
        """Hand everything written so far to the operating system, the JSONL first."""
        self._jsonl.flush()
        if self._held:
            self._files.flush()
            self._held = 0
        if self._unsaved:
            self._save_checkpoint()

    def flush_jsonl(self) -> None:
        """Hand the JSONL alone to the operating system (the CSV and tlog records stay held)."""
        self._jsonl.flush()

    def close(self) -> None:
        """Flush, sync and close every file, then release the directory."""
        try:
            self._files.close()
            self._jsonl.flush()
            self._save_checkpoint()
            self._jsonl.close()
            self._close_mcap()
        finally:
            os.close(self._lock)

    # -- crash recovery -------------------------------------------------------------

    def _checkpoint(self) -> int:
        """JSONL offset up to which the CSV and tlog files were complete (0: unknown)."""
        text = os.pread(self._lock, 64, 0).decode("ascii", "replace").strip()
        offset = int(text) if text.isdigit() else 0
        return offset if offset <= self._jsonl.size() else 0  # a JSONL replaced: check it all

    def _save_checkpoint(self) -> None:
        # Fixed width, one small write: a kill leaves the old value or the new one.
        os.pwrite(self._lock, b"%020d\n" % self._jsonl.size(), 0)
        self._unsaved = False

    def _recover(self, start: int) -> None:
        """Rebuild the CSV and tlog records missing after the JSONL offset ``start``."""
        self._jsonl.flush()
        if self._jsonl.size() <= start:
            return
        restored: Counter[str] = Counter()  # records rebuilt, per file
        lost: Counter[str] = Counter()  # frames the JSONL has no bytes of, per file
        for name, args in missing_records(self.out, self.out / JSONL_NAME, start):
            if args is None:
                lost[name] += 1
                continue
            appender = self._derived(name)
            if appender is not None:
                appender.write(*args)
                restored[name] += 1
        self.flush()
        self._save_checkpoint()
        if restored or lost:
            self.stats.recovered = {"restored": dict(restored), "unrestorable": dict(lost)}
            log.warning("rebuilt from %s: %s", JSONL_NAME, self.stats.recovered)

    def _open_mcap(self, chunk_interval: float) -> None:
        """Start the MCAP writer process; an MCAP already there (torn or not) is rewritten from the JSONL."""
        from mavguide.telemetry.rebuild import is_closed_mcap

        path = self.out / MCAP_NAME
        self._mcap_torn = path.exists() and not is_closed_mcap(path)
        self._jsonl.flush()
        self._mcap = McapFollower(self.out, chunk_interval)

    def _close_mcap(self) -> None:
        """Wait for the MCAP writer to read the closed JSONL to its end and finish the file."""
        if self._mcap is None:
            return
        self.stats.mcap_samples = self._mcap.close()
        if self.stats.mcap_samples is None:
            log.error("the MCAP writer failed: %s is incomplete (rebuilt at the next start)", MCAP_NAME)
        elif self._mcap_torn:  # a killed logger's file: say so (a closed one is only rewritten)
            self.stats.recovered = {**self.stats.recovered, "mcap": self.stats.mcap_samples}
            log.warning("rebuilt %s from %s: %d samples", MCAP_NAME, JSONL_NAME, self.stats.mcap_samples)


def _src_json(source: str | None) -> str:
    if source is None:
        return "null"
    if source.isprintable() and '"' not in source and "\\" not in source:
        return f'"{source}"'
    return json.dumps(source)
