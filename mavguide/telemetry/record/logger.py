"""``mavguide log``: record Zenoh telemetry, losing nothing that arrives; export it on stop.

One process.  The receive loop appends each sample, undecoded, to the recording
``telemetry.raw`` (:mod:`~mavguide.telemetry.record.raw`) as it arrives; when the logger stops
normally it exports the JSONL, a CSV per JSON topic, a tlog per vehicle and
``telemetry.mcap`` from it (:mod:`~mavguide.telemetry.record.export`).  A killed logger loses at
most the records it held (at most ``flush_interval`` s of them, or ``MAX_HELD_BYTES``);
``mavguide log export`` then writes the exports, and a logger restarted into the folder
appends to the recording (and says so).

Lossless path: publishers use CongestionControl.BLOCK and reliable delivery; the
subscriber uses a bounded FIFO channel (a full channel back-pressures the
publishers, it never drops).  The logger announces itself with the liveliness token
``mavguide/@alive/logger/<name>/<zid>`` once subscribed, and answers the barrier
query publishers send before closing.  On stop it keeps the subscriber until the
link is quiet and writes everything left in the channel.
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
from typing import TYPE_CHECKING

import zenoh

import mavguide.telemetry.network.keys as keys
from mavguide.defaults import LOG_MAX_KEYS
from mavguide.telemetry.network.config import check_key_expr, open_session
from mavguide.telemetry.record import ExportOptions
from mavguide.telemetry.record.raw import (
    JSONL_NAME,
    LOCK_NAME,
    MAX_HELD_BYTES,
    MCAP_NAME,
    NONE,
    RAW_NAME,
    LogFileError,
    RawAppender,
    lock_folder,
)

if TYPE_CHECKING:  # the receive loop imports none of the exports' modules (decoders, MCAP writer)
    from mavguide.telemetry.record.export import LogStats

__all__ = ["LoggerOptions", "run_logger", "summary", "LOCK_NAME", "RAW_NAME"]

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
    drain_quiet : float
        On stop, the subscriber stays until no sample has arrived for this long,
        seconds (what is in flight still gets in) ...
    drain_timeout : float
        ... but no longer than this, seconds.
    export : ExportOptions
        What is exported when the logger stops.
    """

    key: str = "mavguide/**"
    out: Path = Path("telemetry")
    name: str = field(default_factory=lambda: keys.safe_chunk(
        f"log-{socket.gethostname()}-{os.getpid()}"))
    flush_interval: float = 0.05
    capacity: int = 4096
    drain_quiet: float = 0.3
    drain_timeout: float = 10.0
    export: ExportOptions = field(default_factory=ExportOptions)


@dataclass
class _Receiver:
    """The receive loop's state: the recording, the last arrival, the error that stopped it."""

    raw: RawAppender
    last_sample: float = field(default_factory=time.monotonic)
    failure: BaseException | None = None


class _Encoded(dict):
    """``str(value).encode()`` of every value looked up, the first ``LOG_MAX_KEYS`` kept."""

    def __missing__(self, value: object) -> bytes:
        encoded = str(value).encode()
        if len(self) < LOG_MAX_KEYS:
            self[value] = encoded
        return encoded


def _drain(handler: zenoh.Handler, rx: _Receiver, flush_interval: float, stop: threading.Event) -> None:
    """Append samples to the raw file until the channel is closed and empty; flush regularly.  On an
    error (disk full) record it and stop the logger.

    This loop is the logger's throughput: it touches each sample once and decodes nothing.
    """
    raw = rx.raw
    write, nan = raw.write, math.nan
    key_bytes, zid_bytes = _Encoded(), _Encoded()  # a ZenohId compares and hashes by value
    recv, try_recv = handler.recv, handler.try_recv
    try:
        while True:
            try:
                sample = recv()
            except zenoh.ZError:  # "channel is empty and closed": the subscriber is gone
                return
            count, last_flush = 0, time.monotonic()
            while sample is not None:
                info = sample.source_info
                gid = None if info is None else info.source_id
                zb, eid = (None, NONE) if gid is None else (zid_bytes[gid.zid], gid.eid)
                stamp, attachment = sample.timestamp, sample.attachment
                write(key_bytes[str(sample.key_expr)], time.time(),
                      nan if stamp is None else stamp.get_time_as_ntp64().as_secs_f64(), str(sample.encoding).encode(),
                      sample.payload.to_bytes(), None if attachment is None else attachment.to_bytes(), zb, eid)
                count += 1
                # The first sample after a quiet channel goes to disk at once: at a landing's rate the rest
                # of its step is still arriving and would hold it back until the channel is empty.
                if count == 1 or raw.held_bytes > MAX_HELD_BYTES:
                    raw.flush()
                if not count & 255:
                    rx.last_sample = now = time.monotonic()
                    if now - last_flush > flush_interval:
                        raw.flush()
                        last_flush = now
                try:
                    sample = try_recv()
                except zenoh.ZError:
                    sample = None
            rx.last_sample = time.monotonic()
            raw.flush()  # the channel is empty: what arrived goes to disk at once
    except BaseException as exc:  # disk full and the like: stop cleanly, report
        rx.failure = exc
        stop.set()


def _settle(rx: _Receiver, thread: threading.Thread, quiet: float, timeout: float) -> None:
    """Wait until no sample has arrived for ``quiet`` s, at most ``timeout`` s.

    Samples the publishers already sent are still on their way (network, Zenoh's queues);
    undeclaring the subscriber now would lose them unseen.
    """
    deadline = time.monotonic() + timeout
    while thread.is_alive():
        now = time.monotonic()
        idle = now - rx.last_sample
        if idle >= quiet or now >= deadline:
            return
        time.sleep(min(quiet - idle, deadline - now, 0.05))


def run_logger(options: LoggerOptions, config: zenoh.Config, stop: threading.Event,
               on_ready: Callable[[], None] | None = None) -> LogStats:
    """Record until ``stop`` is set, then drain and export; return what was recorded.

    ``on_ready`` is called once the logger is subscribed and announced.

    Raises
    ------
    ConfigError, LogFileError
        Unusable configuration or output directory.
    OSError
        A write failed while logging (disk full).
    """
    keys.check_chunk(options.name, "--name")
    check_key_expr(options.key)
    lock, raw = _open(options.out)
    try:
        if raw.continued:
            log.warning("continuing %s (%d bytes already there)", raw.path, raw.continued)
        rx = _Receiver(raw)
        try:
            dropped = _receive(options, config, stop, on_ready, rx)
        finally:
            raw.close()
        if rx.failure is not None:
            raise rx.failure
        from mavguide.telemetry.record.export import export

        stats = export(options.out, options.export, count_from=raw.continued)
    finally:
        os.close(lock)
    stats.continued = raw.continued
    stats.dropped += dropped + raw.too_large
    return stats


def _open(out: Path) -> tuple[int, RawAppender]:
    """The folder's lock and recording, open; LogFileError if the folder or a file of the logger's in it
    is unusable."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name in (RAW_NAME, LOCK_NAME, JSONL_NAME, MCAP_NAME):
            path = out / name
            # A FIFO would block its open (a SIGTERM cannot end the wait), a directory fail it; the
            # exports are checked now too, not after a recording that could then not be exported.
            if (path.exists() or path.is_symlink()) and not path.is_file():
                raise LogFileError(f"{path} is not a regular file; use another --out")
        lock = lock_folder(out)
        try:
            return lock, RawAppender(out / RAW_NAME)
        except BaseException:
            os.close(lock)
            raise
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        raise LogFileError(f"{out}: cannot open the log files ({where}{exc.strerror or exc})") from None


def _receive(options: LoggerOptions, config: zenoh.Config, stop: threading.Event,
             on_ready: Callable[[], None] | None, rx: _Receiver) -> int:
    """Subscribe, announce, receive until ``stop``, drain; the samples dropped (received, not written)."""
    dropped = 0
    session = open_session(config)
    try:
        sub = session.declare_subscriber(options.key, zenoh.handlers.FifoChannel(options.capacity))
        thread = threading.Thread(target=_drain, name="logger-receive", daemon=True,
                                  args=(sub.handler, rx, options.flush_interval, stop))
        thread.start()
        # Publishers query this before closing: the reply leaves once the samples
        # sent before the query are in the channel.
        barrier_key = f"{keys.BARRIER}/{options.name}/{session.zid()}"
        barrier = session.declare_queryable(barrier_key, lambda q: q.reply(barrier_key, b""))
        # The token comes after the subscriber: seeing it means being subscribed.
        token = session.liveliness().declare_token(keys.alive_key("logger", options.name, str(session.zid())))
        if on_ready is not None:
            on_ready()
        while not stop.wait(0.2):
            pass
        _settle(rx, thread, options.drain_quiet, options.drain_timeout)
        sub.undeclare()  # ends _drain once the channel is empty
        barrier.undeclare()
        token.undeclare()
        thread.join()
        if rx.failure is not None:
            try:
                while sub.handler.try_recv() is not None:
                    dropped += 1
            except zenoh.ZError:  # closed and empty
                pass
            log.error("%d samples received but not written", dropped)
    finally:
        session.close()
    return dropped


def summary(options: LoggerOptions, stats: LogStats) -> dict:
    """The exit summary printed on stdout: the logger, its folder and MCAP file, and the statistics."""
    return {"logger": options.name, "out": str(options.out),
            "mcap": None if stats.mcap_samples is None else str(options.out / MCAP_NAME),
            **vars(stats), "counts": dict(sorted(stats.counts.items()))}
