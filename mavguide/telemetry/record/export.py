"""Exports of a recording: ``telemetry.jsonl``, a CSV per JSON topic, a tlog per vehicle, ``telemetry.mcap``.

:func:`export` reads ``telemetry.raw`` from its start (:func:`~mavguide.telemetry.record.raw.read_records`,
bounded memory) and writes every chosen file anew, one pass, through :class:`LogWriter`: into a folder of
its own inside the output folder, each file then renamed over the one before.  The same recording gives
the same files, however often it is exported.  The logger exports when it stops normally; ``mavguide log
export DIR`` does it by hand (after a crash, or for other formats).  Formats: ``docs/telemetry.md``.
"""
from __future__ import annotations

import os
import shutil
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import orjson

import mavguide.telemetry.network.keys as keys
from mavguide.mavlink.datagram import FrameDecoder
from mavguide.mavlink.framing import is_whole_frame
from mavguide.telemetry.live.view import TelemetryView, sequence_of
from mavguide.telemetry.record import ExportOptions
from mavguide.telemetry.record.files import BUFFER, FilePool, McapSink, tlog_record
from mavguide.telemetry.record.raw import JSONL_NAME, MCAP_NAME, RAW_NAME, LogFileError, ReadStats, read_records

__all__ = ["JSONL_NAME", "MCAP_NAME", "LogStats", "LogWriter", "VehicleClock", "csv_name", "export"]

WORK_NAME = ".export"
#: A vehicle clock that goes back by more than this, seconds, is a restarted vehicle.
CLOCK_RESET = 1.0


@dataclass
class LogStats:
    """What a recording holds: ``total`` samples; ``counts`` per key for the first ``max_keys`` keys,
    ``other_keys`` beyond them; ``errors`` per counted key (undecodable samples, kept raw in the JSONL);
    ``gaps`` per publisher (sequence numbers never received); ``refused`` (not in a CSV or tlog: the
    file limit); ``dropped`` (received, not recorded: a failed write); ``repaired`` (per file, the bytes
    of damaged records skipped); ``continued`` (bytes of the recording a previous logger left);
    ``mcap_samples`` (samples in the MCAP, None when none was exported)."""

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


def csv_name(key: str, vehicle: str | None, topic: str) -> str:
    """The CSV file of a JSON key."""
    return keys.safe_chunk((f"{vehicle}.{topic}" if vehicle else key).replace("/", ".")) + ".csv"


class VehicleClock:
    """The vehicle's own clock (``time_boot_ms``), anchored at the wall time of its first stamped
    message: the tlog's stamps and the MCAP's log times with ``--tlog-clock vehicle``.

    In lockstep the vehicle's clock runs faster than the wall; log tools then see the flight's real
    duration.  A message without a stamp gets its vehicle's last stamp (the wall time before any; a
    sample of no vehicle: the last stamp of any).  Stamps never go back (a setpoint echoes an older
    state's stamp).
    """

    def __init__(self) -> None:
        self._anchor: dict[str, tuple[float, float]] = {}  # vehicle -> (wall, vehicle s)
        self._last: dict[str, float] = {}
        self._latest: float | None = None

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
        stamp = max(anchor[0] + (vehicle_s - anchor[1]), self._last.get(vehicle, -1e300))
        self._last[vehicle] = self._latest = stamp
        return stamp


class LogWriter:
    """The exports' file side (no Zenoh): :meth:`write` once per recorded sample, every file of ``options``
    at once."""

    def __init__(self, out: Path, options: ExportOptions):
        formats = options.formats
        self.max_keys = options.max_keys
        self.stats = LogStats()
        self._last_seq: dict[str, int] = {}
        self._mav = FrameDecoder()
        self._clock = VehicleClock() if options.tlog_clock == "vehicle" else None
        self._csv, self._tlog = "csv" in formats, "tlog" in formats
        self._jsonl = open(out / JSONL_NAME, "wb", buffering=BUFFER) if "jsonl" in formats else None
        self.files = FilePool(out, options.max_open, options.max_files)
        self._mcap = McapSink(out / MCAP_NAME) if "mcap" in formats else None
        self._view = None if self._mcap is None else TelemetryView(self._mcap.emit)
        self._mcap_samples = 0

    def write(self, key: str, rx: float, ts: float | None, encoding: str, payload: bytes,
              source: str | None, zid: str | None = None, eid: int | None = None) -> None:
        """Write one sample (``zid``, ``eid``: its publisher, from its source info; None: none) to every file."""
        vehicle, topic = self._count(key)
        self._track_seq(source)
        decoded = keys.decode_sample(encoding, payload, self._mav)
        line: dict = {"key": key, "rx": rx, "ts": ts, "src": source, "zid": zid, "eid": eid}
        wall = rx if ts is None else ts
        stamp = wall if self._clock is None else self._clock.stamp(vehicle, wall, decoded.value
                                                                   if decoded.kind == "mavlink" else None)
        if decoded.error is not None and key in self.stats.counts:
            self.stats.errors[key] += 1
        if decoded.kind != "other":
            line["payload"] = None if decoded.text is None else orjson.Fragment(decoded.text)
            if decoded.text is None:
                line["error"] = decoded.error
        if decoded.kind == "json":
            if decoded.text is None:
                line["payload_hex"] = payload.hex()
            elif self._csv and type(decoded.value) is dict and (csv_file := self._file(csv_name(key, vehicle, topic))):
                csv_file.write(rx, ts, decoded.value, zid, eid)
        elif decoded.kind == "mavlink":
            line["frame"] = payload.hex()  # the bytes, from which a tlog can be rebuilt
            if self._clock is not None and vehicle and decoded.text is not None:
                line["tlog_t"] = stamp
            # The tlog keeps every whole frame, even one the dialect cannot decode; never a fragment, which
            # would make the rest of the file unreadable (a decoded frame is whole).
            if vehicle and self._tlog and (decoded.text is not None or is_whole_frame(payload)) \
                    and (tlog := self._file(f"{vehicle}.tlog")):
                tlog.write(tlog_record(stamp, payload))
        else:
            line["encoding"] = encoding
            try:
                line["payload"] = payload.decode()
            except UnicodeDecodeError:
                line["payload_hex"] = payload.hex()
        if self._jsonl is not None:
            self._jsonl.write(orjson.dumps(line, option=orjson.OPT_APPEND_NEWLINE))
        if self._view is not None and self._mcap is not None and (decoded.kind == "mavlink" or decoded.text):
            self._mcap.origin = (zid, eid)
            self._mcap_samples += 1
            log_s = rx if self._clock is None else stamp
            self._view.sample(key, int(log_s * 1e9), int(wall * 1e9), sequence_of(source), payload, decoded)

    def _count(self, key: str) -> tuple[str | None, str]:
        """Count a sample of ``key`` (past the first ``max_keys`` keys: together); its ``(vehicle, topic)``."""
        self.stats.total += 1
        if key in self.stats.counts or len(self.stats.counts) < self.max_keys:
            self.stats.counts[key] += 1
        else:
            self.stats.other_keys += 1
        return keys.split_key(key)

    def _file(self, name: str):
        file = self.files.get(name)
        self.stats.refused += file is None
        return file

    def _track_seq(self, source: str | None) -> None:
        found = keys.split_source(source)
        if found is None:
            return
        name, seq = found
        last = self._last_seq.get(name)
        if last is None and len(self._last_seq) >= self.max_keys:
            return
        if last is not None and seq > last + 1:  # one that goes back is a restarted publisher, not a gap
            self.stats.gaps[name] = self.stats.gaps.get(name, 0) + seq - last - 1
        self._last_seq[name] = seq

    def new_session(self) -> None:
        """The samples from here on are the ones counted (a continued recording's new part)."""
        self.stats = LogStats()
        self._last_seq.clear()
        self._mcap_samples = 0

    def close(self) -> LogStats:
        """Flush, sync and close every file; the statistics."""
        self.files.close()
        if self._jsonl is not None:
            self._jsonl.flush()
            os.fsync(self._jsonl.fileno())
            self._jsonl.close()
        if self._mcap is not None:
            self._mcap.close()
            self.stats.mcap_samples = self._mcap_samples
        return self.stats


def export(out: Path, options: ExportOptions, count_from: int = 0) -> LogStats:
    """Write the chosen exports of ``out``'s recording; what they hold.

    The statistics count the records from byte ``count_from`` of the recording on (a logger's own
    session of a continued recording); ``repaired`` counts the damaged bytes skipped in the whole file.
    The caller holds the folder's lock.

    Raises
    ------
    LogFileError
        No recording in ``out``, or it is not one.
    """
    path = out / RAW_NAME
    if not path.is_file():
        raise LogFileError(f"{out}: no {RAW_NAME} to export")
    work = out / WORK_NAME
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    try:
        writer = LogWriter(work, options)
        read = ReadStats()
        for offset, record in read_records(path, read):
            if count_from and offset >= count_from:  # the logger's own session starts here
                writer.new_session()
                count_from = 0
            writer.write(*record)
        stats = writer.close()
        if read.skipped_bytes:
            stats.repaired[RAW_NAME] = read.skipped_bytes
        for name in sorted(os.listdir(work)):
            os.replace(work / name, out / name)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return stats
