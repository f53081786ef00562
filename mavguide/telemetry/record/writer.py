"""The file side of the exports (no Zenoh): one call per recorded sample, every file.

Files (formats in ``docs/telemetry.md``): ``telemetry.jsonl`` (one line per sample),
``<vehicle>.<topic>.csv`` per JSON topic, ``<vehicle>.tlog`` (raw MAVLink frames,
stamped with the publish time or the vehicle's clock) and ``telemetry.mcap`` (every
channel, :mod:`~mavguide.telemetry.record.mcap_log`).  :mod:`~mavguide.telemetry.record.export`
writes them fresh from the recording.
"""
from __future__ import annotations

import json
import logging
from binascii import hexlify
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import mavguide.telemetry.network.keys as keys
from mavguide.defaults import LOG_MAX_FILES, LOG_MAX_KEYS, LOG_MAX_OPEN_FILES
from mavguide.mavlink.framing import is_whole_frame
from mavguide.telemetry.live.decode import MavlinkDecoder, dumps, loads
from mavguide.telemetry.live.view import sequence_of
from mavguide.telemetry.record.files import AppenderPool
from mavguide.telemetry.record.mcap_log import MCAP_NAME, McapLog

__all__ = ["LogWriter", "LogStats", "VehicleClock", "JSONL_NAME", "TLOG_CLOCKS", "csv_name"]

log = logging.getLogger(__name__)

JSON_ENCODING, MAVLINK_ENCODING = keys.JSON_ENCODING, keys.MAVLINK_ENCODING

JSONL_NAME = "telemetry.jsonl"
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
        Samples recorded.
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
        Samples received but not recorded (a write failure stopped the logger, or a
        sample over the recording's largest record): zero unless the logger failed.
    repaired : dict
        Per file, the bytes of damaged records skipped on reading it.
    continued : int
        Bytes of the recording a previous logger left, which this one appended to.
    mcap_samples : int or None
        Samples in the MCAP once it is finished (None: no MCAP exported).
    """

    total: int = 0
    counts: Counter = field(default_factory=Counter)
    other_keys: int = 0
    errors: Counter = field(default_factory=Counter)
    gaps: dict = field(default_factory=dict)
    refused: int = 0
    dropped: int = 0
    repaired: dict = field(default_factory=dict)
    continued: int = 0
    mcap_samples: int | None = None


class _Route:
    """What a key's samples share: its vehicle, its CSV's name, the start of its JSONL lines."""

    __slots__ = ("vehicle", "topic", "csv", "head")

    def __init__(self, vehicle: str | None, topic: str, csv: str, head: str):
        self.vehicle, self.topic, self.csv, self.head = vehicle, topic, csv, head


def csv_name(key: str, vehicle: str | None, topic: str) -> str:
    """The CSV file of a JSON key."""
    base = f"{vehicle}.{topic}" if vehicle else key
    return keys.safe_chunk(base.replace("/", ".")) + ".csv"


class VehicleClock:
    """The vehicle's own clock (``time_boot_ms``), anchored at the receive time of its first
    stamped message: the tlog's stamps and the MCAP's log times with ``--tlog-clock vehicle``.

    In lockstep the vehicle's clock runs faster than the wall; log tools then see the
    flight's real duration.  Messages without a stamp get the last stamp of their
    vehicle (the wall time before any; a sample of no vehicle: the last stamp of any).
    """

    def __init__(self) -> None:
        self._anchor: dict[str, tuple[float, float]] = {}  # vehicle -> (wall, vehicle s)
        self._last: dict[str, float] = {}
        self._latest: float | None = None  # the last stamp of any vehicle

    def stamp(self, vehicle: str | None, wall: float, fields: dict | None) -> float:
        if vehicle is None:
            return wall if self._latest is None else self._latest
        ms = fields.get("time_boot_ms") if fields is not None else None
        if type(ms) is not int:
            return self._last.get(vehicle, wall)
        vehicle_s = ms / 1000.0
        anchor = self._anchor.get(vehicle)
        if anchor is None or vehicle_s < anchor[1] + (self._last[vehicle] - anchor[0]) - CLOCK_RESET:
            anchor = self._anchor[vehicle] = (wall, vehicle_s)
        stamp = anchor[0] + (vehicle_s - anchor[1])
        # Frames arrive out of their clock's order (a setpoint echoes an older state's stamp): the
        # stamps never go back.
        stamp = max(stamp, self._last.get(vehicle, stamp))
        self._last[vehicle] = self._latest = stamp
        return stamp


class LogWriter:
    """The exports' file side (no Zenoh): one call per recorded sample.

    Parameters
    ----------
    out : Path
        Directory the files are written to (new files: the caller gives an empty one).
    formats : set of str
        Of ``jsonl``, ``csv``, ``tlog``, ``mcap``: the files written.
    max_open : int
        Most CSV and tlog files open at once.
    max_files : int
        Most distinct CSV and tlog files.
    max_keys : int
        Most keys counted one by one (and publishers tracked for gaps).
    tlog_clock : str
        ``wall`` (the publish time) or ``vehicle`` (:class:`VehicleClock`: for lockstep and
        sped-up flights): the tlog's stamps and the MCAP's log times.  The MCAP's publish
        time is the wall time either way.
    """

    def __init__(self, out: Path, formats: set[str], max_open=LOG_MAX_OPEN_FILES, max_files=LOG_MAX_FILES,
                 max_keys=LOG_MAX_KEYS, tlog_clock: str = "wall"):
        if tlog_clock not in TLOG_CLOCKS:
            raise ValueError(f"tlog clock must be one of {', '.join(TLOG_CLOCKS)}, got {tlog_clock!r}")
        self.out = out
        self.max_keys = max_keys
        self.stats = LogStats()
        self._last_seq: dict[str, int] = {}
        self._routes: dict[str, _Route] = {}
        self._zids: dict[str | None, str] = {}  # zid -> its JSON
        self._mavlink = MavlinkDecoder()
        self._clock = VehicleClock() if tlog_clock == "vehicle" else None
        self._held = 0
        self._csv, self._tlog = "csv" in formats, "tlog" in formats
        self._jsonl = open(out / JSONL_NAME, "wb") if "jsonl" in formats else None
        self._files = AppenderPool(out, max_open, max_files)
        self._mcap = McapLog(out / MCAP_NAME) if "mcap" in formats else None
        self._mcap_samples = 0

    def write(self, key: str, rx: float, ts: float | None, encoding: str, payload: bytes,
              source: str | None, zid: str | None = None, eid: int | None = None) -> None:
        """Write one sample to every file it belongs to.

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
        if self._mcap is not None:
            self._mcap.origin = (zid, eid)
        # The line is assembled by hand: a JSON payload is copied as received instead of being
        # encoded a second time.
        zid_json = self._zids.get(zid)
        if zid_json is None:
            zid_json = _src_json(zid)
            if len(self._zids) < self.max_keys:
                self._zids[zid] = zid_json
        rx_text, ts_text = repr(rx), "" if ts is None else repr(ts)  # for the JSONL and the CSV
        head = (f'{route.head}{rx_text},"ts":{ts_text or "null"},"src":{_src_json(source)},'
                f'"zid":{zid_json},"eid":{"null" if eid is None else eid}').encode()
        if encoding.startswith(JSON_ENCODING):
            tail = self._write_json(key, route, rx, ts, f"{rx_text},{ts_text},", payload, source, zid, eid)
        elif encoding.startswith(MAVLINK_ENCODING):
            tail = self._write_mavlink(key, route, rx, ts, payload, source)
        else:
            try:
                tail = f',"encoding":{json.dumps(encoding)},"payload":{json.dumps(payload.decode())}'.encode()
            except UnicodeDecodeError:
                tail = f',"encoding":{json.dumps(encoding)},"payload_hex":"{payload.hex()}"'.encode()
        if self._jsonl is not None:
            self._jsonl.write(head + tail + b"}\n")
        if self._held > MAX_HELD_RECORDS:
            self._files.flush()
            self._held = 0

    def _route(self, key: str) -> _Route:
        """A key's first sample: its route, kept for the first ``max_keys`` keys (the ones counted)."""
        counts = self.stats.counts
        if key in counts or len(counts) < self.max_keys:
            counts[key] += 1
        else:
            self.stats.other_keys += 1
        vehicle, topic = keys.split_key(key)
        route = _Route(vehicle, topic, csv_name(key, vehicle, topic), f'{{"key":{json.dumps(key)},"rx":')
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

    def _times(self, vehicle: str | None, rx: float, ts: float | None, fields: dict | None) -> tuple[float, float]:
        """``(the tlog's stamp and the MCAP's log time, the wall time)`` of a sample, in seconds."""
        wall = ts if ts is not None else rx
        return (wall if self._clock is None else self._clock.stamp(vehicle, wall, fields)), wall

    def _write_json(self, key: str, route: _Route, rx: float, ts: float | None, times: str, payload: bytes,
                    source: str | None, zid: str | None, eid: int | None) -> bytes:
        """``times``: the CSV row's first two cells, ``rx`` and ``ts``, and their commas."""
        try:
            decoded = loads(payload)
        except ValueError as exc:  # invalid UTF-8 and invalid JSON alike
            return self._bad(key, payload, f"invalid JSON: {exc}")
        if b"\n" in payload or b"\r" in payload:  # pretty-printed: must become one line
            payload = dumps(decoded)
        if type(decoded) is dict and self._csv:
            appender = self._derived(route.csv)
            if appender is not None:
                appender.write_row(times, decoded, zid, eid)
        if self._mcap is not None:
            stamp, wall = self._times(route.vehicle, rx, ts, None)
            log_s = rx if self._clock is None else stamp
            self._mcap_samples += 1
            self._mcap.view.json_sample(key, route.vehicle, route.topic, int(log_s * 1e9), int(wall * 1e9),
                                        sequence_of(source), dumps(decoded), decoded)
        return b',"payload":' + payload

    def _write_mavlink(self, key: str, route: _Route, rx: float, ts: float | None, payload: bytes,
                       source: str | None) -> bytes:
        frame = b',"frame":"' + hexlify(payload) + b'"'  # the bytes, from which a tlog can be rebuilt
        try:
            fields = self._mavlink.decode(payload)
        except ValueError as exc:
            self.stats.errors[key] += 1
            fields = None
            tail = f',"payload":null,"error":{json.dumps(str(exc))}'.encode() + frame
        text = None if fields is None else dumps(fields)
        vehicle = route.vehicle
        stamp, wall = self._times(vehicle, rx, ts, fields)
        if self._clock is not None and vehicle:
            frame += b',"tlog_t":' + repr(stamp).encode()
        # The tlog keeps every whole frame, even one our dialect cannot decode;
        # never a fragment, which would make the rest of the file unreadable.
        # (A decoded frame is whole: both decoders check its length against its header.)
        if vehicle and self._tlog and (fields is not None or is_whole_frame(payload)):
            appender = self._derived(f"{vehicle}.tlog")
            if appender is not None:
                appender.write(stamp, payload)
        if self._mcap is not None:
            log_s = rx if self._clock is None else stamp
            self._mcap_samples += 1
            view = self._mcap.view
            # A channel's schema comes from its first sample's fields as JSON has them (a NaN is null):
            # decoded back from the text for a new channel only.
            as_json = fields if text is None or view.has_channel(key) else loads(text)
            view.mavlink_sample(key, vehicle, key.rsplit("/", 1)[-1], int(log_s * 1e9), int(wall * 1e9),
                                sequence_of(source), payload, as_json, text)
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

    def new_session(self) -> None:
        """The samples from here on are the ones counted (a continued recording's new part)."""
        self.stats = LogStats()
        self._last_seq.clear()
        self._mcap_samples = 0

    def close(self) -> LogStats:
        """Flush, sync and close every file; the statistics."""
        self._files.close()
        if self._jsonl is not None:
            self._jsonl.close()
        if self._mcap is not None:
            self._mcap.close()
            self.stats.mcap_samples = self._mcap_samples
        return self.stats


def _src_json(source: str | None) -> str:
    if source is None:
        return "null"
    if source.isprintable() and '"' not in source and "\\" not in source:
        return f'"{source}"'
    return json.dumps(source)
