"""``mavguide log``: write Zenoh telemetry to files, losing nothing that arrives.

Files in ``--out DIR`` (appended to, after repairing a torn end, when they exist):

- ``telemetry.jsonl``: one line per sample: ``key``, ``rx`` (receive time, Unix
  s), ``ts`` (the publisher's Zenoh timestamp, Unix s, or null), ``src``
  (``<publisher>/<seq>`` when the publisher set it) and ``payload`` (decoded
  JSON, or the decoded MAVLink message with its ``mavpackettype``);
- ``<vehicle>.<topic>.csv``: one per JSON topic, flattened columns;
- ``<vehicle>.tlog``: the raw MAVLink frames (DESIGN.md section 4 format),
  stamped with the publisher's timestamp.

Lossless path: publishers use CongestionControl.BLOCK and reliable delivery; the
subscriber uses a FIFO channel (a full channel back-pressures the publishers, it
never drops).  The logger announces itself with the liveliness token
``mavguide/@alive/logger/<name>/<zid>`` only once its subscriber is declared, which is
what publishers wait for.  At exit it prints a JSON summary (counts per key) on
stdout.
"""
from __future__ import annotations

import fcntl
import json
import os
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from mavguide.telemetry import keys
from mavguide.telemetry.config import ConfigError, open_session, zenoh_error_text
from mavguide.telemetry.files import (CsvAppender, LogFileError, TextAppender, TlogAppender,
                                      is_whole_frame)

JSONL_NAME = "telemetry.jsonl"
LOCK_NAME = ".mavguide-log.lock"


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
    counts : Counter
        Samples per key.
    errors : Counter
        Samples per key that could not be decoded (kept in the jsonl, raw).
    gaps : dict
        Per publisher name, sequence numbers never received.
    repaired : dict
        Per file, the bytes of a torn end cut off before appending.
    """

    counts: Counter = field(default_factory=Counter)
    errors: Counter = field(default_factory=Counter)
    gaps: dict = field(default_factory=dict)
    repaired: dict = field(default_factory=dict)

    @property
    def total(self) -> int:
        return sum(self.counts.values())


class LogWriter:
    """The file side of the logger (no Zenoh): one call per sample.

    Parameters
    ----------
    out : Path
        Output directory, created if needed.  One logger at a time per
        directory (enforced with a lock file).

    Raises
    ------
    LogFileError
        Another logger holds the directory, or an existing file is not ours.
    """

    def __init__(self, out: Path):
        self.out = out
        out.mkdir(parents=True, exist_ok=True)
        self._lock = open(out / LOCK_NAME, "w")
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._lock.close()
            raise LogFileError(f"{out}: another mavguide log is writing there") from None
        self.stats = LogStats()
        self._files: dict[str, CsvAppender | TlogAppender] = {}
        self._last_seq: dict[str, int] = {}
        self._keys: dict[str, tuple[str | None, str]] = {}
        self._mavlink = MavlinkDecoder()
        self._jsonl = TextAppender(out / JSONL_NAME)
        self._note_repair(self._jsonl)
        self._repair_existing()

    def _repair_existing(self) -> None:
        # Repair every file now, not when its first sample arrives: a file a
        # killed logger tore is readable again even if its topic never returns.
        for path in sorted(self.out.glob("*.csv")) + sorted(self.out.glob("*.tlog")):
            self._appender(path.name)

    def _note_repair(self, appender) -> None:
        if appender.repaired:
            self.stats.repaired[appender.path.name] = appender.repaired

    def _appender(self, name: str):
        appender = self._files.get(name)
        if appender is None:
            cls = TlogAppender if name.endswith(".tlog") else CsvAppender
            appender = self._files[name] = cls(self.out / name)
            self._note_repair(appender)
        return appender

    def write(self, key: str, rx: float, ts: float | None, encoding: str, payload: bytes,
              source: str | None) -> None:
        """Write one sample to the jsonl and to its CSV or tlog."""
        self.stats.counts[key] += 1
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

    def _split(self, key: str) -> tuple[str | None, str]:
        parts = self._keys.get(key)
        if parts is None:
            parts = self._keys[key] = keys.split_key(key)
        return parts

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
            base = f"{vehicle}.{topic}" if vehicle else key
            self._appender(keys.safe_chunk(base.replace("/", ".")) + ".csv").write(rx, ts, decoded)
        return ',"payload":' + text

    def _write_mavlink(self, key: str, vehicle: str | None, stamp: float, payload: bytes) -> str:
        # The tlog keeps every whole frame, even one our dialect cannot decode;
        # never a fragment, which would make the rest of the file unreadable.
        if vehicle and is_whole_frame(payload):
            self._appender(f"{vehicle}.tlog").write(stamp, payload)
        try:
            decoded = self._mavlink.decode(payload)
        except ValueError as exc:
            return self._bad(key, payload, str(exc))
        return ',"payload":' + json.dumps(decoded, separators=(",", ":"), default=_jsonable)

    def _bad(self, key: str, payload: bytes, why: str) -> str:
        self.stats.errors[key] += 1
        return f',"payload":null,"error":{json.dumps(why)},"payload_hex":"{payload.hex()}"'

    def _track_seq(self, source: str | None) -> None:
        name, _, seq_text = (source or "").rpartition("/")
        if not name or not seq_text.isdigit():
            return
        seq = int(seq_text)
        last = self._last_seq.get(name)
        # A sequence number that goes back is a restarted publisher, not a gap.
        if last is not None and seq > last + 1:
            self.stats.gaps[name] = self.stats.gaps.get(name, 0) + seq - last - 1
        self._last_seq[name] = seq

    def flush(self) -> None:
        """Hand everything written so far to the operating system."""
        self._jsonl.flush()
        for appender in self._files.values():
            appender.flush()

    def close(self) -> None:
        """Flush, sync and close every file, then release the directory."""
        for appender in [self._jsonl, *self._files.values()]:
            appender.close()
        self._lock.close()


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
        FIFO channel capacity; beyond it publishers are back-pressured.
    """

    key: str = "mavguide/**"
    out: Path = Path("telemetry")
    name: str = field(default_factory=lambda: keys.safe_chunk(
        f"log-{socket.gethostname()}-{os.getpid()}"))
    flush_interval: float = 0.05
    capacity: int = 16384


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
            now = time.monotonic()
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


def run_logger(options: LoggerOptions, config: zenoh.Config, stop: threading.Event,
               on_ready: Callable[[], None] | None = None) -> LogStats:
    """Log until ``stop`` is set; return what was written.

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
    writer = LogWriter(options.out)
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
        # The token comes after the subscriber: seeing it means being subscribed.
        token = session.liveliness().declare_token(
            keys.alive_key("logger", options.name, str(session.zid())))
        if on_ready is not None:
            on_ready()
        while not stop.wait(0.2):
            pass
        token.undeclare()
        sub.undeclare()  # ends _drain once the channel is empty
        thread.join()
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
            "counts": dict(sorted(stats.counts.items())), "errors": dict(stats.errors),
            "gaps": stats.gaps, "repaired": stats.repaired}
