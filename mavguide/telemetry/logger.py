"""``mavguide log``: write Zenoh telemetry to files, losing nothing that arrives.

Files in ``--out DIR`` (formats in ``docs/telemetry.md``): ``telemetry.jsonl``
(one line per sample), ``<vehicle>.<topic>.csv`` per JSON topic, ``<vehicle>.tlog``
(raw MAVLink frames) and ``.mavguide-log.lock`` (the directory's lock, holding the
recovery checkpoint).  Existing files are appended to, after repairing a torn end.

Lossless path: publishers use CongestionControl.BLOCK and reliable delivery; the
subscriber uses a bounded FIFO channel (a full channel back-pressures the
publishers, it never drops).  The logger announces itself with the liveliness token
``mavguide/@alive/logger/<name>/<zid>`` once subscribed, and answers the barrier
query publishers send before closing.  On stop it keeps the subscriber until the
link is quiet, then writes everything left in the channel.  The JSONL leads the
CSV and tlog files on disk, so a restarted logger rebuilds their tail from it.
"""
from __future__ import annotations

import fcntl
import json
import logging
import os
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

import mavguide.telemetry.keys as keys
from mavguide.defaults import LOG_MAX_FILES, LOG_MAX_KEYS, LOG_MAX_OPEN_FILES
from mavguide.telemetry.config import ConfigError, open_session, zenoh_error_text
from mavguide.telemetry.files import AppenderPool, LogFileError, TextAppender, is_whole_frame
from mavguide.telemetry.publisher import BARRIER
from mavguide.telemetry.recovery import csv_name, missing_records

log = logging.getLogger(__name__)

JSONL_NAME = "telemetry.jsonl"
LOCK_NAME = ".mavguide-log.lock"
#: Records the CSV and tlog appenders may hold in memory before a flush is forced.
MAX_HELD_RECORDS = 16384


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


def _jsonable(value):
    """JSON form of what pymavlink's to_dict can hold besides JSON types."""
    if isinstance(value, (bytes, bytearray)):
        return value.hex()
    return repr(value)


def _seconds(stamp: zenoh.Timestamp | None) -> float | None:
    return None if stamp is None else stamp.get_time_as_ntp64().as_secs_f64()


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
        JSONL) and ``unrestorable`` (per tlog, frames the JSONL holds no bytes of).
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

    Raises
    ------
    LogFileError
        Another logger holds the directory, or an existing file is not ours.
    """

    def __init__(self, out: Path, max_open=LOG_MAX_OPEN_FILES, max_files=LOG_MAX_FILES, max_keys=LOG_MAX_KEYS):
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
        self._keys: dict[str, tuple[str | None, str]] = {}
        self._mavlink = MavlinkDecoder()
        self._held = 0
        self._unsaved = False
        try:
            self._jsonl = TextAppender(out / JSONL_NAME)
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

    def write(self, key: str, rx: float, ts: float | None, encoding: str, payload: bytes,
              source: str | None) -> None:
        """Write one sample to the jsonl and to its CSV or tlog."""
        self._count(key)
        if source:
            self._track_seq(source)
        vehicle, topic = self._split(key)
        # The line is assembled by hand: this runs for every sample, and a JSON
        # payload is copied as received instead of being encoded a second time.
        head = (f'{{"key":{json.dumps(key)},"rx":{rx!r},"ts":{"null" if ts is None else repr(ts)},'
                f'"src":{"null" if source is None else json.dumps(source)}')
        if encoding.startswith(keys.JSON_ENCODING):
            tail = self._write_json(key, vehicle, topic, rx, ts, payload)
        elif encoding.startswith(keys.MAVLINK_ENCODING):
            tail = self._write_mavlink(key, vehicle, ts if ts is not None else rx, payload)
        else:
            try:
                tail = f',"encoding":{json.dumps(encoding)},"payload":{json.dumps(payload.decode())}'
            except UnicodeDecodeError:
                tail = f',"encoding":{json.dumps(encoding)},"payload_hex":"{payload.hex()}"'
        self._jsonl.write(head + tail + "}\n")
        self._unsaved = True
        if self._held > MAX_HELD_RECORDS:
            self.flush()

    def _count(self, key: str) -> None:
        self.stats.total += 1
        counts = self.stats.counts
        if key in counts or len(counts) < self.max_keys:
            counts[key] += 1
        else:
            self.stats.other_keys += 1

    def _split(self, key: str) -> tuple[str | None, str]:
        parts = self._keys.get(key)
        if parts is None:
            parts = keys.split_key(key)
            if len(self._keys) < self.max_keys:
                self._keys[key] = parts
        return parts

    def _derived(self, name: str):
        appender = self._files.get(name)
        if appender is None:
            self.stats.refused += 1
        else:
            self._held += 1
        return appender

    def _write_json(self, key: str, vehicle: str | None, topic: str, rx: float,
                    ts: float | None, payload: bytes) -> str:
        try:
            text = payload.decode("utf-8")
            decoded = json.loads(text)
        except ValueError as exc:  # UnicodeDecodeError and JSONDecodeError alike
            return self._bad(key, payload, f"invalid JSON: {exc}")
        if "\n" in text or "\r" in text:  # pretty-printed: must become one line
            text = json.dumps(decoded)
        if isinstance(decoded, dict):
            appender = self._derived(csv_name(key, vehicle, topic))
            if appender is not None:
                appender.write(rx, ts, decoded)
        return ',"payload":' + text

    def _write_mavlink(self, key: str, vehicle: str | None, stamp: float, payload: bytes) -> str:
        # The tlog keeps every whole frame, even one our dialect cannot decode;
        # never a fragment, which would make the rest of the file unreadable.
        if vehicle and is_whole_frame(payload):
            appender = self._derived(f"{vehicle}.tlog")
            if appender is not None:
                appender.write(stamp, payload)
        frame = f',"frame":"{payload.hex()}"'  # the bytes, from which a tlog can be rebuilt
        try:
            decoded = self._mavlink.decode(payload)
        except ValueError as exc:
            self.stats.errors[key] += 1
            return f',"payload":null,"error":{json.dumps(str(exc))}{frame}'
        return ',"payload":' + json.dumps(decoded, separators=(",", ":"), default=_jsonable) + frame

    def _bad(self, key: str, payload: bytes, why: str) -> str:
        self.stats.errors[key] += 1
        return f',"payload":null,"error":{json.dumps(why)},"payload_hex":"{payload.hex()}"'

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

    def close(self) -> None:
        """Flush, sync and close every file, then release the directory."""
        try:
            self._files.close()
            self._jsonl.flush()
            self._save_checkpoint()
            self._jsonl.close()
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


@dataclass
class LoggerOptions:
    """Options of one logger process.

    Attributes
    ----------
    key : str
        Key expression subscribed to.
    out : Path
        Output directory.
    name : str
        Name in the liveliness token ``mavguide/@alive/logger/<name>/<zid>``.
    flush_interval : float
        Longest time written samples wait in the buffers, in seconds, while
        samples keep arriving (the buffers are flushed whenever the channel is
        empty anyway).
    capacity : int
        FIFO channel capacity, samples; beyond it publishers are back-pressured.
    max_open : int
        Most CSV and tlog files open at once.
    max_files : int
        Most distinct CSV and tlog files created; samples of further files are
        counted as ``refused`` (they are in the JSONL).
    max_keys : int
        Most keys counted one by one in the summary.
    drain_quiet : float
        On stop, the subscriber stays until no sample has arrived for this long,
        seconds (what is in flight still gets in) ...
    drain_timeout : float
        ... but no longer than this, seconds.
    """

    key: str = "mavguide/**"
    out: Path = Path("telemetry")
    name: str = field(default_factory=lambda: keys.safe_chunk(
        f"log-{socket.gethostname()}-{os.getpid()}"))
    flush_interval: float = 0.05
    capacity: int = 4096
    max_open: int = LOG_MAX_OPEN_FILES
    max_files: int = LOG_MAX_FILES
    max_keys: int = LOG_MAX_KEYS
    drain_quiet: float = 0.3
    drain_timeout: float = 10.0


def _drain(handler: zenoh.Handler, writer: LogWriter, flush_interval: float) -> None:
    """Write samples until the channel is closed and empty; flush regularly."""
    last_flush = time.monotonic()
    while True:
        try:
            sample = handler.recv()
        except zenoh.ZError:  # "channel is empty and closed": the subscriber is gone
            break
        while sample is not None:
            _write_sample(writer, sample)
            now = writer.last_sample = time.monotonic()
            if now - last_flush > flush_interval:
                writer.flush()
                last_flush = now
            try:
                sample = handler.try_recv()
            except zenoh.ZError:
                sample = None
        # The channel is empty: what arrived is on its way to disk at once.
        writer.flush()
        last_flush = time.monotonic()


def _write_sample(writer: LogWriter, sample: zenoh.Sample) -> None:
    attachment = sample.attachment
    source = None
    if attachment is not None:
        source = attachment.to_bytes().decode("utf-8", "replace")
    writer.write(str(sample.key_expr), time.time(), _seconds(sample.timestamp),
                 str(sample.encoding), sample.payload.to_bytes(), source)


def _settle(writer: LogWriter, thread: threading.Thread, quiet: float, timeout: float) -> None:
    """Wait until no sample has arrived for ``quiet`` s, at most ``timeout`` s.

    Samples the publishers already sent are still on their way (network,
    Zenoh's queues); undeclaring the subscriber now would lose them unseen.
    """
    deadline = time.monotonic() + timeout
    while thread.is_alive():
        now = time.monotonic()
        idle = now - writer.last_sample
        if idle >= quiet or now >= deadline:
            return
        time.sleep(min(quiet - idle, deadline - now, 0.05))


def _discard(handler: zenoh.Handler) -> int:
    """Empty a closed channel; return how many samples it held."""
    count = 0
    while True:
        try:
            if handler.try_recv() is None:
                return count
        except zenoh.ZError:
            return count
        count += 1


def run_logger(options: LoggerOptions, config: zenoh.Config, stop: threading.Event,
               on_ready: Callable[[], None] | None = None) -> LogStats:
    """Log until ``stop`` is set, then drain; return what was written.

    ``on_ready`` is called once the logger is subscribed and announced.

    Raises
    ------
    ConfigError, LogFileError
        Unusable configuration or output directory.
    """
    keys.check_chunk(options.name, "--name")
    try:
        zenoh.KeyExpr(options.key)
    except zenoh.ZError as exc:
        raise ConfigError(f"invalid key expression {options.key!r}: {zenoh_error_text(exc)}") from None
    writer = LogWriter(options.out, options.max_open, options.max_files, options.max_keys)
    failure: list[BaseException] = []
    try:
        session = open_session(config)
    except BaseException:
        writer.close()
        raise
    try:
        sub = session.declare_subscriber(options.key, zenoh.handlers.FifoChannel(options.capacity))
        thread = threading.Thread(target=_guarded, name="logger-writer", daemon=True,
                                  args=(failure, stop, _drain, sub.handler, writer,
                                        options.flush_interval))
        thread.start()
        # Publishers query this before closing: the reply leaves once the samples
        # sent before the query are in the channel.
        barrier_key = f"{BARRIER}/{options.name}/{session.zid()}"
        barrier = session.declare_queryable(barrier_key, lambda q: q.reply(barrier_key, b""))
        # The token comes after the subscriber: seeing it means being subscribed.
        token = session.liveliness().declare_token(
            keys.alive_key("logger", options.name, str(session.zid())))
        if on_ready is not None:
            on_ready()
        while not stop.wait(0.2):
            pass
        _settle(writer, thread, options.drain_quiet, options.drain_timeout)
        sub.undeclare()  # ends _drain once the channel is empty
        barrier.undeclare()
        token.undeclare()
        thread.join()
        if failure:
            writer.stats.dropped += _discard(sub.handler)
            log.error("%d samples received but not written", writer.stats.dropped)
    finally:
        session.close()
        writer.close()
    if failure:
        raise failure[0]
    return writer.stats


def _guarded(failure: list, stop: threading.Event, fn, *args) -> None:
    """Run ``fn`` in a thread; on an error record it and stop the logger."""
    try:
        fn(*args)
    except BaseException as exc:  # disk full and the like: stop cleanly, report
        failure.append(exc)
        stop.set()


def summary(options: LoggerOptions, stats: LogStats) -> dict:
    """The exit summary printed on stdout."""
    return {"logger": options.name, "out": str(options.out), "total": stats.total,
            "counts": dict(sorted(stats.counts.items())), "other_keys": stats.other_keys,
            "errors": dict(stats.errors), "gaps": stats.gaps, "refused": stats.refused,
            "dropped": stats.dropped, "repaired": stats.repaired, "recovered": stats.recovered}
