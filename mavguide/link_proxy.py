"""A faulty UDP link between a guidance node and the plant: delay, jitter, loss,
duplication, reordering, blackouts and garbage, per direction, from one seed.

Topology (the plant sends first; the node listens with pymavlink ``udpin``)::

    plant --(its offboard target)--> [vehicle side]  FaultyLink  [node side] --> node
    plant <--(learned source addr)-- [vehicle side]              [node side] <-- node

``down`` is vehicle -> node, ``up`` is node -> vehicle. Every datagram is forwarded
(or not) whole, and only between the two ends: up, only datagrams from the node's
address; down, only from the vehicle's. The vehicle's address is given, or learned
once, from the first datagram that is valid MAVLink (parsed with pymavlink, CRC
checked) of the vehicle's system id; before that, and from any other sender after,
datagrams are dropped and counted as ``foreign``, so a forger on another port can
neither redirect the relay nor reach through it. Each direction draws from its own random
stream, a fixed number of draws per datagram received, so the fate of the n-th
datagram of a direction depends only on the seed and n, not on timing or on the
other direction.

One thread serves both sockets and a heap of due times: it waits in ``select``
until a socket is readable, the next datagram is due, the next garbage datagram is
due, or ``stop()`` pokes it. Memory is bounded by ``max_queue`` datagrams in
flight; beyond it datagrams are dropped and counted as overflow.
"""
from __future__ import annotations

import heapq
import math
import platform
import selectors
import socket
import struct
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from statistics import NormalDist

import numpy as np

from mavguide.defaults import VEHICLE_SYSID
from mavguide.mavlink.datagram import DatagramParser

__all__ = ["Impairments", "DirectionCounters", "FaultyLink", "fate", "DRAWS_PER_DATAGRAM"]

Address = tuple[str, int]
MAX_DATAGRAM = 65535
RECEIVE_BUFFER = 1 << 20  # bytes per socket
DRAWS_PER_DATAGRAM = 6  # loss, duplicate, and per copy (2): jitter, reorder
JITTER_DISTRIBUTIONS = ("uniform", "normal")
DIRECTIONS = ("up", "down")
_HALF_NORMAL = NormalDist()


@dataclass(frozen=True)
class Impairments:
    """What one direction of the link does to the datagrams it carries.

    Times are wall-clock (the proxy knows nothing of the simulation's speed-up).

    loss, duplicate : probability a datagram is dropped / sent twice (each copy
        with its own jitter and reordering draw).
    delay_ms : fixed one-way delay, the minimum latency of every datagram.
    jitter_ms : extra random delay on top: uniform in [0, jitter_ms], or (normal)
        the absolute value of a normal deviate of standard deviation jitter_ms.
    reorder : probability a datagram copy is held ``reorder_ms`` longer, so
        later datagrams overtake it.
    blackouts : ((start_s, duration_s), ...) since the proxy started: every
        datagram arriving at the proxy inside a window is dropped.
    garbage_rate : random-byte datagrams per second injected towards the
        receiver (Poisson arrivals), of 1..garbage_max_bytes bytes.
    """

    loss: float = 0.0
    duplicate: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    jitter: str = "uniform"
    reorder: float = 0.0
    reorder_ms: float = 10.0
    blackouts: tuple[tuple[float, float], ...] = ()
    garbage_rate: float = 0.0
    garbage_max_bytes: int = 280

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            _check(name, getattr(self, name), 0.0, 1.0)
        for name in ("delay_ms", "jitter_ms", "reorder_ms"):
            _check(name, getattr(self, name), 0.0, 60_000.0)
        _check("garbage_rate", self.garbage_rate, 0.0, 10_000.0)
        if self.jitter not in JITTER_DISTRIBUTIONS:
            raise ValueError(f"jitter must be one of {', '.join(JITTER_DISTRIBUTIONS)}, got {self.jitter!r}")
        if not 1 <= self.garbage_max_bytes <= MAX_DATAGRAM:
            raise ValueError(f"garbage_max_bytes must be in [1, {MAX_DATAGRAM}]")
        windows = tuple((float(s), float(d)) for s, d in self.blackouts)
        for start, duration in windows:
            _check("blackout start", start, 0.0, 1e7)
            _check("blackout duration", duration, 0.0, 1e7)
        object.__setattr__(self, "blackouts", windows)

    def blacked_out(self, elapsed: float) -> bool:
        """Whether ``elapsed`` seconds since the start fall in a blackout window."""
        return any(start <= elapsed < start + duration for start, duration in self.blackouts)


def _check(name: str, value: float, low: float, high: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and low <= value <= high):
        raise ValueError(f"{name} must be a finite number in [{low:g}, {high:g}], got {value!r}")


def fate(imp: Impairments, u: np.ndarray) -> tuple[list[float], int]:
    """The delays (s) of the copies to send of one datagram, and how many of them
    are reordered, from ``DRAWS_PER_DATAGRAM`` uniform draws in [0, 1).

    No copies: lost. Two: duplicated. Pure, so tests can check it exactly.
    """
    if u[0] < imp.loss:
        return [], 0
    copies = 2 if u[1] < imp.duplicate else 1
    delays, reordered = [], 0
    for k in range(copies):
        jitter_u, reorder_u = u[2 + 2 * k], u[3 + 2 * k]
        if imp.jitter == "uniform":
            extra = jitter_u * imp.jitter_ms
        else:  # |N(0, sigma)| by inversion: the draw count stays fixed
            extra = _HALF_NORMAL.inv_cdf(0.5 + 0.5 * jitter_u) * imp.jitter_ms
        delay = imp.delay_ms + extra
        if reorder_u < imp.reorder:
            delay += imp.reorder_ms
            reordered += 1
        delays.append(delay / 1000.0)
    return delays, reordered


@dataclass
class DirectionCounters:
    """Datagrams seen by one direction. received = blacked_out + dropped + forwarded
    originals; delivered counts copies sent (duplicates included)."""

    received: int = 0
    blacked_out: int = 0
    dropped: int = 0  # random loss
    duplicated: int = 0  # extra copies scheduled
    reordered: int = 0  # copies held back by the reordering delay
    overflow: int = 0  # copies dropped because the queue was full
    no_route: int = 0  # up datagrams before the plant's address was learned
    foreign: int = 0  # from another sender than this direction's end; dropped, not in received
    delivered: int = 0
    send_errors: int = 0
    garbage: int = 0  # random datagrams injected
    # Self-checks of the instrument (ms): the longest a datagram waited in the kernel
    # before the proxy read it, and the latest a copy was sent after it was due.
    max_lag_ms: float = 0.0
    max_late_ms: float = 0.0


@dataclass
class _Direction:
    name: str
    imp: Impairments
    rng: np.random.Generator  # fates of the datagrams
    garbage_rng: np.random.Generator
    counters: DirectionCounters = field(default_factory=DirectionCounters)
    next_garbage: float = math.inf  # monotonic time
    last_arrival: float = -math.inf  # monotonic time


class FaultyLink:
    """The proxy. Use as a context manager, or ``start()`` / ``stop()``.

    Parameters
    ----------
    node : (ip, port)
        Where the node listens (its ``udpin`` address); only datagrams from it go up.
    up, down : Impairments
        node -> vehicle and vehicle -> node.
    seed : int
        Seeds every random choice (``numpy.random.default_rng``).
    vehicle_side, node_side : (host, port)
        Local addresses to bind (port 0: ephemeral). The plant's offboard link
        must send to the vehicle side.
    max_queue : int
        Datagrams in flight at most.
    vehicle : (ip, port), optional
        The vehicle's address (the plant's offboard local port); default: learned.
    vehicle_sysid : int
        The system id whose valid MAVLink teaches the vehicle's address.
    """

    def __init__(self, node: Address, up: Impairments = Impairments(), down: Impairments = Impairments(),
                 seed: int = 0, vehicle_side: Address = ("127.0.0.1", 0), node_side: Address = ("127.0.0.1", 0),
                 max_queue: int = 10_000, vehicle: Address | None = None, vehicle_sysid: int = VEHICLE_SYSID):
        if max_queue < 1:
            raise ValueError("max_queue must be >= 1")
        if not 1 <= vehicle_sysid <= 255:
            raise ValueError(f"vehicle_sysid must be in [1, 255], got {vehicle_sysid!r}")
        self.vehicle_sysid = vehicle_sysid
        self._parser = DatagramParser()
        self.node = node
        self.max_queue = max_queue
        streams = np.random.SeedSequence(seed).spawn(4)
        self._dirs = {
            "up": _Direction("up", up, np.random.default_rng(streams[0]), np.random.default_rng(streams[2])),
            "down": _Direction("down", down, np.random.default_rng(streams[1]), np.random.default_rng(streams[3])),
        }
        self._vehicle_sock = _bound_socket(vehicle_side)
        try:
            self._node_sock = _bound_socket(node_side)
        except OSError:
            self._vehicle_sock.close()
            raise
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._plant: Address | None = vehicle  # given, or learned from the plant's first valid frame
        self._heap: list[tuple[float, int, str, bytes]] = []  # (due, seq, direction, data)
        self._seq = 0
        self._lock = threading.Lock()  # counters: written by the thread, read by stats()
        self._stopping = False
        self._thread: threading.Thread | None = None
        self.started_at: float | None = None

    # ------------------------------------------------------------------ public
    @property
    def vehicle_side_address(self) -> Address:
        return self._vehicle_sock.getsockname()

    @property
    def node_side_address(self) -> Address:
        return self._node_sock.getsockname()

    @property
    def plant_address(self) -> Address | None:
        return self._plant

    def start(self) -> FaultyLink:
        if self._thread is not None:
            raise RuntimeError("FaultyLink already started")
        self.started_at = time.monotonic()
        for d in self._dirs.values():
            d.next_garbage = self._next_garbage_time(d, self.started_at)
        self._thread = threading.Thread(target=self._run, name="faulty-link", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread, drop what is still in flight, close the sockets."""
        if self._thread is not None and self._thread.is_alive():
            self._stopping = True
            self._wake_w.send(b"x")
            self._thread.join()
        for sock in (self._vehicle_sock, self._node_sock, self._wake_r, self._wake_w):
            sock.close()

    def __enter__(self) -> FaultyLink:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def stats(self) -> dict[str, DirectionCounters]:
        """A consistent snapshot of the counters of both directions."""
        with self._lock:
            return {name: DirectionCounters(**asdict(d.counters)) for name, d in self._dirs.items()}

    def in_flight(self) -> int:
        with self._lock:
            return len(self._heap)

    # ------------------------------------------------------------------ the thread
    def _run(self) -> None:
        with selectors.DefaultSelector() as sel:
            sel.register(self._vehicle_sock, selectors.EVENT_READ, "down")
            sel.register(self._node_sock, selectors.EVENT_READ, "up")
            sel.register(self._wake_r, selectors.EVENT_READ, None)
            while not self._stopping:
                now = time.monotonic()
                self._send_due(now)
                self._inject_garbage(now)
                for key, _ in sel.select(self._timeout(time.monotonic())):
                    if key.data is not None:
                        assert isinstance(key.fileobj, socket.socket)  # registered above: a data key is a socket
                        self._receive(key.fileobj, key.data)

    def _timeout(self, now: float) -> float | None:
        """Seconds until the next datagram or garbage is due; None: only a socket can wake us."""
        wake = min(d.next_garbage for d in self._dirs.values())
        if self._heap:
            wake = min(wake, self._heap[0][0])
        return None if math.isinf(wake) else max(0.0, wake - now)

    def _receive(self, sock: socket.socket, name: str) -> None:
        """Read what is pending on one socket (a bounded burst) and schedule it."""
        for _ in range(256):
            try:
                data, ancillary, _, addr = sock.recvmsg(MAX_DATAGRAM, _ANCILLARY)
            except BlockingIOError:
                return
            except OSError:  # ICMP port unreachable from an earlier send
                continue
            d = self._dirs[name]
            if not self._from_its_end(name, data, addr):
                with self._lock:
                    d.counters.foreign += 1
                continue
            lag = _kernel_lag(ancillary)
            # Arrivals in queue order: the clock conversion's noise must not reorder them.
            d.last_arrival = max(time.monotonic() - lag, d.last_arrival)
            self._schedule(d, data, d.last_arrival, lag)

    def _from_its_end(self, name: str, data: bytes, addr: Address) -> bool:
        """Whether a datagram comes from the end it may come from (learning the vehicle's address once)."""
        if name == "up":
            return addr == self.node
        if self._plant is None and self._teaches(data):
            self._plant = addr
        return addr == self._plant

    def _teaches(self, data: bytes) -> bool:
        """Whether a datagram is valid MAVLink, every frame of it from the vehicle's system."""
        parsed = self._parser.parse(data)
        return (parsed is not None and not parsed.unknown and bool(parsed.messages)
                and all(m.get_srcSystem() == self.vehicle_sysid for m in parsed.messages))

    def _schedule(self, d: _Direction, data: bytes, now: float, lag: float = 0.0) -> None:
        """Decide the fate of a datagram that arrived at ``now`` (monotonic) and
        waited ``lag`` s in the kernel before we read it."""
        u = d.rng.random(DRAWS_PER_DATAGRAM)  # drawn for every datagram: fates stay aligned to n
        assert self.started_at is not None  # set by start() before the thread runs
        with self._lock:
            c = d.counters
            c.received += 1
            c.max_lag_ms = max(c.max_lag_ms, lag * 1e3)
            if d.imp.blacked_out(now - self.started_at):
                c.blacked_out += 1
                return
            delays, reordered = fate(d.imp, u)
            if not delays:
                c.dropped += 1
                return
            c.duplicated += len(delays) - 1
            c.reordered += reordered
            for delay in delays:
                if len(self._heap) >= self.max_queue:
                    c.overflow += 1
                    continue
                self._seq += 1
                heapq.heappush(self._heap, (now + delay, self._seq, d.name, data))

    def _send_due(self, now: float) -> None:
        while self._heap and self._heap[0][0] <= now:
            with self._lock:
                due, _, name, data = heapq.heappop(self._heap)
                d = self._dirs[name]
                d.counters.max_late_ms = max(d.counters.max_late_ms, float(now - due) * 1e3)
            self._deliver(d, data, count="delivered")

    def _deliver(self, d: _Direction, data: bytes, count: str) -> None:
        dest: Address | None
        if d.name == "down":
            sock, dest = self._node_sock, self.node
        else:
            sock, dest = self._vehicle_sock, self._plant
        with self._lock:
            if dest is None:
                if count == "delivered":  # garbage has nowhere to go yet either; not counted
                    d.counters.no_route += 1
                return
            try:
                sock.sendto(data, dest)
            except OSError:  # e.g. the receiver is not listening (yet)
                d.counters.send_errors += 1
                return
            setattr(d.counters, count, getattr(d.counters, count) + 1)

    def _inject_garbage(self, now: float) -> None:
        for d in self._dirs.values():
            while d.next_garbage <= now:
                size = int(d.garbage_rng.integers(1, d.imp.garbage_max_bytes + 1))
                self._deliver(d, d.garbage_rng.bytes(size), count="garbage")
                d.next_garbage = self._next_garbage_time(d, d.next_garbage)

    @staticmethod
    def _next_garbage_time(d: _Direction, after: float) -> float:
        if d.imp.garbage_rate <= 0.0:
            return math.inf
        return after + float(d.garbage_rng.exponential(1.0 / d.imp.garbage_rate))


# Kernel receive timestamps, so that delays and blackouts count from the datagram's
# arrival, not from when this thread got to it. Python does not export the option:
# SO_TIMESTAMPNS is 35 (a 64-bit timespec) on 64-bit Linux x86 and ARM; elsewhere
# the arrival is when the datagram is read.
_SO_TIMESTAMPNS = 35 if sys.platform == "linux" and platform.machine() in ("x86_64", "aarch64") else None
_TIMESPEC = struct.Struct("@qq")
MAX_LAG = 1.0  # s
_ANCILLARY = socket.CMSG_SPACE(_TIMESPEC.size)


def _kernel_lag(ancillary) -> float:
    """Seconds between the kernel's arrival stamp and now (0 without a stamp)."""
    for level, kind, raw in ancillary:
        if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(raw) >= _TIMESPEC.size:
            sec, nsec = _TIMESPEC.unpack_from(raw)
            # Clamped: a step of the realtime clock must not pass for a long wait.
            return min(max(0.0, time.time() - (sec + nsec * 1e-9)), MAX_LAG)
    return 0.0


def _bound_socket(addr: Address) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        # Room for bursts while the thread is busy (the kernel caps it at rmem_max).
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        if _SO_TIMESTAMPNS is not None:
            sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        sock.bind(addr)
    except OSError:
        sock.close()
        raise
    sock.setblocking(False)
    return sock
