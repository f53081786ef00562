"""``mavguide log``: write Zenoh telemetry to files, losing nothing that arrives.

The receive loop appends each sample, undecoded, to ``telemetry.raw``
(:mod:`~mavguide.telemetry.raw`); a child process (:mod:`~mavguide.telemetry.derive`)
writes :mod:`~mavguide.telemetry.writer`'s files from it: the JSONL, a CSV per JSON
topic, a tlog per vehicle and ``telemetry.mcap``.

Lossless path: publishers use CongestionControl.BLOCK and reliable delivery; the
subscriber uses a bounded FIFO channel (a full channel back-pressures the
publishers, it never drops).  The logger announces itself with the liveliness token
``mavguide/@alive/logger/<name>/<zid>`` once subscribed, and answers the barrier
query publishers send before closing.  On stop it keeps the subscriber until the
link is quiet, writes everything left in the channel, then waits for the deriver to
have it all.  The raw file leads the JSONL, which leads the CSV and tlog files on
disk, so a restarted logger rebuilds the tail of each from the one before.
"""
from __future__ import annotations

import logging
import math
import os
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

import mavguide.telemetry.keys as keys
from mavguide.defaults import LOG_MAX_FILES, LOG_MAX_KEYS, LOG_MAX_OPEN_FILES
from mavguide.telemetry.config import ConfigError, open_session, zenoh_error_text
from mavguide.telemetry.derive import MAX_LAG, Deriver
from mavguide.telemetry.files import LogFileError
from mavguide.telemetry.publisher import BARRIER
from mavguide.telemetry.raw import MAX_HELD_BYTES, NONE, RAW_NAME, RawAppender, count_lines
from mavguide.telemetry.writer import JSONL_NAME, LOCK_NAME, MCAP_NAME, LogStats, LogWriter

__all__ = ["LoggerOptions", "run_logger", "summary", "LogWriter", "LogStats", "JSONL_NAME", "LOCK_NAME",
           "MCAP_NAME", "RAW_NAME"]

log = logging.getLogger(__name__)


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
    mcap : bool
        Also write ``telemetry.mcap``.
    chunk_interval : float
        Longest time an MCAP chunk stays open, seconds (what a SIGKILL can cost the MCAP).
    tlog_clock : str
        ``wall`` or ``vehicle``: the tlog's time stamps (see :class:`LogWriter`).
    max_lag : int
        Most bytes of ``telemetry.raw`` the deriver may be behind the receive loop; beyond
        it the receive loop waits (the publishers are back-pressured).  The lag is on disk,
        not in memory: it bounds how late the derived files are and how long a stop takes.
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
    mcap: bool = True
    chunk_interval: float = 1.0
    tlog_clock: str = "wall"
    max_lag: int = MAX_LAG


class _Receiver:
    """The receive loop's state: the raw file, the deriver to wake, the last arrival."""

    def __init__(self, raw: RawAppender, deriver: Deriver, max_lag: int):
        self.raw = raw
        self.deriver = deriver
        self.max_lag = max_lag
        self.last_sample = time.monotonic()
        self.received = 0
        self.untold = False  # records on disk the deriver was not woken for

    def write_now(self) -> None:
        """The held records to the file; the deriver hears of them at the next :meth:`flush`."""
        self.untold |= self.raw.flush()

    def flush(self) -> None:
        """The held records to the file, and the deriver woken (held back while it lags too far)."""
        if self.raw.flush() or self.untold:
            self.untold = False
            self.deriver.wake()
            self.deriver.keep_up(self.raw.size, self.max_lag)


def _drain(handler: zenoh.Handler, rx: _Receiver, flush_interval: float) -> None:
    """Append samples to the raw file until the channel is closed and empty; flush regularly.

    This loop is the logger's throughput: it touches each sample once and decodes nothing.
    """
    raw = rx.raw
    write = raw.write
    nan = math.nan
    key_bytes: dict[str, bytes] = {}
    zid_bytes: dict[zenoh.ZenohId, bytes] = {}  # a ZenohId compares and hashes by value
    last_flush = time.monotonic()
    recv, try_recv = handler.recv, handler.try_recv
    while True:
        try:
            sample = recv()
        except zenoh.ZError:  # "channel is empty and closed": the subscriber is gone
            break
        count = 0
        while sample is not None:
            key = str(sample.key_expr)
            kb = key_bytes.get(key)
            if kb is None:
                kb = key.encode()
                if len(key_bytes) < LOG_MAX_KEYS:
                    key_bytes[key] = kb
            info = sample.source_info
            if info is None:
                zb, eid = None, NONE
            else:
                gid = info.source_id
                zid = gid.zid
                zb = zid_bytes.get(zid)
                if zb is None:
                    zb = str(zid).encode()
                    if len(zid_bytes) < LOG_MAX_KEYS:
                        zid_bytes[zid] = zb
                eid = gid.eid
            stamp = sample.timestamp
            attachment = sample.attachment
            write(kb, time.time(), nan if stamp is None else stamp.get_time_as_ntp64().as_secs_f64(),
                  str(sample.encoding).encode(), sample.payload.to_bytes(),
                  None if attachment is None else attachment.to_bytes(), zb, eid)
            count += 1
            if count == 1:
                # The first sample after a quiet channel goes to disk at once: at a landing's rate the
                # rest of its step is still arriving and would hold it back until the channel is empty.
                # One write: the deriver is woken at the batch's end.
                rx.write_now()
            elif raw.held_bytes > MAX_HELD_BYTES:
                rx.flush()
            if not count & 255:
                now = time.monotonic()
                rx.last_sample = now
                if now - last_flush > flush_interval:
                    rx.flush()
                    last_flush = now
            try:
                sample = try_recv()
            except zenoh.ZError:
                sample = None
        rx.received += count
        rx.last_sample = time.monotonic()
        # The channel is empty: what arrived is on its way to disk at once.
        rx.flush()
        last_flush = rx.last_sample


def _settle(writer: _Receiver, thread: threading.Thread, quiet: float, timeout: float) -> None:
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
    OSError
        A write failed while logging (disk full), in this process or in the deriver.
    """
    keys.check_chunk(options.name, "--name")
    try:
        zenoh.KeyExpr(options.key)
    except zenoh.ZError as exc:
        raise ConfigError(f"invalid key expression {options.key!r}: {zenoh_error_text(exc)}") from None
    raw = _open_raw(options.out)
    try:
        deriver = Deriver(options.out, {
            "max_open": options.max_open, "max_files": options.max_files, "max_keys": options.max_keys,
            "mcap": options.mcap, "chunk_interval": options.chunk_interval, "tlog_clock": options.tlog_clock,
            "flush_interval": options.flush_interval})
    except BaseException:
        raw.close()
        raise
    rx = _Receiver(raw, deriver, options.max_lag)
    try:
        failure, dropped = _receive(options, config, stop, on_ready, rx)
    finally:
        try:
            raw.close()
        finally:
            stats = deriver.close()
    if stats is None:
        # A failure while logging (the disk), not a usage error: exit 1.
        raise OSError(f"{options.out}: the deriving process failed; the JSONL, CSV and tlog files are "
                      f"completed from {RAW_NAME} at the next start")
    if raw.repaired:
        stats.repaired = {RAW_NAME: raw.repaired, **stats.repaired}
    stats.dropped += dropped
    if failure is not None:
        raise failure
    return stats


def _open_raw(out: Path) -> RawAppender:
    """The folder's raw file, open; LogFileError if the folder or a file of the logger's in it is unusable."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name in (RAW_NAME, JSONL_NAME, MCAP_NAME, LOCK_NAME):
            path = out / name
            # A FIFO would block its open (a SIGTERM cannot end the wait), a directory fail it.
            if (path.exists() or path.is_symlink()) and not path.is_file():
                raise LogFileError(f"{path} is not a regular file; use another --out")
        return RawAppender(out / RAW_NAME, count_lines(out / JSONL_NAME))
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        raise LogFileError(f"{out}: cannot open the log files ({where}{exc.strerror or exc})") from None


def _receive(options: LoggerOptions, config: zenoh.Config, stop: threading.Event,
             on_ready: Callable[[], None] | None, rx: _Receiver) -> tuple[BaseException | None, int]:
    """Subscribe, announce, receive until ``stop``, drain; ``(the receive loop's error, samples dropped)``."""
    failure: list[BaseException] = []
    dropped = 0
    session = open_session(config)
    try:
        sub = session.declare_subscriber(options.key, zenoh.handlers.FifoChannel(options.capacity))
        thread = threading.Thread(target=_guarded, name="logger-receive", daemon=True,
                                  args=(failure, stop, _drain, sub.handler, rx, options.flush_interval))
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
        _settle(rx, thread, options.drain_quiet, options.drain_timeout)
        sub.undeclare()  # ends _drain once the channel is empty
        barrier.undeclare()
        token.undeclare()
        thread.join()
        if failure:
            dropped = _discard(sub.handler)
            log.error("%d samples received but not written", dropped)
    finally:
        session.close()
    return (failure[0] if failure else None), dropped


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
            "mcap": str(options.out / MCAP_NAME) if options.mcap else None, "mcap_samples": stats.mcap_samples,
            "counts": dict(sorted(stats.counts.items())), "other_keys": stats.other_keys,
            "errors": dict(stats.errors), "gaps": stats.gaps, "refused": stats.refused,
            "dropped": stats.dropped, "repaired": stats.repaired, "recovered": stats.recovered}
