"""Benchmark: telemetry from TelemetryPublisher to a ``mavguide log`` process on loopback.

Message mix of a landing, per 20 ms guidance step: state, setpoint and three raw
MAVLink frames (LOCAL_POSITION_NED, ATTITUDE, HEARTBEAT); a plan every fifth
step (10 Hz).

- raw Zenoh: the mix, encoded beforehand, put as fast as one Python loop can
  (raw Zenoh publishers, BLOCK, reliable) to a subscriber process that only
  counts (the same FIFO channel as the logger's): the rate Zenoh itself carries;
  before the burst, the mix at the landing's rate: the publish -> receive latency
  of raw Zenoh in this run (``raw p50``/``raw p99``), the floor beside the logger's;
- throughput: the same burst to a ``mavguide log`` process; rate from the first
  publish to the last sample the logger wrote to its recording (``telemetry.raw``),
  the ratio to the raw rate, and the loss (published but missing from the recording or
  the exports);
- latency: the mix at the landing's rate (50 steps/s); for each message, from
  its publish timestamp to the moment its record is in the logger's raw file (read
  back by a tail thread woken by inotify at each write, or polling every 0.2 ms with ``--tail poll``),
  and to the logger's receive time;
- sustained: with ``--messages 1000000`` (10 s at full rate) the burst is a long run: the
  rate, its ratio to the raw rate of the same run, and the peak memory show whether the
  logger keeps up for long (the burst repeats a cycle of 20000 messages encoded beforehand);
- memory: the peak RSS (VmHWM) of the logger process once the burst is in the recording
  (``log MB``) and over its whole life, exports included (``exp MB``), and of this process (the
  publisher's queue lives here), the publisher's backlog (hwm: most messages queued at
  once) and the messages dropped (publisher queue full, or received but not written);
- stop: from the SIGINT sent once the burst is recorded to the logger's exit (``stop s``): the
  exports of the JSONL, CSV, tlog and MCAP, which a user waits for after a burst.

- codecs: the JSON decoders and encoders the logger could use (json, orjson,
  msgspec), per payload of the mix, to show the choice (``--codecs``);
- the exports' file side alone, in this process (``--writer``): its Python cost per sample.

- export: with ``--export N``, a recording of N messages of the mix written beforehand and exported by
  ``mavguide log export`` in a process of its own (wall and CPU time, peak RSS).

Usage: ``python tools/bench_telemetry.py [--runs 5] [--messages 100000] [--seconds 10]
[--max-queue 65536] [--when-full block|drop] [--logger-queue 4096] [--no-mcap] [--tail inotify|poll]
[--paced-source telemetry|raw] [--codecs] [--writer] [--export N]``
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import select
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402

from mavguide.launcher import free_port as harness_free_port  # noqa: E402
from mavguide.telemetry.network import keys  # noqa: E402
from mavguide.telemetry.network.config import isolated_config, isolated_config_dict  # noqa: E402
from mavguide.telemetry.publish.publisher import TelemetryPublisher  # noqa: E402
from mavguide.telemetry.record.raw import MAGIC, RAW_NAME, RECORD, parse_record, read_records  # noqa: E402

MAV = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
READ_BLOCK = 16 << 20  # bytes of the raw file read at once (the file of a long run is larger than memory should be)
CYCLE = 20_000  # distinct messages encoded beforehand; a longer burst repeats them (bounded memory here)


@dataclass
class RunResult:
    """One run's figures."""

    raw_rate: float
    rate: float
    lost: int
    enqueue_us: float
    high_water: int
    p50_file_ms: float
    p99_file_ms: float
    p50_rx_ms: float
    p99_rx_ms: float
    latency_samples: int
    p50_raw_ms: float
    p99_raw_ms: float
    log_mb: float
    export_mb: float
    pub_mb: float
    dropped: int
    burst_s: float
    stop_s: float  # SIGINT -> the logger's exit: the exports written


def free_port() -> int:  # a TCP port, for Zenoh endpoints
    return harness_free_port(socket.SOCK_STREAM)


def step_frames(i: int) -> list[tuple[str, bytes]]:
    """The raw MAVLink frames of step ``i``, packed beforehand: the node forwards frames as they came off
    the link, so packing them is not the publisher's work (it would hold the GIL while a message waits)."""
    t = i * 0.02
    ms = int(t * 1000)
    return [("LOCAL_POSITION_NED", mavlink2.MAVLink_local_position_ned_message(
                ms, -40.0, 12.0, 200 * t - 9000.0, -2.0, 1.0, 300.0).pack(MAV)),
            ("ATTITUDE", mavlink2.MAVLink_attitude_message(ms, 0.0, 1.57, 0.0, 0, 0, 0).pack(MAV)),
            ("HEARTBEAT", mavlink2.MAVLink_heartbeat_message(9, 0, 129, 6 << 16, 4, 3).pack(MAV))]


def step(tm: TelemetryPublisher, i: int, frames: list[tuple[str, bytes]]) -> int:
    """Publish one 20 ms step of the landing mix (``frames``: :func:`step_frames`); the messages published."""
    t = i * 0.02
    tm.publish_json("state", {"t": t, "pos_enu": [12.0, -40.0, 9000.0 - 200 * t], "vel_enu": [1.0, -2.0, -300.0],
              "pos_ned": [-40.0, 12.0, 200 * t - 9000.0], "vel_ned": [-2.0, 1.0, 300.0],
              "armed": True, "mode": "OFFBOARD", "landed_state": "IN_AIR"})
    tm.publish_json("setpoint", {"t": t, "a_ned": [0.12, -0.3, 9.2], "type_mask": 3135})
    for name, frame in frames:
        tm.mavlink(name, frame)
    n = 2 + len(frames)
    if i % 5 == 0:
        tm.publish_json("plan", {"t": t, "T": 44.5 - t, "a0": [0.1, 0.2, 9.7], "a1": [0.0, 0.01, -0.02],
                 "iterations": 7, "compute_s": 0.004, "time_to_go": 44.5 - t,
                 "eps": [3e-4, 2e-4, 1e-4]})
        n += 1
    return n


class RawReader:
    """The records of a growing ``telemetry.raw`` (the logger's primary file), read incrementally."""

    def __init__(self, path: Path, from_end: bool = False):
        self.path = path
        self.count = 0
        self._pending = b""
        self._file = None
        self._from_end = from_end

    def read(self) -> list:
        """The records written since the last call."""
        if self._file is None:
            if not self.path.exists():
                return []
            self._file = open(self.path, "rb")
            self._file.seek(0, os.SEEK_END) if self._from_end else self._file.seek(len(MAGIC))
        chunk = self._file.read(READ_BLOCK)
        if not chunk:
            return []
        data = bytearray(self._pending + chunk)
        pos, records = 0, []
        while pos + RECORD.size <= len(data):
            size, record = parse_record(data, pos)
            if record is None:  # the rest of a record not written yet (a whole file has no damage)
                break
            records.append(record)
            pos += size
        self._pending = bytes(data[pos:])
        self.count += len(records)
        return records

    def close(self) -> None:
        if self._file is not None:
            self._file.close()


def wait_records(path: Path, n: int, timeout: float) -> int:
    reader = RawReader(path)
    deadline = time.monotonic() + timeout
    while reader.read() or reader.count < n and time.monotonic() < deadline:
        if reader.count < n:
            time.sleep(0.01)
    reader.close()
    return reader.count


class Tail(threading.Thread):
    """Read the logger's growing primary file; for each new record, latency to now and to its ``rx``.

    ``inotify``: woken by the kernel at each write to the file (no delay, no CPU while idle); ``poll``:
    a look every 0.2 ms (up to 0.2 ms late, and 5000 wake-ups a second beside the logger).
    """

    def __init__(self, path: Path, mode: str = "inotify"):
        super().__init__(daemon=True)
        self.reader = RawReader(path, from_end=True)
        self.file_lat: list[float] = []
        self.rx_lat: list[float] = []
        self.running = True
        self._watch = Inotify(path) if mode == "inotify" else None

    def _wait(self) -> None:
        if self._watch is None:
            time.sleep(0.0002)
        else:
            self._watch.wait(0.05)

    def run(self) -> None:
        while self.running:
            records = self.reader.read()
            now = time.time()
            if not records:
                self._wait()
                continue
            for _key, rx, ts, *_ in records:
                if ts is not None:
                    self.file_lat.append(now - ts)
                    self.rx_lat.append(rx - ts)
        self.reader.close()


class Inotify:
    """Block until a file is written to (Linux inotify, IN_MODIFY), or a timeout."""

    IN_MODIFY = 0x2

    def __init__(self, path: Path):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        self.fd = libc.inotify_init1(os.O_NONBLOCK | os.O_CLOEXEC)
        if self.fd < 0 or libc.inotify_add_watch(self.fd, str(path).encode(), self.IN_MODIFY) < 0:
            raise OSError(ctypes.get_errno(), f"inotify on {path}")

    def wait(self, timeout: float) -> None:
        if select.select([self.fd], [], [], timeout)[0]:
            try:
                os.read(self.fd, 65536)  # the events: only their arrival matters
            except BlockingIOError:
                pass


def percentile(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))] if values else float("nan")


def peak_rss_mb(pid: int) -> float:
    """Peak resident memory of a running process (VmHWM), MiB."""
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return float("nan")


COUNTER = """
import json, sys, time, zenoh
cfg = zenoh.Config.from_json5(sys.argv[1])
n, paced = int(sys.argv[2]), int(sys.argv[4])
with zenoh.open(cfg) as session:
    sub = session.declare_subscriber("mavguide/**", zenoh.handlers.FifoChannel(int(sys.argv[3])))
    token = session.liveliness().declare_token("mavguide/@alive/logger/counter/" + str(session.zid()))
    # The landing's rate first: publish -> receive latency, same clock as the logger's rx.
    lat = []
    while len(lat) < paced:
        sample = sub.handler.recv()
        lat.append(time.time() - sample.timestamp.get_time_as_ntp64().as_secs_f64())
    lat.sort()
    first = sub.handler.recv()
    first_ts = first.timestamp.get_time_as_ntp64().as_secs_f64()
    count = 1
    while count < n:
        sample = sub.handler.recv()
        # What any subscriber touches: key, payload, attachment, timestamp.
        str(sample.key_expr); sample.payload.to_bytes(); sample.attachment; sample.timestamp
        count += 1
    p50, p99 = (lat[min(len(lat) - 1, int(q * len(lat)))] if lat else float("nan") for q in (0.5, 0.99))
    print(json.dumps({"count": count, "rate": (n - 1) / (time.time() - first_ts), "p50": p50, "p99": p99}),
          flush=True)
"""


def burst_samples(n: int) -> list[tuple[str, str, bytes]]:
    """``(key, encoding, payload)`` of ``n`` messages of the landing mix, encoded beforehand."""
    out: list[tuple[str, str, bytes]] = []
    i = 0
    while len(out) < n:
        t = i * 0.02
        out.append(("mavguide/bench/state", keys.JSON_ENCODING, keys.encode_json({
            "t": t, "pos_enu": [12.0, -40.0, 9000.0 - 200 * t], "vel_enu": [1.0, -2.0, -300.0],
            "pos_ned": [-40.0, 12.0, 200 * t - 9000.0], "vel_ned": [-2.0, 1.0, 300.0], "armed": True,
            "mode": "OFFBOARD", "landed_state": "IN_AIR", "schema": 1, "seq": len(out)})))
        out.append(("mavguide/bench/setpoint", keys.JSON_ENCODING, keys.encode_json(
            {"t": t, "a_ned": [0.12, -0.3, 9.2], "type_mask": 3135, "schema": 1, "seq": len(out)})))
        for name, frame in step_frames(i):
            out.append((f"mavguide/bench/mavlink/{name}", keys.MAVLINK_ENCODING, frame))
        if i % 5 == 0:
            out.append(("mavguide/bench/plan", keys.JSON_ENCODING, keys.encode_json({
                "t": t, "T": 44.5 - t, "a0": [0.1, 0.2, 9.7], "a1": [0.0, 0.01, -0.02], "iterations": 7,
                "compute_s": 0.004, "time_to_go": 44.5 - t, "eps": [3e-4, 2e-4, 1e-4], "schema": 1,
                "seq": len(out)})))
        i += 1
    return out[:n]


class RawSource:
    """A raw Zenoh session (no TelemetryPublisher) that puts a burst as fast as Python can."""

    def __init__(self, port: int):
        self.session = zenoh.open(isolated_config(port, listen=True, connect=False))
        self.pubs: dict[str, tuple[zenoh.Publisher, zenoh.EntityGlobalId]] = {}
        self.seq = 0

    def wait_for(self, name: str, timeout: float) -> None:
        seen = threading.Event()
        sub = self.session.liveliness().declare_subscriber(
            f"mavguide/@alive/logger/{name}/**", lambda s: seen.set(), history=True)
        if not seen.wait(timeout):
            raise RuntimeError(f"no subscriber {name} within {timeout:g} s")
        sub.undeclare()

    def burst(self, samples: list[tuple[str, str, bytes]], n: int) -> None:
        """Put ``n`` messages: ``samples`` over and over, each with its source info (as TelemetryPublisher).

        :meth:`put` inlined: a call per message would lower the raw rate the logger is compared with.
        """
        session, pubs = self.session, self.pubs
        source_info = zenoh.SourceInfo
        for i in range(n):
            key, encoding, payload = samples[i % len(samples)]
            entry = pubs.get(key)
            if entry is None:
                pub = session.declare_publisher(
                    key, encoding=zenoh.Encoding(encoding), congestion_control=zenoh.CongestionControl.BLOCK,
                    reliability=zenoh.Reliability.RELIABLE)
                entry = pubs[key] = (pub, pub.id)
            entry[0].put(payload, timestamp=session.new_timestamp(), attachment=f"raw/{self.seq}".encode(),
                         source_info=source_info(entry[1], self.seq))
            self.seq += 1

    def paced(self, samples: list[tuple[str, str, bytes]], n: int) -> None:
        """Put the first ``n`` of ``samples`` at the landing's rate: a 20 ms step starts at each state."""
        next_step = time.monotonic()
        for key, encoding, payload in samples[:n]:
            if key.endswith("/state"):
                time.sleep(max(0.0, next_step - time.monotonic()))
                next_step += 0.02
            self.put(key, encoding, payload)

    def put(self, key: str, encoding: str, payload: bytes) -> None:
        """One message, with a timestamp, an attachment and source info, as TelemetryPublisher sends it."""
        session = self.session
        entry = self.pubs.get(key)
        if entry is None:
            pub = session.declare_publisher(
                key, encoding=zenoh.Encoding(encoding), congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE)
            entry = self.pubs[key] = (pub, pub.id)
        entry[0].put(payload, timestamp=session.new_timestamp(), attachment=f"raw/{self.seq}".encode(),
                     source_info=zenoh.SourceInfo(entry[1], self.seq))
        self.seq += 1

    def close(self) -> None:
        self.session.close()


def paced_count(samples, seconds: float) -> int:
    """How many of ``samples`` ``seconds`` of 20 ms steps hold (each step starts at a state)."""
    steps = 0
    for i, (key, _, _) in enumerate(samples):
        if key.endswith("/state"):
            if steps == round(seconds / 0.02):
                return i
            steps += 1
    return len(samples)


def raw_rate(raw: RawSource, raw_port: int, samples, args: argparse.Namespace) -> dict:
    """A counting subscriber process: its publish -> receive latency at the landing's rate (``p50``,
    ``p99``, s), then the rate it receives the burst at (``rate``, msg/s)."""
    cfg = json.dumps(isolated_config_dict(raw_port, listen=False, connect=True))
    paced = paced_count(samples, args.seconds)
    counter = subprocess.Popen([sys.executable, "-c", COUNTER, cfg, str(args.messages), str(args.logger_queue),
                                str(paced)], stdout=subprocess.PIPE, text=True)
    try:
        raw.wait_for("counter", 30)
        raw.paced(samples, paced)
        raw.burst(samples, args.messages)
        out, _ = counter.communicate(timeout=120)
    finally:
        if counter.poll() is None:
            counter.kill()
            counter.wait()
    return json.loads(out)


def one_run(messages: int, seconds: float, workdir: Path, args: argparse.Namespace) -> RunResult:
    port, raw_port = free_port(), free_port()
    samples = burst_samples(min(messages, CYCLE))
    raw = RawSource(raw_port)
    try:
        counted = raw_rate(raw, raw_port, samples, args)
        return logger_run(raw, port, raw_port, counted, samples, seconds, workdir, args)
    finally:
        raw.close()


def logger_run(raw: RawSource, port: int, raw_port: int, counted: dict, samples, seconds: float,
               workdir: Path, args: argparse.Namespace) -> RunResult:
    """The logger's run; ``counted``: :func:`raw_rate`'s figures of the same run."""
    cfg = isolated_config_dict(port, listen=False, connect=True)
    cfg["connect"]["endpoints"].append(f"tcp/127.0.0.1:{raw_port}")  # the TelemetryPublisher and the raw source
    cfg_path = workdir / "logger.json5"
    cfg_path.write_text(json.dumps(cfg))
    out = workdir / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    logger = subprocess.Popen([sys.executable, "-m", "mavguide", "log", "--out", str(out),
                               "--name", "bench", "--zenoh-config", str(cfg_path),
                               "--queue", str(args.logger_queue), *(["--no-mcap"] if args.no_mcap else [])],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    primary = out / RAW_NAME
    try:
        with TelemetryPublisher("bench", isolated_config(port, listen=True, connect=False),
                                expect_loggers=1, wait_timeout=30, name="pub",
                                max_queue=args.max_queue, when_full=args.when_full) as tm:
            # Latency at the landing's rate first (an idle logger), then throughput.
            tail = Tail(primary, args.tail)
            tail.start()
            sent, i = 0, 0
            if args.paced_source == "raw":  # the raw floor's own source: the logger's share alone
                raw.wait_for("bench", 30)
                sent = paced_count(samples, seconds)
                raw.paced(samples, sent)
            steps = round(seconds / 0.02) if args.paced_source == "telemetry" else 0
            frames = [step_frames(k) for k in range(steps)]
            next_step = time.monotonic()
            while i < steps:
                sent += step(tm, i, frames[i])
                i += 1
                next_step += 0.02
                time.sleep(max(0.0, next_step - time.monotonic()))
            wait_records(primary, sent, 30)
            time.sleep(0.05)
            tail.running = False
            tail.join()
            high_water = tm.stats.high_water_mark
            pub_dropped = tm.stats.dropped
        raw.wait_for("bench", 30)
        t0 = time.perf_counter()
        burst = args.messages
        raw.burst(samples, burst)
        enqueue_us = (time.perf_counter() - t0) / burst * 1e6
        total = sent + burst
        wait_records(primary, total - pub_dropped, 120)
        log_mb = peak_rss_mb(logger.pid)
    finally:
        stop_at = time.monotonic()
        logger.send_signal(signal.SIGINT)
        assert logger.stdout is not None
        stdout = logger.stdout.read()
        _, status, usage = os.wait4(logger.pid, 0)  # its peak memory over its life, the exports included
        logger.returncode = os.waitstatus_to_exitcode(status)
        stop_s = time.monotonic() - stop_at
    export_mb = usage.ru_maxrss / 1024
    report = json.loads(stdout.strip().splitlines()[-1])
    lost = total - report["total"]  # published, not in the file (drops included)
    pub_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # before reading the file
    reader, first, last = RawReader(primary), None, None
    while records := reader.read():  # block by block: the file can be larger than the process
        if first is None and reader.count > sent:
            first = records[sent - (reader.count - len(records))]
        last = records[-1]
    reader.close()
    assert first is not None and last is not None
    with open(out / "telemetry.jsonl", "rb") as f:
        exported = sum(block.count(b"\n") for block in iter(lambda: f.read(1 << 20), b""))
    lost = max(lost, total - reader.count, total - exported)
    rate = burst / (last[1] - first[2])  # last receive time - first publish time
    return RunResult(counted["rate"], rate, lost, enqueue_us, high_water,
                     percentile(tail.file_lat, 0.5) * 1e3, percentile(tail.file_lat, 0.99) * 1e3,
                     percentile(tail.rx_lat, 0.5) * 1e3, percentile(tail.rx_lat, 0.99) * 1e3,
                     len(tail.file_lat), counted["p50"] * 1e3, counted["p99"] * 1e3, log_mb, export_mb,
                     pub_mb, pub_dropped + report["dropped"], burst / rate, stop_s)


COLUMNS = [("run", "{:>6}"), ("raw msg/s", "{:>9.0f}"), ("log msg/s", "{:>9.0f}"), ("ratio", "{:>5.2f}"),
           ("lost", "{:>5d}"), ("put µs", "{:>7.1f}"),
           ("hwm", "{:>7d}"), ("p50 file", "{:>9.2f}"), ("p99 file", "{:>9.2f}"),
           ("p50 rx", "{:>7.2f}"), ("p99 rx", "{:>7.2f}"), ("samples", "{:>8d}"),
           ("raw p50", "{:>7.2f}"), ("raw p99", "{:>7.2f}"),
           ("log MB", "{:>7.0f}"), ("exp MB", "{:>7.0f}"), ("pub MB", "{:>7.0f}"),
           ("drop", "{:>6d}"), ("burst s", "{:>7.1f}"), ("stop s", "{:>6.1f}")]


def row(label: str, r: RunResult) -> str:
    values = [label, r.raw_rate, r.rate, r.rate / r.raw_rate, r.lost, r.enqueue_us, r.high_water,
              r.p50_file_ms, r.p99_file_ms, r.p50_rx_ms, r.p99_rx_ms, r.latency_samples,
              r.p50_raw_ms, r.p99_raw_ms, r.log_mb,
              r.export_mb, r.pub_mb, r.dropped, r.burst_s, r.stop_s]
    return "  ".join(fmt.format(v) for (_, fmt), v in zip(COLUMNS, values, strict=True))


def codecs(samples, repeat: int = 3) -> None:
    """Median µs per payload of the mix to decode (bytes -> dict) and encode (dict -> bytes)."""
    import msgspec
    import orjson

    payloads = [p for _, e, p in samples if e == keys.JSON_ENCODING][:20000]
    dicts = [orjson.loads(p) for p in payloads]
    decoder, encoder = msgspec.json.Decoder(), msgspec.json.Encoder()
    cases = {"json": (json.loads, lambda d: json.dumps(d, separators=(",", ":")).encode()),
             "orjson": (orjson.loads, orjson.dumps), "msgspec": (decoder.decode, encoder.encode)}
    print(f"codecs, µs per JSON payload of the mix (median of {repeat}):")
    for name, (loads, dumps) in cases.items():
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            for p in payloads:
                loads(p)
            t1 = time.perf_counter()
            for d in dicts:
                dumps(d)
            times.append(((t1 - t0) / len(payloads) * 1e6, (time.perf_counter() - t1) / len(dicts) * 1e6))
        print(f"  {name:8s} decode {statistics.median(t[0] for t in times):5.2f}  "
              f"encode {statistics.median(t[1] for t in times):5.2f}")
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for d in dicts:
            keys.encode_json(d)
        times.append((time.perf_counter() - t0) / len(dicts) * 1e6)
    from mavguide.telemetry.network.keys import CODEC
    print(f"  the logger uses: {CODEC}; the publisher's keys.encode_json (orjson, the standard library for "
          f"what orjson refuses): encode {statistics.median(times):5.2f}")


def writer_rate(samples, repeat: int = 5) -> None:
    """The exports' work alone, in this process: read a ``telemetry.raw`` of the mix and write the
    JSONL, CSV and tlog files (no Zenoh, no MCAP): what Python costs per sample (CPU time, so that
    other processes on the machine count less)."""
    from mavguide.telemetry.record import ExportOptions
    from mavguide.telemetry.record.export import LogWriter
    from mavguide.telemetry.record.raw import RawAppender

    rates = []
    with tempfile.TemporaryDirectory(prefix="bench-writer-") as tmp:
        raw = RawAppender(Path(tmp) / RAW_NAME)
        now = time.time()
        for seq, (key, encoding, payload) in enumerate(samples):
            raw.write(key.encode(), now, now, encoding.encode(), payload, f"raw/{seq}".encode(),
                      b"0123456789abcdef0123456789abcdef", 7)
        raw.close()
        for k in range(repeat):
            (Path(tmp) / str(k)).mkdir()
            writer = LogWriter(Path(tmp) / str(k), ExportOptions(("jsonl", "csv", "tlog")))
            write = writer.write
            t0 = time.process_time()
            for _, record in read_records(Path(tmp) / RAW_NAME):
                write(*record)
            writer.close()
            rates.append(len(samples) / (time.process_time() - t0))
    rate = statistics.median(rates)
    print(f"exports alone (telemetry.raw -> JSONL, CSV, tlog; no Zenoh, no MCAP): {rate:.0f} msg/s, "
          f"{1e6 / rate:.1f} µs/msg of CPU (median of {repeat})")


def export_run(n: int) -> None:
    """A recording of ``n`` messages of the mix (a cycle of CYCLE encoded beforehand, stamped 20 ms a step),
    exported by ``mavguide log export DIR`` (every format) in a process of its own: its wall time, CPU
    time and peak memory (the child's ru_maxrss)."""
    from mavguide.telemetry.record.raw import RawAppender

    samples = burst_samples(min(n, CYCLE))
    with tempfile.TemporaryDirectory(prefix="bench-export-") as tmp:
        raw = RawAppender(Path(tmp) / RAW_NAME)
        start = time.time()
        for seq in range(n):
            key, encoding, payload = samples[seq % len(samples)]
            stamp = start + seq * 0.02 / 5.2
            raw.write(key.encode(), stamp, stamp, encoding.encode(), payload, f"raw/{seq}".encode(),
                      b"0123456789abcdef0123456789abcdef", 7)
            if raw.held_bytes > 1 << 20:
                raw.flush()
        raw.close()
        size = (Path(tmp) / RAW_NAME).stat().st_size
        t0 = time.perf_counter()
        # Run from the recording's folder: the code on PYTHONPATH is the code measured.
        run = subprocess.run([sys.executable, "-m", "mavguide", "log", "export", tmp], capture_output=True,
                             text=True, cwd=tmp)
        wall = time.perf_counter() - t0
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)
        if run.returncode != 0:
            raise SystemExit(run.stderr)
        files = sum(p.stat().st_size for p in Path(tmp).iterdir() if p.name != RAW_NAME)
    print(f"export of {n} messages ({size / 2**20:.0f} MiB recording -> {files / 2**20:.0f} MiB of files): "
          f"{wall:.1f} s wall, {usage.ru_utime + usage.ru_stime:.1f} s CPU, peak RSS {usage.ru_maxrss / 1024:.0f} MB; "
          f"{run.stdout.strip()}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=5,
                        help="logger runs; 0: only --codecs and --writer (default: %(default)s)")
    parser.add_argument("--messages", type=int, default=100_000,
                        help="messages in the throughput burst (default: %(default)s)")
    parser.add_argument("--seconds", type=float, default=10.0,
                        help="duration of the landing-rate latency phase (default: %(default)s)")
    parser.add_argument("--max-queue", type=int, default=65536,
                        help="publisher queue bound, messages (default: %(default)s)")
    parser.add_argument("--when-full", choices=("block", "drop"), default="block",
                        help="publisher policy when its queue is full (default: %(default)s)")
    parser.add_argument("--logger-queue", type=int, default=4096,
                        help="the logger's --queue, and the raw counter's channel (default: %(default)s)")
    parser.add_argument("--no-mcap", action="store_true", help="run the logger with --no-mcap")
    parser.add_argument("--paced-source", choices=("telemetry", "raw"), default="telemetry",
                        help="who publishes the latency phase: a TelemetryPublisher (its queue and delivery "
                             "thread included, as in a flight) or the raw floor's direct puts (default: %(default)s)")
    parser.add_argument("--tail", choices=("inotify", "poll"), default="inotify",
                        help="how the latency phase sees records reach the raw file (default: %(default)s)")
    parser.add_argument("--codecs", action="store_true", help="measure the JSON codecs first")
    parser.add_argument("--writer", action="store_true", help="measure the logger's file side alone first")
    parser.add_argument("--export", type=int, default=0, metavar="N",
                        help="first time `mavguide log export` of a recording of N messages (default: none)")
    args = parser.parse_args(argv)
    for name in ("runs", "messages", "seconds", "max_queue", "logger_queue"):
        if getattr(args, name) < (0 if name == "runs" else 1):
            parser.error(f"--{name.replace('_', '-')} must be {'>= 0' if name == 'runs' else 'positive'}")
    if args.codecs:
        codecs(burst_samples(50_000))
    if args.writer:
        writer_rate(burst_samples(min(args.messages, 100_000)))
    if args.export:
        export_run(args.export)
    if not args.runs:
        return 0
    print(f"{args.runs} runs: burst of {args.messages} messages (raw Zenoh, then the logger); "
          f"{args.seconds:g} s at 50 steps/s (~260 msg/s); latencies in ms; MCAP {'off' if args.no_mcap else 'on'}")
    print("  ".join(f"{name:>{len(fmt.format(0) if 'd' in fmt or 'f' in fmt else name)}}"
                    for name, fmt in COLUMNS))
    results = []
    for k in range(args.runs):
        with tempfile.TemporaryDirectory(prefix="bench-telemetry-") as tmp:
            results.append(one_run(args.messages, args.seconds, Path(tmp), args))
        print(row(str(k + 1), results[-1]), flush=True)
    fields = RunResult.__dataclass_fields__
    median = RunResult(*(statistics.median(getattr(r, f) for r in results) for f in fields))
    median = RunResult(**{f: int(getattr(median, f)) if fields[f].type == "int" else getattr(median, f)
                          for f in fields})
    print(row("median", median))
    print(f"sustained: {median.rate:.0f} msg/s over {args.messages} messages ({median.burst_s:.1f} s), "
          f"{median.rate / median.raw_rate:.2f} of raw Zenoh's {median.raw_rate:.0f} msg/s in the same run; "
          f"at the landing's rate p50 / p99 to the file {median.p50_file_ms:.2f} / {median.p99_file_ms:.2f} ms "
          f"(publish -> the logger's receive {median.p50_rx_ms:.2f} / {median.p99_rx_ms:.2f} ms, raw Zenoh "
          f"publish -> a counting subscriber {median.p50_raw_ms:.2f} / {median.p99_raw_ms:.2f} ms); "
          f"peak RSS of the logger {median.log_mb:.0f} MB receiving, {median.export_mb:.0f} MB with the exports; "
          f"the logger stopped {median.stop_s:.1f} s after the SIGINT (the exports)")
    lossless = all(r.lost == 0 for r in results)
    targets = median.rate >= 100_000 and lossless and median.p99_file_ms <= 2.0
    print(f"logger / raw Zenoh: {median.rate / median.raw_rate:.2f}")
    print(f"receive: {median.rate:.0f} msg/s into {RAW_NAME}; exports on stop: {median.stop_s:.1f} s")
    print("targets (>= 100000 msg/s, zero loss, p99 <= 2 ms):", "met" if targets else "NOT met")
    # A loss is a defect; a slow figure on a shared machine is a figure, not a failure.
    return 0 if lossless else 1


if __name__ == "__main__":
    sys.exit(main())
