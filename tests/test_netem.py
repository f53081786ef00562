"""The faulty-link proxy over real UDP sockets: each impairment, exactly or within
binomial bounds, both directions, reproducibility, and its command line."""
from __future__ import annotations

import json
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from contextlib import contextmanager

import numpy as np
import pytest
from scipy.stats import binom, poisson
from support.plant import REPO_ROOT

from mavguide.launcher import child_env
from mavguide.link_proxy import DRAWS_PER_DATAGRAM, FaultyLink, Impairments, fate
from mavguide.mavlink.dialect import mavlink

RECORD = struct.Struct("!Id")  # index, send time (monotonic)
TAIL = 1e-6  # two-sided probability left outside a binomial / Poisson interval


class Ends:
    """The plant's socket and the node's socket on either side of a proxy."""

    def __init__(self):
        self.plant = _socket()
        self.node = _socket()

    def send_one(self, link: FaultyLink, direction: str, i: int) -> float:
        """Datagram number ``i`` in ``direction``; returns its send time."""
        sock, dest = ((self.plant, link.vehicle_side_address) if direction == "down"
                      else (self.node, link.node_side_address))
        t = time.monotonic()
        sock.sendto(RECORD.pack(i, t), dest)
        return t

    def send(self, link: FaultyLink, direction: str, n: int, gap: float = 0.0, burst: int = 20) -> list[float]:
        """``n`` numbered datagrams, ``burst`` at a time unless ``gap``; returns their send times."""
        times = []
        for i in range(n):
            times.append(self.send_one(link, direction, i))
            if gap:
                time.sleep(gap)
            elif (i + 1) % burst == 0:
                time.sleep(0.002)  # the proxy keeps up; nothing is lost in a kernel buffer
        return times

    @contextmanager
    def receiving(self, direction: str, quiet: float = 0.2):
        """Record (index, send time, receive time) of each datagram arriving in
        ``direction`` while the block runs and until ``quiet`` s of silence after it."""
        sock = self.node if direction == "down" else self.plant
        got, done = [], threading.Event()
        thread = threading.Thread(target=_receive, args=(sock, got, done, quiet))
        thread.start()
        try:
            yield got
        finally:
            done.set()
            thread.join()

    def exchange(self, link: FaultyLink, direction: str, n: int, **send) -> list[tuple[int, float, float]]:
        with self.receiving(direction) as got:
            self.send(link, direction, n, **send)
        return got

    def prime(self, link: FaultyLink) -> None:
        """One datagram down through a proxy that already knows the plant's address."""
        self.plant.sendto(b"hello", link.vehicle_side_address)
        self.node.settimeout(1.0)
        assert self.node.recv(100) == b"hello"

    def close(self) -> None:
        self.plant.close()
        self.node.close()


def _receive(sock: socket.socket, got: list, done: threading.Event, quiet: float) -> None:
    sock.settimeout(0.05)
    last, finishing = time.monotonic(), False
    while not (finishing and time.monotonic() - last > quiet):
        if done.is_set() and not finishing:  # the quiet time counts from the end of the block
            finishing, last = True, time.monotonic()
        try:
            data = sock.recv(65535)
        except TimeoutError:
            continue
        last = time.monotonic()
        if len(data) == RECORD.size:
            i, t = RECORD.unpack(data)
            got.append((i, t, last))


def _socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    s.bind(("127.0.0.1", 0))
    return s


@pytest.fixture
def ends():
    e = Ends()
    yield e
    e.close()


def proxy(ends: Ends, **kw) -> FaultyLink:
    """A proxy between ``ends`` that knows the plant's address (``vehicle=None``: it learns it)."""
    kw.setdefault("vehicle", ends.plant.getsockname())
    return FaultyLink(ends.node.getsockname(), **kw)


def heartbeat(sysid: int, armed: bool = True) -> bytes:
    """An autopilot HEARTBEAT of ``sysid``, packed by pymavlink (armed or disarmed)."""
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    base_mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return bytes(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ROCKET, mavlink.MAV_AUTOPILOT_PX4, base_mode,
                                                   6 << 16, mavlink.MAV_STATE_ACTIVE, 3).pack(mav))


def binomial_interval(n: int, p: float) -> tuple[float, float]:
    return binom.ppf(TAIL / 2, n, p), binom.isf(TAIL / 2, n, p)


# ---------------------------------------------------------------------- forwarding
def test_forwards_both_ways_in_order_from_the_proxy_addresses(ends):
    with proxy(ends, vehicle=None) as link:
        ends.plant.sendto(heartbeat(1), link.vehicle_side_address)  # teaches the plant's address
        ends.node.settimeout(1.0)
        assert ends.node.recv(1000) == heartbeat(1)
        down = ends.exchange(link, "down", 50)
        assert [r[0] for r in down] == list(range(50))
        up = ends.exchange(link, "up", 50)
        assert [r[0] for r in up] == list(range(50))
        stats = link.stats()
    assert link.plant_address == ends.plant.getsockname()
    assert stats["down"].received == stats["down"].delivered == 51
    assert stats["up"].received == stats["up"].delivered == 50
    assert stats["down"].foreign == stats["up"].foreign == 0


def test_forgers_on_either_side_neither_redirect_nor_reach_through_the_relay(ends):
    """Garbage, another system's frames and forged "disarmed" heartbeats of the vehicle's system, sent to
    the proxy from other sockets before and after the real vehicle: the relay keeps to the real vehicle."""
    forger = _socket()
    try:
        with proxy(ends, vehicle=None) as link, ends.receiving("down") as down, ends.receiving("up") as up:
            garbage = [b"\xfd" + bytes(20), b"junk", heartbeat(1)[:-1] + b"\x00", heartbeat(7, armed=False)]
            for data in garbage:  # before the vehicle: nobody learned
                forger.sendto(data, link.vehicle_side_address)
            ends.plant.sendto(heartbeat(7), link.vehicle_side_address)  # the real plant, another system first
            time.sleep(0.1)
            assert link.plant_address is None
            ends.plant.sendto(heartbeat(1), link.vehicle_side_address)
            time.sleep(0.1)
            for _ in range(20):  # after: forged disarmed heartbeats of the vehicle's own system
                forger.sendto(heartbeat(1, armed=False), link.vehicle_side_address)
                forger.sendto(RECORD.pack(999, 0.0), link.node_side_address)  # and setpoints up
            time.sleep(0.1)
            ends.send(link, "up", 10)
            ends.send(link, "down", 10)
        stats = link.stats()
        forger.settimeout(0.2)
        with pytest.raises(TimeoutError):
            forger.recv(1000)
    finally:
        forger.close()
    assert link.plant_address == ends.plant.getsockname()
    assert [r[0] for r in up] == list(range(10))  # every datagram up reached the real vehicle
    assert [r[0] for r in down] == list(range(10))  # and only the vehicle's reached the node
    assert stats["down"].foreign == len(garbage) + 1 + 20 and stats["up"].foreign == 20
    assert stats["down"].received == 1 + 10 and stats["up"].received == 10


def test_a_fixed_delay_keeps_the_order_of_bursts(ends):
    with proxy(ends, down=Impairments(delay_ms=10.0)) as link:
        got = ends.exchange(link, "down", 300, burst=50)
    assert [r[0] for r in got] == list(range(300))


def test_replies_reach_the_plant_from_the_vehicle_side_and_the_node_hears_the_node_side(ends):
    with proxy(ends) as link:
        ends.plant.sendto(b"ping", link.vehicle_side_address)
        ends.node.settimeout(1.0)
        data, heard_from = ends.node.recvfrom(100)
        assert data == b"ping" and heard_from == link.node_side_address
        ends.node.sendto(b"pong", heard_from)  # what pymavlink udpin does
        ends.plant.settimeout(1.0)
        data, heard_from = ends.plant.recvfrom(100)
        assert data == b"pong" and heard_from == link.vehicle_side_address


def test_a_given_vehicle_address_is_kept_even_from_a_forger_who_speaks_first(ends):
    forger = _socket()
    try:
        with proxy(ends) as link, ends.receiving("down") as down:
            for _ in range(5):
                forger.sendto(heartbeat(1, armed=False), link.vehicle_side_address)
            time.sleep(0.05)
            ends.send(link, "down", 5)
        stats = link.stats()["down"]
    finally:
        forger.close()
    assert link.plant_address == ends.plant.getsockname()
    assert [r[0] for r in down] == list(range(5)) and stats.foreign == 5 and stats.received == 5


def test_up_before_the_plant_is_known_is_counted_not_sent(ends):
    with proxy(ends, vehicle=None) as link:
        ends.send(link, "up", 5)
        time.sleep(0.1)
        stats = link.stats()["up"]
    assert stats.received == stats.no_route == 5 and stats.delivered == 0


# ---------------------------------------------------------------------- impairments
def test_loss_rate_within_binomial_bounds_and_counted(ends):
    n, p = 800, 0.25
    with proxy(ends, down=Impairments(loss=p), seed=3) as link:
        got = {r[0] for r in ends.exchange(link, "down", n)}
        stats = link.stats()["down"]
    lost = n - len(got)
    low, high = binomial_interval(n, p)
    assert stats.received == n
    assert low <= lost <= high, (lost, low, high)
    assert stats.dropped == lost and stats.delivered == len(got)


def test_duplication_sends_exactly_the_counted_extra_copies(ends):
    n, p = 600, 0.3
    with proxy(ends, down=Impairments(duplicate=p), seed=4) as link:
        indices = [r[0] for r in ends.exchange(link, "down", n)]
        stats = link.stats()["down"]
    counts = np.bincount(indices, minlength=n)
    assert set(counts) <= {1, 2}  # every datagram once or twice, none lost
    doubled = int((counts == 2).sum())
    low, high = binomial_interval(n, p)
    assert low <= doubled <= high
    assert stats.duplicated == doubled and stats.delivered == n + doubled


def test_delay_is_never_shorter_than_configured_and_jitter_spreads_it(ends):
    delay, jitter = 30.0, 20.0
    with proxy(ends, down=Impairments(delay_ms=delay), up=Impairments(delay_ms=delay, jitter_ms=jitter)) as link:
        ends.prime(link)
        down = np.array([(r - s) * 1e3 for _, s, r in ends.exchange(link, "down", 40, gap=0.005)])
        up = np.array([(r - s) * 1e3 for _, s, r in ends.exchange(link, "up", 200, gap=0.002)])
    assert len(down) == 40 and len(up) == 200
    assert down.min() >= delay and up.min() >= delay
    assert np.median(down) < delay + 10.0  # no hidden extra delay on a quiet link
    # Uniform jitter in [0, 20] ms: a fixed delay alone could not spread it this much.
    assert np.percentile(up, 90) - np.percentile(up, 10) > 0.5 * jitter
    assert np.median(up) - np.median(down) > 0.3 * jitter


def test_normal_jitter_is_non_negative_and_of_the_configured_scale():
    imp = Impairments(delay_ms=5.0, jitter_ms=10.0, jitter="normal")
    rng = np.random.default_rng(0)
    extra = np.array([fate(imp, rng.random(DRAWS_PER_DATAGRAM))[0][0] * 1e3 - 5.0 for _ in range(20_000)])
    assert extra.min() >= 0.0
    # |N(0, s)| has mean s * sqrt(2 / pi) and standard error s * 0.6 / sqrt(n).
    assert abs(extra.mean() - 10.0 * np.sqrt(2 / np.pi)) < 5 * 10.0 * 0.6 / np.sqrt(extra.size)


def test_reordering_makes_later_datagrams_overtake_the_held_ones(ends):
    n, hold = 150, 40.0
    with proxy(ends, down=Impairments(reorder=0.2, reorder_ms=hold), seed=5) as link:
        got = ends.exchange(link, "down", n, gap=0.002)
        stats = link.stats()["down"]
    order = [r[0] for r in got]
    assert sorted(order) == list(range(n))  # nothing lost
    assert order != sorted(order)
    late = {i for i, s, r in got if (r - s) * 1e3 >= hold}
    assert len(late) == stats.reordered > 0
    position = {i: k for k, i in enumerate(order)}
    for i in late:
        on_time = [j for j in range(i + 1, min(i + 10, n)) if j not in late]
        # Held 40 ms with 2 ms gaps: the next datagram on time overtakes it.
        assert not on_time or position[on_time[0]] < position[i], (i, on_time)


def test_blackout_drops_everything_inside_the_window_and_nothing_outside(ends):
    # margin: between the send time taken here and the kernel's arrival stamp the proxy uses
    start, duration, margin = 0.3, 0.4, 0.01
    with proxy(ends, down=Impairments(blackouts=((start, duration),))) as link:
        ends.prime(link)  # at t ~ 0, before the window
        times = []
        with ends.receiving("down") as down, ends.receiving("up") as up:
            for i in range(100):  # 1 s, up alongside (it has no blackout)
                times.append(ends.send_one(link, "down", i))
                if i % 3 == 0:
                    ends.send_one(link, "up", i // 3)
                time.sleep(0.01)
        stats = link.stats()
    got = {r[0] for r in down}
    since = np.array(times) - link.started_at
    inside = {i for i, t in enumerate(since) if start + margin <= t < start + duration - margin}
    outside = {i for i, t in enumerate(since) if t < start - margin or t >= start + duration + margin}
    assert inside and outside
    assert not inside & got
    assert outside <= got
    assert stats["down"].blacked_out == 100 - len(got)
    assert len(up) == 34 and stats["up"].blacked_out == 0


def test_directions_are_independent(ends):
    with proxy(ends, up=Impairments(loss=1.0), down=Impairments(duplicate=1.0)) as link:
        down = ends.exchange(link, "down", 20)
        up = ends.exchange(link, "up", 20)
        stats = link.stats()
    assert len(down) == 40 and not up
    assert stats["up"].dropped == 20 and stats["up"].duplicated == 0
    assert stats["down"].dropped == 0 and stats["down"].duplicated == 20


def _fates(ends: Ends, seed: int, n: int = 300) -> tuple[set, set]:
    """(lost, duplicated) indices of ``n`` datagrams through a lossy, duplicating proxy."""
    with proxy(ends, down=Impairments(loss=0.3, duplicate=0.2), seed=seed) as link:
        counts = np.bincount([r[0] for r in ends.exchange(link, "down", n)], minlength=n)
    return set(np.flatnonzero(counts == 0)), set(np.flatnonzero(counts == 2))


def test_seeded_runs_drop_and_duplicate_the_same_datagrams(ends):
    first, again, other = _fates(ends, 11), _fates(ends, 11), _fates(ends, 12)
    assert first == again
    assert first[0] != other[0] and first[1] != other[1]


def test_the_other_direction_does_not_shift_the_fates():
    a = FaultyLink(("127.0.0.1", 9), up=Impairments(loss=0.5), down=Impairments(loss=0.5), seed=7)
    b = FaultyLink(("127.0.0.1", 9), up=Impairments(loss=0.5), down=Impairments(loss=0.5), seed=7)
    try:
        for _ in range(50):  # traffic up on one proxy only
            a._dirs["up"].rng.random(DRAWS_PER_DATAGRAM)
        draws_a = [a._dirs["down"].rng.random(DRAWS_PER_DATAGRAM)[0] for _ in range(20)]
        draws_b = [b._dirs["down"].rng.random(DRAWS_PER_DATAGRAM)[0] for _ in range(20)]
    finally:
        a.stop()
        b.stop()
    assert draws_a == draws_b


def test_garbage_is_random_bytes_at_the_configured_rate(ends):
    rate, duration = 200.0, 0.5
    with proxy(ends, down=Impairments(garbage_rate=rate, garbage_max_bytes=64), seed=2) as link:
        time.sleep(duration)
    stats, elapsed = link.stats()["down"], time.monotonic() - link.started_at
    ends.node.settimeout(0.05)
    sizes = []
    try:
        while True:
            sizes.append(len(ends.node.recv(65535)))
    except TimeoutError:
        pass
    assert len(sizes) == stats.garbage
    assert poisson.ppf(TAIL / 2, rate * duration) <= stats.garbage <= poisson.isf(TAIL / 2, rate * elapsed)
    assert min(sizes) >= 1 and max(sizes) <= 64 and len(set(sizes)) > 10


def test_a_full_queue_drops_and_counts_overflow(ends):
    with proxy(ends, down=Impairments(delay_ms=300.0), max_queue=5) as link, ends.receiving("down") as got:
        ends.send(link, "down", 20)
        time.sleep(0.1)
        assert link.in_flight() == 5
        time.sleep(0.3)  # the five are delivered
    stats = link.stats()["down"]
    assert len(got) == 5 and stats.overflow == 15 and stats.delivered == 5


def test_idle_proxy_does_not_spin_and_stops_at_once(ends):
    link = proxy(ends, down=Impairments(delay_ms=50.0)).start()
    cpu = time.process_time()
    time.sleep(0.5)
    idle_cpu = time.process_time() - cpu
    ends.send(link, "down", 3)  # in flight when stopping
    t = time.monotonic()
    link.stop()
    assert time.monotonic() - t < 0.5
    assert idle_cpu < 0.05
    assert not link._thread.is_alive()


def test_fate_is_exact_for_given_draws():
    imp = Impairments(loss=0.1, duplicate=0.2, delay_ms=10.0, jitter_ms=4.0, reorder=0.5, reorder_ms=30.0)
    assert fate(imp, np.array([0.05, 0, 0, 0, 0, 0])) == ([], 0)
    delays, reordered = fate(imp, np.array([0.5, 0.1, 0.25, 0.9, 0.5, 0.1]))
    assert reordered == 1 and delays == pytest.approx([0.011, 0.042])
    assert fate(imp, np.array([0.5, 0.9, 1.0 - 1e-12, 0.6, 0, 0]))[0] == pytest.approx([0.014])


@pytest.mark.parametrize("kw", [dict(loss=1.5), dict(loss=float("nan")), dict(delay_ms=-1.0),
                                dict(jitter="pareto"), dict(blackouts=((1.0, -2.0),)),
                                dict(garbage_rate=float("inf")), dict(garbage_max_bytes=0)])
def test_bad_impairments_are_refused(kw):
    with pytest.raises(ValueError):
        Impairments(**kw)


# ---------------------------------------------------------------------- command line
def run_cli(*args: str, timeout: float = 20.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mavguide.cli.link_proxy", *args], capture_output=True,
                          text=True, timeout=timeout, env=child_env(), cwd=REPO_ROOT)


@pytest.mark.parametrize("args, text", [
    (["--node", "127.0.0.1:9", "--loss-up", "2"], "argument --loss-up: must be in [0, 1]"),
    (["--node", "127.0.0.1:9", "--delay-ms", "nan"], "argument --delay-ms: not a finite number"),
    (["--node", "127.0.0.1:9", "--blackout", "3"], "argument --blackout: expected START:DURATION"),
    (["--node", "127.0.0.1:9", "--blackout", "3:-1"], "must be >= 0"),
    (["--node", "localhost"], "argument --node: expected HOST:PORT"),
    (["--node", "127.0.0.1:9", "--seed", "-4"], "argument --seed: must be >= 0"),
    (["--node", "127.0.0.1:9", "--max-queue", "0"], "argument --max-queue: must be >= 1"),
    ([], "the following arguments are required: --node"),
])
def test_cli_bad_input_is_one_line_and_exit_2(args, text):
    out = run_cli(*args)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mavguide link-proxy: error: ") and text in lines[0]


def test_cli_bind_conflict_is_a_clean_error():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        out = run_cli("--node", "127.0.0.1:9", "--vehicle-side", f"127.0.0.1:{port}")
    assert out.returncode == 2 and out.stderr.startswith("mavguide link-proxy: error: cannot bind")


def test_cli_forwards_with_the_flags_per_direction_and_reports_counters_on_sigint(ends):
    port = ends.plant.getsockname()[1]  # a known free port: hand it to the proxy
    ends.plant.close()
    proc = subprocess.Popen([sys.executable, "-m", "mavguide.cli.link_proxy", "--vehicle-side", f"127.0.0.1:{port}",
                             "--node", "{}:{}".format(*ends.node.getsockname()), "--loss", "1", "--loss-down", "0",
                             "--dup-down", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env(), cwd=REPO_ROOT)
    try:
        ends.plant = _socket()
        ends.node.settimeout(0.2)
        got, deadline = [], time.monotonic() + 10.0
        while len(got) < 2 and time.monotonic() < deadline:  # the proxy needs a moment to bind
            ends.plant.sendto(heartbeat(1), ("127.0.0.1", port))
            try:
                got.append(ends.node.recvfrom(100))
                got.append(ends.node.recvfrom(100))
            except TimeoutError:
                pass
        assert [g[0] for g in got[:2]] == [heartbeat(1)] * 2  # duplicated down
        ends.node.sendto(b"y", got[0][1])  # lost up
        time.sleep(0.1)
        proc.send_signal(signal.SIGINT)  # runs until a signal: then the counters
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    counters = json.loads(out.strip().splitlines()[-1])
    assert counters["up"]["received"] == counters["up"]["dropped"] == 1
    assert counters["down"]["duplicated"] == counters["down"]["received"] >= 1
