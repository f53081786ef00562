"""The recording and its exports: ``mavguide log`` as one process, ``mavguide log export`` by hand.

``tests/data/recorded_run.tar.gz`` holds a recorded run (``telemetry.raw``: 651 samples of a
landing's mix, malformed ones among them) and, in ``expected/``, the JSONL, CSV, tlog and MCAP
files that the three-process logger of commit c274e8a wrote live for the same samples (with
``--tlog-clock vehicle``): the exports must equal them.
"""
from __future__ import annotations

import hashlib
import json
import signal
import subprocess
import tarfile
import time
from pathlib import Path

import pytest
from support.mcapfile import read_messages
from support.telemetry import ENV, MAVGUIDE, free_port, jsonl, landing_step, seqs, stop, wait_lines

from mavguide.telemetry.network.config import isolated_config, isolated_config_dict
from mavguide.telemetry.publish.publisher import TelemetryPublisher
from mavguide.telemetry.record.raw import NONE, RawAppender

DATA = Path(__file__).parent / "data" / "recorded_run.tar.gz"


def export(out: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*MAVGUIDE, "log", "export", str(out), *args], env=ENV, capture_output=True, text=True,
                          timeout=120)


def digests(out: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(out.iterdir())
            if p.suffix in (".jsonl", ".csv", ".tlog", ".mcap")}


def mcap_messages(path: Path, log_time: bool = True) -> list[tuple]:
    return [(c.topic, c.metadata, m.log_time if log_time else None, m.publish_time, m.sequence, m.data)
            for _, c, m in read_messages(path)]


@pytest.mark.timeout(120)
def test_exports_equal_the_files_the_live_logger_wrote_and_twice_the_same(tmp_path):
    with tarfile.open(DATA) as tar:
        tar.extractall(tmp_path, filter="data")
    expected = tmp_path / "expected"
    run = export(tmp_path, "--tlog-clock", "vehicle", "--format", "jsonl,csv,tlog")
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["total"] == 651
    written = digests(tmp_path)
    assert written == {k: v for k, v in digests(expected).items() if not k.endswith(".mcap")}
    # The MCAP on the receive time, as the live logger wrote it: the same messages.
    run = export(tmp_path, "--format", "mcap")
    assert run.returncode == 0, run.stderr
    assert mcap_messages(tmp_path / "telemetry.mcap") == mcap_messages(expected / "telemetry.mcap")
    assert digests(tmp_path) == {**written, "telemetry.mcap": digests(tmp_path)["telemetry.mcap"]}
    # Exported again (all formats, twice): the same bytes, never a record twice.
    assert export(tmp_path, "--tlog-clock", "vehicle").returncode == 0
    first = digests(tmp_path)
    assert export(tmp_path, "--tlog-clock", "vehicle").returncode == 0
    assert digests(tmp_path) == first
    assert {k: v for k, v in first.items() if not k.endswith(".mcap")} == written
    # On the vehicle's clock the MCAP keeps the wall time as publish time and the samples as they were
    # (the derived view messages carry the log time in their stamps).
    vehicle = mcap_messages(tmp_path / "telemetry.mcap")
    wall = mcap_messages(expected / "telemetry.mcap")
    assert [m[:2] + m[3:5] for m in vehicle] == [m[:2] + m[3:5] for m in wall]
    assert [m[5] for m in vehicle if "/view/" not in m[0]] == [m[5] for m in wall if "/view/" not in m[0]]
    assert [m[2] for m in vehicle] != [m[2] for m in wall]


def test_export_errors_are_one_line_and_exit_2(tmp_path):
    run = export(tmp_path / "missing")
    assert run.returncode == 2 and run.stderr.startswith("mavguide log export: error: ")
    assert "Traceback" not in run.stderr
    run = export(tmp_path)
    assert run.returncode == 2 and "no telemetry.raw" in run.stderr
    run = export(tmp_path, "--format", "jsonl,xml")
    assert run.returncode == 2 and "xml" in run.stderr and "Traceback" not in run.stderr
    (tmp_path / "telemetry.raw").write_bytes(b"something else entirely")
    run = export(tmp_path)
    assert run.returncode == 2 and "not a recording" in run.stderr


@pytest.mark.timeout(180)
def test_kill9_restart_continues_and_damage_costs_only_the_damaged_records(procs, tmp_path):
    """A logger killed with SIGKILL leaves its recording; a block of it zeroed; a restart appends to it,
    says so, and its exports hold every record but the damaged ones (a bad length field used to cut
    the recording there on restart: 3001 of 6001 records lost)."""
    port = free_port()
    out = tmp_path / "out"
    log_cfg = isolated_config_dict(port, listen=False, connect=True)
    first = procs.logger(out, "L", log_cfg)
    with TelemetryPublisher("rocket1", isolated_config(port, listen=True, connect=False),
                            expect_loggers=1, wait_timeout=30, name="pub") as tm:
        assert tm.loggers_ready
        for i in range(2000):
            landing_step(tm, i)
        assert tm.flush(30)
        assert wait_lines(out, 6000, 30) == 6000
        first.kill()
        first.wait(10)
        (out / "telemetry.jsonl").unlink(missing_ok=True)  # a killed logger exported nothing
        raw = out / "telemetry.raw"
        data = bytearray(raw.read_bytes())
        middle = len(data) // 2
        data[middle:middle + 4096] = bytes(4096)
        raw.write_bytes(data)
        deadline = time.monotonic() + 15
        while tm.loggers() and time.monotonic() < deadline:  # the link drop removes its token
            time.sleep(0.05)
        second = procs.logger(out, "L", log_cfg)
        assert tm.wait_for_loggers(1, 30)
        for i in range(1000):
            landing_step(tm, i)
        assert tm.flush(30)
        time.sleep(0.5)
    report = stop(second, timeout=60)
    got = seqs(jsonl(out), "pub")
    assert got[-3000:] == list(range(6000, 9000))
    first_run = got[:-3000]
    missing = sorted(set(range(6000)) - set(first_run))
    assert first_run == sorted(first_run) and 0 < len(missing) <= 60, len(missing)
    assert missing == list(range(missing[0], missing[-1] + 1))  # one stretch: the zeroed block's records
    assert "continuing" in second.err_path.read_text()
    assert report["continued"] == len(data) and report["total"] == 3000 and report["gaps"] == {}
    assert 0 < report["repaired"]["telemetry.raw"] < 8192


@pytest.mark.timeout(120)
def test_restart_memory_is_bounded_whatever_the_recording_size(tmp_path):
    """A restart into a folder with a 256 MiB recording: the logger's peak memory stays far below it."""
    out = tmp_path / "out"
    out.mkdir()
    raw = RawAppender(out / "telemetry.raw")
    payload = b'"' + b"a" * ((1 << 20) - 2) + b'"'
    for i in range(256):
        raw.write(b"mavguide/rocket1/blob", 1000.0 + i, 1000.0 + i, b"application/json", payload, None, None, NONE)
        raw.flush()
    raw.close()
    cfg = tmp_path / "log.json5"
    cfg.write_text(json.dumps(isolated_config_dict(free_port(), listen=True, connect=False)))
    logger = subprocess.Popen([*MAVGUIDE, "log", "--out", str(out), "--name", "L", "--zenoh-config", str(cfg)],
                              env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        assert logger.stderr is not None
        said = ""
        deadline = time.monotonic() + 60
        while " logging " not in said and time.monotonic() < deadline:
            said += logger.stderr.readline()
        assert "continuing" in said and " logging " in said, said
        status = Path(f"/proc/{logger.pid}/status").read_text()
        peak_mb = int(next(line for line in status.splitlines() if line.startswith("VmHWM")).split()[1]) / 1024
        assert peak_mb < 160, peak_mb
    finally:
        logger.send_signal(signal.SIGKILL)
        logger.wait(10)
