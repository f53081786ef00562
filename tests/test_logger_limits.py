"""``mavguide log`` under load and abuse: bounded open files, a file cap, bounded queues,
a drain on stop that loses nothing.

Real processes and real Zenoh sessions on loopback, isolated per test as in
test_telemetry.py (whose helpers these tests share).
"""
from __future__ import annotations

import csv
import json
import resource
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
import zenoh
from support.telemetry import ENV, MAVGUIDE, check_files, free_port, jsonl, seqs, stop, wait_lines

from mavguide.telemetry.network.config import isolated_config, isolated_config_dict
from mavguide.telemetry.publish.publisher import TelemetryPublisher
from mavguide.telemetry.record import ExportOptions
from mavguide.telemetry.record.export import LogWriter

pytestmark = pytest.mark.integration


def csv_rows(path: Path) -> list[list[str]]:
    with open(path, newline="") as f:
        return list(csv.reader(f))[1:]


def limit_files(n: int):
    """preexec_fn: at most ``n`` open file descriptors in the child."""
    return lambda: resource.setrlimit(resource.RLIMIT_NOFILE, (n, n))


# -- open files and the file cap ---------------------------------------------------------------

def test_writer_lru_keeps_order_with_few_open_files(tmp_path):
    """In-process: 2000 topics, 64 open at once, rows interleaved: each file whole and in order."""
    writer = LogWriter(tmp_path, ExportOptions(("jsonl", "csv", "tlog"), max_open=64, max_files=5000))
    try:
        for rnd in range(3):
            for k in range(2000):
                body = json.dumps({"k": k, "round": rnd}).encode()
                writer.write(f"mavguide/v/t{k}", 1000.0 + rnd * 2000 + k, None, "application/json",
                             body, f"pub/{rnd * 2000 + k}")
            assert len(writer.files._open) <= 64
    finally:
        writer.close()
    assert len(list(tmp_path.glob("*.csv"))) == 2000
    for k in (0, 1, 999, 1999):
        rows = csv_rows(tmp_path / f"v.t{k}.csv")
        assert [(r[2], r[3]) for r in rows] == [(str(k), str(rnd)) for rnd in range(3)]
    assert writer.stats.total == 6000 and writer.stats.gaps == {} and writer.stats.refused == 0


@pytest.mark.timeout(300)
def test_2000_keys_with_64_open_files_under_a_low_fd_limit(tmp_path):
    """A logger limited to 256 descriptors logs 2000 distinct topics (today: EMFILE)."""
    port = free_port()
    out = tmp_path / "out"
    cfg = tmp_path / "log.json5"
    cfg.write_text(json.dumps(isolated_config_dict(port, listen=False, connect=True)))
    err = open(tmp_path / "log.err", "w")
    logger = subprocess.Popen([*MAVGUIDE, "log", "--out", str(out), "--name", "L",
                               "--zenoh-config", str(cfg), "--max-open-files", "64", "--max-files", "5000"],
                              env=ENV, stdout=subprocess.PIPE, stderr=err, text=True,
                              preexec_fn=limit_files(256))
    try:
        n_topics, rounds = 2000, 3
        with TelemetryPublisher("rocket1", isolated_config(port, listen=True, connect=False),
                                expect_loggers=1, wait_timeout=20, name="pub",
                                when_full="block") as tm:
            assert tm.loggers_ready
            for rnd in range(rounds):
                for k in range(n_topics):
                    tm.publish_json(f"t{k}", {"k": k, "round": rnd})
            assert tm.flush(60)
        assert wait_lines(out, n_topics * rounds, 60) == n_topics * rounds, \
            (tmp_path / "log.err").read_text()
        logger.send_signal(signal.SIGINT)
        stdout, _ = logger.communicate(timeout=180)  # the exports of 6000 samples in 2000 CSV files
    finally:
        if logger.poll() is None:
            logger.kill()
            logger.wait()
        err.close()
    assert logger.returncode == 0, (tmp_path / "log.err").read_text()
    report = json.loads(stdout.splitlines()[-1])
    assert report["total"] == n_topics * rounds and report["gaps"] == {}
    assert report["refused"] == 0 and report["dropped"] == 0
    assert seqs(jsonl(out), "pub") == list(range(n_topics * rounds))
    assert len(list(out.glob("*.csv"))) == n_topics
    for k in range(n_topics):
        rows = csv_rows(out / f"rocket1.t{k}.csv")
        assert [(r[2], r[3]) for r in rows] == [(str(k), str(rnd)) for rnd in range(rounds)], k
    check_files(out)


@pytest.mark.timeout(60)
def test_file_cap_refuses_further_files_and_says_so_once(procs, tmp_path):
    port = free_port()
    out = tmp_path / "out"
    logger = procs.logger(out, "L", isolated_config_dict(port, listen=False, connect=True),
                          "--max-files", "10", "--max-keys", "20")
    with TelemetryPublisher("rocket1", isolated_config(port, listen=True, connect=False),
                            expect_loggers=1, wait_timeout=20, name="pub") as tm:
        for _ in range(2):
            for k in range(30):
                tm.publish_json(f"t{k}", {"k": k})
        assert tm.flush(10)
        assert wait_lines(out, 60, 20) == 60
    report = stop(logger)
    assert report["total"] == 60 and report["gaps"] == {}
    assert report["refused"] == 2 * 20  # topics 10..29, both rounds
    assert len(report["counts"]) == 20 and report["other_keys"] == 2 * 10
    assert sorted(p.name for p in out.glob("*.csv")) == sorted(f"rocket1.t{k}.csv" for k in range(10))
    assert seqs(jsonl(out), "pub") == list(range(60))  # the JSONL has them all
    err = logger.err_path.read_text()
    assert err.count("file limit of 10 reached") == 1, err


# -- bounded queues ----------------------------------------------------------------------------

@pytest.mark.timeout(60)
def test_publisher_queue_is_bounded_and_drops_show_as_gaps():
    """A subscriber that does not read: the publisher's queue stops at max_queue, drops are counted."""
    port = free_port()
    with zenoh.open(isolated_config(port, listen=False, connect=True)) as session:
        sub = session.declare_subscriber("mavguide/**", zenoh.handlers.FifoChannel(16))
        with TelemetryPublisher("rocket1", isolated_config(port, listen=True, connect=False),
                                name="pub", max_queue=1000) as tm:
            deadline = time.monotonic() + 20
            tm.publish_json("state", {"warm": 1})  # seq 0: once it arrives, the route is there
            while sub.handler.try_recv() is None:
                assert time.monotonic() < deadline
                tm.publish_json("state", {"warm": 1})
                time.sleep(0.05)
            while sub.handler.try_recv() is not None:
                pass
            first = tm.stats.enqueued
            n = 60_000
            for i in range(n):
                tm.publish_json("state", {"i": i, "pad": "x" * 200})
                assert tm.stats.pending <= 1000
            stats = tm.stats
            assert stats.dropped > 0 and stats.high_water_mark <= 1000
            got = []
            while len(got) + stats.dropped < n and time.monotonic() < deadline + 20:
                sample = sub.handler.try_recv()
                if sample is None:
                    time.sleep(0.001)
                    continue
                seq = int(sample.attachment.to_bytes().decode().rpartition("/")[2])
                if seq >= first:
                    got.append(seq)
            assert tm.flush(10)
    # Every message was received or dropped, and exactly the dropped ones are gaps.
    assert got == sorted(set(got)) and all(first <= s < first + n for s in got)
    assert len(got) + stats.dropped == n


@pytest.mark.timeout(180)
def test_publisher_block_mode_waits_for_room_and_loses_nothing(procs, tmp_path):
    port = free_port()
    out = tmp_path / "out"
    logger = procs.logger(out, "L", isolated_config_dict(port, listen=False, connect=True))
    n = 30_000
    with TelemetryPublisher("rocket1", isolated_config(port, listen=True, connect=False),
                            expect_loggers=1, wait_timeout=20, name="pub", max_queue=500,
                            when_full="block") as tm:
        for i in range(n):
            tm.publish_json("state", {"i": i})
        assert tm.stats.high_water_mark <= 501 and tm.stats.dropped == 0
        assert tm.flush(30)
    assert wait_lines(out, n, 30) == n
    report = stop(logger)
    assert report["total"] == n and report["gaps"] == {} and report["dropped"] == 0


# -- drain on stop -----------------------------------------------------------------------------

@pytest.mark.timeout(180)
def test_stop_right_after_the_publisher_returns_loses_nothing(procs, tmp_path):
    """N samples as fast as possible; SIGINT the moment the publisher has closed: all N logged."""
    port = free_port()
    out = tmp_path / "out"
    logger = procs.logger(out, "L", isolated_config_dict(port, listen=False, connect=True))
    n = 60_000
    tm = TelemetryPublisher("rocket1", isolated_config(port, listen=True, connect=False),
                            expect_loggers=1, wait_timeout=20, name="pub", when_full="block")
    try:
        assert tm.open()
        for i in range(n):
            tm.publish_json("state", {"t": i * 0.02, "pos_enu": [1.0, 2.0, 3.0], "note": "x" * 40})
    finally:
        tm.close(timeout=60)
    assert tm.stats.delivered == n  # close() returned with everything handed to Zenoh
    report = stop(logger)  # right away: much of it is still in flight
    got = seqs(jsonl(out), "pub")
    missing = n - len(got)
    assert got == sorted(got) and len(set(got)) == len(got)
    # Every sample is in the JSONL; one never received would have to be a reported gap.
    assert missing == sum(report["gaps"].values()) == 0, (missing, report["gaps"])
    assert report["total"] == n and report["dropped"] == 0
    with open(out / "rocket1.state.csv") as f:
        assert sum(1 for _ in f) == 1 + n
    check_files(out)


def test_a_slow_stop_says_what_it_waits_for_and_a_quick_one_says_nothing(monkeypatch, capsys):
    """After a burst the stop waits for the exports: one line says so."""
    from mavguide.cli import log as log_cli

    monkeypatch.setattr(log_cli, "SLOW_STOP", 0.2)
    for quick in (True, False):
        stop, done = threading.Event(), threading.Event()
        watcher = threading.Thread(target=log_cli._say_when_stopping_is_slow, args=(stop, done))
        watcher.start()
        stop.set()
        if quick:
            done.set()
        watcher.join(5)
        said = capsys.readouterr().err
        assert ("stopping: exporting" in said) is not quick, said


def test_undecodable_samples_are_counted_per_key_for_the_counted_keys_only(tmp_path):
    """Bad JSON under 5000 distinct keys, max_keys 10: the per-key error counts stay within the key limit
    (they held one entry per key, unbounded), every sample is still in the JSONL."""
    writer = LogWriter(tmp_path, ExportOptions(("jsonl",), max_keys=10))
    try:
        for k in range(5000):
            writer.write(f"mavguide/v/t{k}", 1.0, None, "application/json", b"{not json", None)
    finally:
        stats = writer.close()
    assert stats.total == 5000 and stats.other_keys == 4990
    assert len(stats.errors) == 10 and sum(stats.errors.values()) == 10
    assert len((tmp_path / "telemetry.jsonl").read_bytes().splitlines()) == 5000
