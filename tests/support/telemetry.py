"""Helpers of the telemetry tests: processes of one test, the logger's files read back, a landing's mix."""
from __future__ import annotations

import csv
import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

from mavguide.launcher import child_env
from mavguide.launcher import free_port as harness_free_port
from mavguide.mavlink.framing import frame_length
from mavguide.telemetry.publish.publisher import TelemetryPublisher
from mavguide.telemetry.record.raw import read_records

ROOT = Path(__file__).resolve().parents[2]
ENV = child_env()
MAVGUIDE = [sys.executable, "-m", "mavguide"]


def free_port() -> int:  # a TCP port, for Zenoh endpoints
    return harness_free_port(socket.SOCK_STREAM)


def udp_port() -> int:
    return harness_free_port(socket.SOCK_DGRAM)


class Procs:
    """Processes of one test; every one still running is killed at the end."""

    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.running: list[subprocess.Popen] = []

    def start(self, *args: str, name: str = "proc") -> subprocess.Popen:
        err = open(self.tmp / f"{name}-{len(self.running)}.err", "w")
        proc = subprocess.Popen([*MAVGUIDE, *args], env=ENV, stdout=subprocess.PIPE, stderr=err,
                                text=True)
        proc.err_path = Path(err.name)
        err.close()
        self.running.append(proc)
        return proc

    def zenoh_file(self, values: dict, name: str) -> str:
        path = self.tmp / f"{name}.json5"
        path.write_text(json.dumps(values))
        return str(path)

    def logger(self, out: Path, name: str, zenoh_values: dict, *extra: str) -> subprocess.Popen:
        cfg = self.zenoh_file(zenoh_values, name)
        return self.start("log", "--out", str(out), "--name", name, "--zenoh-config", cfg, *extra,
                          name=name)

    def kill_all(self) -> None:
        for proc in self.running:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=10)


def stop(proc: subprocess.Popen, sig=signal.SIGINT, timeout: float = 120.0) -> dict | None:
    """Signal a process, wait for it (no hang at exit; a logger exports its files first), return its
    final JSON line if any."""
    proc.send_signal(sig)
    out, _ = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, proc.err_path.read_text()
    lines = [line for line in out.splitlines() if line.startswith("{")]
    return json.loads(lines[-1]) if lines else None


def jsonl(out: Path) -> list[dict]:
    """Every line of the logger's jsonl (each must parse)."""
    path = out / "telemetry.jsonl"
    if not path.exists():
        return []
    text = path.read_text()
    assert text == "" or text.endswith("\n")
    return [json.loads(line) for line in text.splitlines()]


def wait_lines(out: Path, n: int, timeout: float) -> int:
    """Wait until the recording holds at least ``n`` records (written); the records it holds."""
    path = out / "telemetry.raw"
    deadline = time.monotonic() + timeout
    count = 0
    while time.monotonic() < deadline:
        if path.exists() and path.stat().st_size >= 8:
            count = sum(1 for _ in read_records(path))
            if count >= n:
                break
        time.sleep(0.05)
    return count


def recorded(out: Path, key: str) -> bool:
    """True once the logger's recording holds a sample of ``key``."""
    path = out / "telemetry.raw"
    return path.exists() and path.stat().st_size >= 8 and any(r[0] == key for _, r in read_records(path))


def scan_tlog(data: bytes) -> tuple[int, int]:
    """``(records, end)``: whole records at the start of tlog ``data`` and where they end."""
    pos = count = 0
    while pos + 8 < len(data):
        length = frame_length(data, pos + 8)
        if length is None or pos + 8 + length > len(data):
            break
        pos += 8 + length
        count += 1
    return count, pos


def seqs(records: list[dict], name: str) -> list[int]:
    """Sequence numbers from publisher ``name``, in file order."""
    out = []
    for r in records:
        src_name, _, seq = (r.get("src") or "").rpartition("/")
        if src_name == name:
            out.append(int(seq))
    return out


def check_files(out: Path) -> None:
    """Every file in ``out`` is whole: jsonl and CSV lines parse, the tlog scans to its end."""
    jsonl(out)
    for path in out.glob("*.csv"):
        text = path.read_text()
        assert text.endswith("\n"), path
        rows = list(csv.reader(text.splitlines()))
        assert all(len(row) == len(rows[0]) for row in rows), path
    for path in out.glob("*.tlog"):
        data = path.read_bytes()
        assert scan_tlog(data)[1] == len(data), path


MAV = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)


def landing_step(tm: TelemetryPublisher, i: int) -> int:
    """One 20 ms step of a landing's message mix; returns the messages published."""
    t = i * 0.02
    tm.publish_json("state", {"t": t, "pos_enu": [1.0, 2.0, 9000.0 - t], "vel_enu": [0.0, 0.0, -300.0],
              "armed": True, "mode": "OFFBOARD", "landed_state": "IN_AIR"})
    tm.publish_json("setpoint", {"t": t, "a_ned": [0.1, 0.2, 9.8]})
    pos = mavlink2.MAVLink_local_position_ned_message(i * 20, 2.0, 1.0, t - 9000.0, 0, 0, 300.0)
    tm.mavlink("LOCAL_POSITION_NED", pos.pack(MAV))
    return 3
