"""TelemetryPublisher: what the guidance node and the bridge publish through.

Publishing never blocks the caller: each call encodes its payload, stamps it
with a Zenoh timestamp and enqueues it; one background thread delivers the
queue in order with CongestionControl.BLOCK and reliable reliability, so a slow
logger slows the delivery thread (and grows the queue), never the caller.  The
queue is bounded (``max_queue`` messages): when it is full a message is
dropped and counted (its sequence number is then a gap the loggers report), or,
with ``when_full="block"``, the caller waits for room.

Example
-------
>>> with TelemetryPublisher("rocket1", default_config(), expect_loggers=1) as tm:
...     tm.publish_json("state", {"t": 0.0, "pos_enu": [0, 0, 9000]})
...     tm.mavlink("HEARTBEAT", msg.get_msgbuf())
"""
from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import queue
import socket
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import zenoh

import mavguide.telemetry.network.keys as keys
from mavguide.telemetry.network.config import open_session, rendezvous_of, rendezvous_problem

log = logging.getLogger(__name__)

_STOP = object()
WHEN_FULL = ("drop", "block")


@dataclass
class PublisherStats:
    """Counters of a :class:`TelemetryPublisher`.

    Attributes
    ----------
    enqueued : int
        Messages accepted by the publishing calls.
    delivered : int
        Messages handed to Zenoh by the delivery thread.
    failed : int
        Messages Zenoh refused (session closing); never retried.
    high_water_mark : int
        Largest number of messages waiting in the queue at once.
    dropped : int
        Messages dropped because the queue was full (``when_full="drop"``).
    """

    enqueued: int = 0
    delivered: int = 0
    failed: int = 0
    high_water_mark: int = 0
    dropped: int = 0

    @property
    def pending(self) -> int:
        """Messages enqueued but not yet delivered."""
        return self.enqueued - self.delivered - self.failed - self.dropped


class TelemetryPublisher:
    """Publish one vehicle's telemetry on Zenoh without blocking the caller.

    Parameters
    ----------
    vehicle : str
        Vehicle name, the second key chunk (``mavguide/<vehicle>/...``).
    config : zenoh.Config
        Session configuration (see :mod:`mavguide.telemetry.network.config`).
    expect_loggers : int
        On :meth:`open` (or entering the ``with`` block), wait until this many
        loggers are alive before returning, so the first messages are not lost
        to the startup race.  0: do not wait.
    wait_timeout : float
        How long :meth:`open` waits for those loggers, in seconds.
    name : str, optional
        This publisher's name in its liveliness token
        ``mavguide/@alive/<role>/<name>/<zid>``; default ``<vehicle>-<host>-<pid>``.
    role : str
        ``node`` (the guidance node) or ``bridge``.
    max_queue : int
        Most messages waiting for delivery (about 0.5 kB each).
    when_full : str
        ``drop`` (default: the caller never waits; dropped messages are
        counted and logged once) or ``block`` (the caller waits for room).

    Notes
    -----
    JSON payloads get two fields set by the publisher: ``schema`` (the topic's
    schema version) and ``seq`` (this publisher's message counter, over all
    keys).  Every sample, raw MAVLink included, carries the attachment
    ``<name>/<seq>`` so that loggers can count gaps.
    """

    def __init__(self, vehicle: str, config: zenoh.Config, expect_loggers: int = 0,
                 wait_timeout: float = 5.0, *, name: str | None = None, role: str = "node",
                 max_queue: int = 65536, when_full: str = "drop"):
        self.vehicle = keys.check_chunk(vehicle, "vehicle")
        # A process-unique default name: <vehicle>-<host>-<pid>.
        self.name = keys.check_chunk(name, "name") if name else keys.safe_chunk(
            f"{vehicle}-{socket.gethostname()}-{os.getpid()}")
        self.role = role
        keys.alive_key(role, self.name, "0")  # checks role and name now
        if when_full not in WHEN_FULL or int(max_queue) < 1:
            raise ValueError(f"when_full must be one of {', '.join(WHEN_FULL)} and max_queue >= 1, "
                             f"got {when_full!r} and {max_queue!r}")
        self.max_queue = int(max_queue)
        self.when_full = when_full
        self.expect_loggers = int(expect_loggers)
        self.wait_timeout = float(wait_timeout)
        self.loggers_ready: bool | None = None
        #: Why the expected loggers were not met, when it is known (a rendezvous nobody can reach).
        self.loggers_problem: str | None = None
        self._config = config
        self._session: zenoh.Session | None = None
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._deliver, name=f"telemetry-{self.name}", daemon=True)
        self._stats = PublisherStats()
        # Guards the counters and the loggers alive; notified when they change, the queue is empty, and to
        # callers waiting for room.
        self._changed = threading.Condition()
        self._waiting = 0  # callers waiting for room (when_full="block")
        self._loggers: set[str] = set()
        self._closed = False
        self._held: list[tuple] = []  # what the thread inside together() has published
        self._holder: int | None = None  # that thread's ident

    # -- life cycle ---------------------------------------------------------------

    def open(self) -> bool:
        """Open the session, announce this publisher and start delivering.

        Returns
        -------
        bool
            True when the expected loggers are alive (always True when none
            are expected); False after ``wait_timeout`` without them.

        Raises
        ------
        ConfigError
            The session cannot be opened.
        """
        if self._session is not None:
            raise RuntimeError("TelemetryPublisher is already open")
        self._session = open_session(self._config)
        try:
            # Declared before anything else, so no logger token is missed.
            self._logger_watch = self._session.liveliness().declare_subscriber(
                f"{keys.ALIVE}/logger/**", self._on_logger_token, history=True)
            self.alive_key = keys.alive_key(self.role, self.name, str(self._session.zid()))
            self._token = self._session.liveliness().declare_token(self.alive_key)
            self._thread.start()
        except BaseException:
            self._session.close()
            self._session = None
            raise
        self.loggers_ready = self.expect_loggers <= 0 or self.wait_for_loggers(self.expect_loggers, self.wait_timeout)
        if not self.loggers_ready:
            endpoint = rendezvous_of(self._config)
            self.loggers_problem = None if endpoint is None else rendezvous_problem(self._session, endpoint)
            log.warning("%s: %d of %d expected loggers after %.1f s; publishing anyway%s",
                        self.name, len(self.loggers()), self.expect_loggers, self.wait_timeout,
                        f" ({self.loggers_problem})" if self.loggers_problem else "")
        return self.loggers_ready

    def close(self, timeout: float = 5.0) -> None:
        """Deliver what is queued, wait until the loggers alive have received it, close the session.

        Both waits together last ``timeout`` seconds at most (closing the
        session drops what is still on its way).  Safe to call twice.
        Messages published after close are refused.
        """
        if self._closed:
            return
        self._closed = True
        if self._session is None:
            return
        deadline = time.monotonic() + timeout
        self._queue.put(_STOP)
        self._thread.join(timeout)
        if self._thread.is_alive():
            log.warning("%s: %d messages still queued at close", self.name, self._stats.pending)
        else:
            self.confirm_loggers(max(0.1, deadline - time.monotonic()))
        # Closing the session also undeclares the token and the callback
        # subscriber (a callback subscriber left open hangs the process at exit).
        self._session.close()

    def __enter__(self) -> TelemetryPublisher:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def zid(self) -> str:
        """This publisher's Zenoh session id, as loggers record it (``zid`` of every record)."""
        return str(self._require_open().zid())

    # -- publishing ---------------------------------------------------------------

    def publish_json(self, topic: str, fields: Mapping) -> None:
        """Publish ``fields`` as JSON on ``mavguide/<vehicle>/<topic>``.

        The payload is encoded now (later changes to ``fields`` do not show).

        Raises
        ------
        TypeError
            ``fields`` is not a mapping or holds a value with no JSON form.
        RuntimeError
            The publisher is not open or already closed.
        """
        if not isinstance(fields, Mapping):
            raise TypeError(f"{topic} payload must be a mapping, got {type(fields).__name__}")
        self._require_open()
        seq = self._next_seq()
        body = {**fields, "schema": keys.SCHEMA_VERSIONS.get(topic, 1), "seq": seq}
        try:
            payload = keys.encode_json(body)
        except TypeError:
            self._count_failed()  # keeps pending (and flush) right
            raise
        self._enqueue(keys.topic_key(self.vehicle, topic), payload, keys.JSON_ENCODING, seq)

    def mavlink(self, msg_name: str, packet: bytes) -> None:
        """Publish one raw MAVLink packet (the wire bytes) under ``mavlink/<msg_name>``.

        Raises
        ------
        ValueError
            ``msg_name`` is not a usable key chunk.
        TypeError
            ``packet`` is not bytes-like.
        """
        key = keys.topic_key(self.vehicle, f"mavlink/{keys.check_chunk(msg_name, 'MAVLink message name')}")
        if not isinstance(packet, (bytes, bytearray, memoryview)):
            raise TypeError(f"packet must be bytes, got {type(packet).__name__}")
        self._require_open()
        self._enqueue(key, bytes(packet), keys.MAVLINK_ENCODING, self._next_seq())

    # -- loggers handshake ----------------------------------------------------------

    def loggers(self) -> list[str]:
        """Names of the loggers alive now (one entry per logger session)."""
        with self._changed:
            return sorted(keys.alive_name(k) for k in self._loggers)

    def wait_for_loggers(self, n: int, timeout: float) -> bool:
        """Wait until at least ``n`` loggers are alive; False after ``timeout`` seconds.

        A logger declares its token only once its subscriber is declared, and
        both declarations reach this session over the same link in order, so a
        logger seen here receives everything published from now on.
        """
        self._require_open()
        with self._changed:
            return self._changed.wait_for(lambda: len(self._loggers) >= n, timeout)

    def confirm_loggers(self, timeout: float) -> bool:
        """Wait until every logger alive has received all that was delivered; False on timeout."""
        expected = len(self.loggers())
        if expected == 0:
            return True
        assert self._session is not None  # loggers are seen only through an open session
        replies = self._session.get(f"{keys.BARRIER}/**", target=zenoh.QueryTarget.ALL,
                                    consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout)
        confirmed = sum(1 for reply in replies if reply.ok is not None)
        if confirmed < expected:
            log.warning("%s: %d of %d loggers confirmed receipt within %.1f s", self.name, confirmed,
                        expected, timeout)
        return confirmed >= expected

    def _on_logger_token(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr)  # the full key: one per logger session
        with self._changed:
            if sample.kind == zenoh.SampleKind.PUT:
                self._loggers.add(name)
            else:
                self._loggers.discard(name)
            self._changed.notify_all()

    # -- counters -----------------------------------------------------------------

    @property
    def stats(self) -> PublisherStats:
        """A snapshot of the counters."""
        return dataclasses.replace(self._stats)

    @contextlib.contextmanager
    def together(self) -> Iterator[None]:
        """Hand what this thread publishes inside to the delivery thread at once, as the block ends.

        A loop that publishes several messages a turn (the node: a frame's packets, its setpoint and
        plan) wakes the delivery thread once a turn instead of once a message: each wake-up made the two
        threads trade the interpreter lock in the middle of the turn. Other threads publish as usual.
        """
        self._holder = threading.get_ident()
        try:
            yield
        finally:
            self._release()
            self._holder = None

    def flush(self, timeout: float = 5.0) -> bool:
        """Wait until every message enqueued so far is delivered; False on timeout."""
        if self._holder == threading.get_ident():
            self._release()
        target = self._stats.enqueued
        with self._changed:
            return self._changed.wait_for(lambda: self._stats.delivered + self._stats.failed
                                          + self._stats.dropped >= target, timeout)

    # -- internals ----------------------------------------------------------------

    def _next_seq(self) -> int:
        with self._changed:
            seq = self._stats.enqueued
            self._stats.enqueued += 1
        return seq

    def _count_failed(self) -> None:
        with self._changed:
            self._stats.failed += 1

    def _require_open(self) -> zenoh.Session:
        """The open session; RuntimeError if the publisher is not open, or closed."""
        if self._session is None or self._closed:
            raise RuntimeError("TelemetryPublisher is not open (use it as a context manager)")
        return self._session

    def _enqueue(self, key: str, payload: bytes, encoding: str, seq: int) -> None:
        holding = self._holder == threading.get_ident()
        if holding and self._stats.pending > self.max_queue:
            self._release()  # what is held counts as pending: the delivery thread must have it to make room
        # ``pending`` counts this message already: more than max_queue means no room.
        if self._stats.pending > self.max_queue and not self._wait_for_room():
            with self._changed:
                self._stats.dropped += 1
                if self._stats.dropped == 1:
                    log.warning("%s: %d messages queued: dropping (loggers count the gaps)", self.name, self.max_queue)
            return
        # Stamped here, not at delivery: the timestamp is the publish time.
        assert self._session is not None  # the callers checked it is open
        stamp = self._session.new_timestamp()
        item = (key, payload, encoding, stamp, f"{self.name}/{seq}".encode())
        if holding:
            self._held.append(item)
        else:
            self._queue.put([item])
        self._stats.high_water_mark = max(self._stats.high_water_mark, self._stats.pending)

    def _release(self) -> None:
        """Hand the messages held by :meth:`together` to the delivery thread."""
        held, self._held = self._held, []
        if held:
            self._queue.put(held)

    def _wait_for_room(self) -> bool:
        """With ``when_full="block"``, wait until the queue has room; False to drop."""
        if self.when_full != "block":
            return False
        with self._changed:
            self._waiting += 1
            try:
                while self._stats.pending > self.max_queue:
                    if not self._thread.is_alive():
                        return False
                    self._changed.wait(0.1)
            finally:
                self._waiting -= 1
        return True

    def _deliver(self) -> None:
        """Delivery thread: put every queued message, in order, until _STOP.

        Every sample carries the source info ``(publisher id, count)``: the publisher id names
        this session (its zid) and the key's publisher (its eid), which loggers record in every
        record (Zenoh sends it only when the publisher sets it).
        """
        publishers: dict[str, tuple[zenoh.Publisher, zenoh.EntityGlobalId, list[int]]] = {}
        session = self._session
        assert session is not None  # the thread starts once the session is open

        def declare(key: str, encoding: str) -> tuple[zenoh.Publisher, zenoh.EntityGlobalId, list[int]]:
            pub = session.declare_publisher(key, encoding=zenoh.Encoding(encoding),
                                            congestion_control=zenoh.CongestionControl.BLOCK,
                                            reliability=zenoh.Reliability.RELIABLE)
            return publishers.setdefault(key, (pub, pub.id, [0]))

        # The JSON topics now: a declaration takes milliseconds, which a flight's first state would wait.
        for topic in keys.SCHEMA_VERSIONS:
            try:
                declare(keys.topic_key(self.vehicle, topic), keys.JSON_ENCODING)
            except zenoh.ZError:
                pass  # declared again at the topic's first message, which reports the failure
        while True:
            items = self._queue.get()
            if items is _STOP:
                break
            for key, payload, encoding, stamp, attachment in items:
                try:
                    pub, gid, sn = publishers.get(key) or declare(key, encoding)
                    pub.put(payload, timestamp=stamp, attachment=attachment,
                            source_info=zenoh.SourceInfo(gid, sn[0]))
                    sn[0] += 1
                    self._stats.delivered += 1
                except zenoh.ZError as exc:
                    self._count_failed()
                    log.warning("%s: cannot deliver %s: %s", self.name, key, exc)
                if self._waiting:
                    with self._changed:
                        self._changed.notify_all()
            if self._queue.empty():
                with self._changed:
                    self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()
