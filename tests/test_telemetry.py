"""Telemetry over real Zenoh sessions on loopback: publisher, loggers, bridge, router.

Every test uses its own port with multicast scouting and gossip off (so the
sessions of different tests never meet), has a timeout, and kills the
processes it started in a finally.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh
from pymavlink.dialects.v20 import common as mavlink2
from support.telemetry import (
    ENV,
    MAV,
    MAVGUIDE,
    check_files,
    free_port,
    jsonl,
    landing_step,
    recorded,
    scan_tlog,
    seqs,
    stop,
    udp_port,
    wait_lines,
)

from mavguide.telemetry.network.config import default_config_dict, isolated_config, isolated_config_dict
from mavguide.telemetry.publish.publisher import TelemetryPublisher

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.timeout(60)
def test_one_publisher_two_loggers_receive_all_20000(procs, tmp_path):
    port = free_port()
    log_cfg = isolated_config_dict(port, listen=False, connect=True)
    outs = [tmp_path / "a", tmp_path / "b"]
    loggers = [procs.logger(out, f"L{i}", log_cfg) for i, out in enumerate(outs)]
    n = 20_000
    with TelemetryPublisher("rocket1", isolated_config(port, listen=True, connect=False),
                            expect_loggers=2, wait_timeout=20, name="pub") as tm:
        assert tm.loggers_ready, tm.loggers()
        assert tm.loggers() == ["L0", "L1"]
        sent = 0
        while sent < n:
            sent += landing_step(tm, sent)
            if sent + 3 > n:
                break
        while sent < n:
            tm.publish_json("event", {"event": "filler", "i": sent})
            sent += 1
        assert tm.flush(20)
        assert tm.stats.delivered == n and tm.stats.failed == 0
        for out in outs:
            assert wait_lines(out, n, 30) == n
    for proc, out in zip(loggers, outs, strict=True):
        report = stop(proc)
        assert report["total"] == n and report["gaps"] == {} and report["errors"] == {}
        records = jsonl(out)
        assert seqs(records, "pub") == list(range(n))  # all of them, in order, once
        check_files(out)
        with open(out / "rocket1.state.csv") as f:
            assert sum(1 for _ in f) == 1 + report["counts"]["mavguide/rocket1/state"]


@pytest.mark.timeout(60)
def test_late_logger_gets_everything_after_its_handshake(procs, tmp_path):
    port = free_port()
    log_cfg = isolated_config_dict(port, listen=False, connect=True)
    early, late = tmp_path / "early", tmp_path / "late"
    first = procs.logger(early, "early", log_cfg)
    with TelemetryPublisher("rocket1", isolated_config(port, listen=True, connect=False),
                            expect_loggers=1, wait_timeout=20, name="pub") as tm:
        assert tm.loggers_ready
        running = threading.Event()
        running.set()

        def stream():
            i = 0
            while running.is_set():
                tm.publish_json("state", {"t": i * 0.001})
                i += 1
                time.sleep(0.0005)

        streamer = threading.Thread(target=stream)
        streamer.start()
        try:
            time.sleep(0.5)
            second = procs.logger(late, "late", log_cfg)
            assert tm.wait_for_loggers(2, 20)
            handshake = tm.stats.enqueued  # every message from here on must reach "late"
            time.sleep(0.5)
        finally:
            running.clear()
            streamer.join()
        total = tm.stats.enqueued
        assert tm.flush(10)
        assert wait_lines(early, total, 20) == total
        assert wait_lines(late, total - handshake, 20) >= total - handshake
    stop(first)
    stop(second)
    got = seqs(jsonl(late), "pub")
    # The guarantee starts at the handshake: before it the route may still be
    # forming (samples then can be missed), after it nothing may be.
    assert got and got[0] <= handshake
    assert [s for s in got if s >= handshake] == list(range(handshake, total))
    assert seqs(jsonl(early), "pub") == list(range(total))


PUBLISHER_SCRIPT = """
import sys, time
from mavguide.telemetry.network.config import isolated_config
from mavguide.telemetry.publish.publisher import TelemetryPublisher
from pymavlink.dialects.v20 import common as m
port, name, n = int(sys.argv[1]), sys.argv[2], int(sys.argv[3])
mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
with TelemetryPublisher("rocket1", isolated_config(port, listen=False, connect=True),
                        expect_loggers=1, wait_timeout=20, name=name) as tm:
    print("ready", flush=True)
    for i in range(n):
        tm.publish_json("state", {"t": i * 0.02, "note": "x" * 50})
        hb = m.MAVLink_heartbeat_message(9, 0, 129, 6 << 16, 4, 3)
        tm.mavlink("HEARTBEAT", hb.pack(mav))
        time.sleep(0.0002)
"""


def start_publisher(port: int, name: str, n: int) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", PUBLISHER_SCRIPT, str(port), name, str(n)],
                            env=ENV, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    return proc


@pytest.mark.timeout(60)
def test_publisher_restarted_mid_stream_does_not_corrupt_files(procs, tmp_path):
    port = free_port()
    out = tmp_path / "out"
    # Here the logger listens and the publishers connect, so a restarted
    # publisher reconnects at once.
    logger = procs.logger(out, "L", isolated_config_dict(port, listen=True, connect=False))
    first = start_publisher(port, "pub", 1_000_000)
    try:
        wait_lines(out, 2000, 20)
        first.kill()  # SIGKILL mid-stream
        first.wait(10)
        second = start_publisher(port, "pub", 2000)  # same name: seq restarts at 0
        assert second.wait(30) == 0
    finally:
        for p in (first, locals().get("second")):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    records = jsonl(out)
    n_first = len(records)
    assert wait_lines(out, n_first + 0, 1) >= n_first
    report = stop(logger)
    check_files(out)
    got = seqs(jsonl(out), "pub")
    restart = next(i for i in range(1, len(got)) if got[i] < got[i - 1])
    assert got[:restart] == list(range(restart))  # first run: a whole prefix
    assert got[restart:] == list(range(4000))  # second run: everything
    assert report["gaps"] == {}
    data = (out / "rocket1.tlog").read_bytes()
    assert scan_tlog(data)[0] == report["counts"]["mavguide/rocket1/mavlink/HEARTBEAT"]


@pytest.mark.timeout(60)
def test_tlog_round_trips_through_pymavlink(procs, tmp_path):
    from pymavlink import mavutil
    port = free_port()
    out = tmp_path / "out"
    logger = procs.logger(out, "L", isolated_config_dict(port, listen=False, connect=True))
    sent = []
    for i in range(50):
        sent.append(mavlink2.MAVLink_heartbeat_message(9, 0, 129, 6 << 16, 4, 3))
        sent.append(mavlink2.MAVLink_local_position_ned_message(i * 20, i, 2.0, -3.0, 0.5, 0, -1))
        sent.append(mavlink2.MAVLink_statustext_message(6, f"step {i}".encode()))
    with TelemetryPublisher("rocket1", isolated_config(port, listen=True, connect=False),
                            expect_loggers=1, wait_timeout=20) as tm:
        t0 = time.time()
        for msg in sent:
            tm.mavlink(msg.get_type(), msg.pack(MAV))
        assert tm.flush(10)
        assert wait_lines(out, len(sent), 20) == len(sent)
    stop(logger)
    tlog = out / "rocket1.tlog"
    conn = mavutil.mavlink_connection(str(tlog), dialect="common")
    back = []
    while (msg := conn.recv_match()) is not None:
        back.append(msg)
    conn.close()
    assert [m.get_type() for m in back] == [m.get_type() for m in sent]
    assert [m.get_msgbuf() for m in back] == [m.get_msgbuf() for m in sent]
    assert all(t0 - 1 < m._timestamp < time.time() for m in back)
    dump = subprocess.run([sys.executable, str(Path(sys.executable).with_name("mavlogdump.py")),
                           "--types", "LOCAL_POSITION_NED", str(tlog)],
                          capture_output=True, text=True, timeout=30, env=ENV)
    assert dump.returncode == 0, dump.stderr
    assert dump.stdout.count("LOCAL_POSITION_NED") == 50


@pytest.mark.timeout(60)
def test_a_lone_sample_reaches_the_recording_while_the_logger_runs(procs, tmp_path):
    """A sample alone in its batch goes to the recording at once, not at the next sample or the stop."""
    port = free_port()
    out = tmp_path / "out"
    logger = procs.logger(out, "L", isolated_config_dict(port, listen=False, connect=True))
    with TelemetryPublisher("rocket1", isolated_config(port, listen=True, connect=False),
                            expect_loggers=1, wait_timeout=20) as tm:
        for k in range(1, 4):
            tm.publish_json("state", {"t": float(k)})
            assert tm.flush(10)
            assert wait_lines(out, k, 5) == k, f"sample {k} is not in the recording while the logger runs"
            time.sleep(0.3)  # the channel goes quiet: the next sample is a batch of one again
    stop(logger)


@pytest.mark.timeout(60)
def test_ctrl_c_to_the_loggers_process_group_stops_it_cleanly(tmp_path):
    """A terminal's Ctrl-C reaches the logger's whole process group: it stops cleanly, exports included."""
    port = free_port()
    out = tmp_path / "out"
    cfg = tmp_path / "log.json5"
    cfg.write_text(json.dumps(isolated_config_dict(port, listen=False, connect=True)))
    logger = subprocess.Popen([*MAVGUIDE, "log", "--out", str(out), "--name", "L", "--zenoh-config", str(cfg)],
                              env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              start_new_session=True)  # its own group, as a terminal's foreground job
    try:
        with TelemetryPublisher("rocket1", isolated_config(port, listen=True, connect=False),
                                expect_loggers=1, wait_timeout=20) as tm:
            for i in range(100):
                landing_step(tm, i)
        assert wait_lines(out, 300, 20) == 300
        os.killpg(logger.pid, signal.SIGINT)
        stdout, stderr = logger.communicate(timeout=120)
    finally:
        if logger.poll() is None:
            os.killpg(logger.pid, signal.SIGKILL)
            logger.wait()
    assert logger.returncode == 0, stderr
    assert "Traceback" not in stderr and "failed" not in stderr, stderr
    report = json.loads(stdout.strip().splitlines()[-1])
    assert report["total"] == 300 and report["mcap_samples"] == 300
    assert len(jsonl(out)) == 300


@pytest.mark.timeout(60)
def test_bridge_publishes_state_events_and_raw_frames(procs, tmp_path, monkeypatch):
    from pymavlink import mavutil
    port, udp = free_port(), udp_port()
    out = tmp_path / "out"
    logger = procs.logger(out, "L", isolated_config_dict(port, listen=False, connect=True))
    bridge_cfg = procs.zenoh_file(isolated_config_dict(port, listen=True, connect=False), "bridge")
    bridge = procs.start("bridge", "--mavlink", f"udpin:127.0.0.1:{udp}", "--vehicle", "rocket1",
                         "--expect-loggers", "1", "--wait-timeout", "20",
                         "--zenoh-config", bridge_cfg, name="bridge")
    monkeypatch.setenv("MAVLINK20", "1")  # pymavlink: send MAVLink 2
    sender = mavutil.mavlink_connection(f"udpout:127.0.0.1:{udp}", source_system=1,
                                        source_component=1, dialect="common")
    try:
        deadline = time.monotonic() + 30
        n = 0
        while time.monotonic() < deadline and not recorded(out, "mavguide/rocket1/state"):
            sender.mav.heartbeat_send(9, 0, 1 | 128, 6 << 16, 4, 3)
            for _ in range(10):
                sender.mav.local_position_ned_send(n * 20, 10.0, 20.0, -30.0, 1.0, 2.0, -3.0)
                n += 1
                time.sleep(0.01)
            sender.mav.extended_sys_state_send(0, 2)
        assert recorded(out, "mavguide/rocket1/state"), bridge.err_path.read_text()
        sender.mav.extended_sys_state_send(0, 1)
        time.sleep(0.5)
    finally:
        sender.close()
    stop(bridge, signal.SIGTERM)
    report = stop(logger)
    records = jsonl(out)
    states = [r["payload"] for r in records if r["key"] == "mavguide/rocket1/state"]
    assert states and states[-1]["pos_enu"] == [20.0, 10.0, 30.0]
    assert states[-1]["pos_ned"] == [10.0, 20.0, -30.0]
    assert states[-1]["armed"] is True and states[-1]["mode"] == "OFFBOARD"
    assert states[-1]["schema"] == 1
    events = [r["payload"]["event"] for r in records if r["key"] == "mavguide/rocket1/event"]
    assert events[:3] == ["connected", "armed", "mode"] and "landed" in events
    # A state per LOCAL_POSITION_NED once the vehicle is known (after its heartbeat).
    raw = report["counts"]["mavguide/rocket1/mavlink/LOCAL_POSITION_NED"]
    assert n >= raw >= len(states) > 0  # UDP sent before the bridge was up is lost
    assert scan_tlog((out / "rocket1.tlog").read_bytes())[0] == sum(
        c for k, c in report["counts"].items() if "/mavlink/" in k)
    check_files(out)


@pytest.mark.timeout(60)
def test_router_connects_two_clients(procs, tmp_path):
    port = free_port()
    out = tmp_path / "out"
    router = procs.start("router", "--zenoh-listen", f"tcp/127.0.0.1:{port}", name="router")
    endpoint = f"tcp/127.0.0.1:{port}"
    logger = procs.start("log", "--out", str(out), "--name", "L", "--zenoh-mode", "client",
                         "--zenoh-connect", endpoint, name="logger")
    client = isolated_config(port, listen=False, connect=True, mode="client")
    deadline = time.monotonic() + 20
    while True:  # a client's session opens only once the router is up
        try:
            tm = TelemetryPublisher("rocket1", client, expect_loggers=1, wait_timeout=20,
                                    name="pub")
            tm.open()
            break
        except Exception:
            assert time.monotonic() < deadline
            time.sleep(0.2)
    try:
        assert tm.loggers_ready
        for i in range(1000):
            tm.publish_json("state", {"t": i})
        assert tm.flush(10)
        assert wait_lines(out, 1000, 20) == 1000
    finally:
        tm.close()
    report = stop(logger)
    assert report["total"] == 1000
    assert seqs(jsonl(out), "pub") == list(range(1000))
    stop(router, signal.SIGTERM)


@pytest.mark.timeout(60)
def test_default_config_peers_meet_at_the_rendezvous(procs, tmp_path):
    # The embedded default (gossip on), on a private rendezvous port.
    port = free_port()
    cfg = default_config_dict(port)
    outs = [tmp_path / "a", tmp_path / "b"]
    loggers = [procs.logger(out, f"L{i}", cfg) for i, out in enumerate(outs)]
    with TelemetryPublisher("rocket1", zenoh.Config.from_json5(json.dumps(cfg)),
                            expect_loggers=2, wait_timeout=20, name="pub") as tm:
        assert tm.loggers_ready, tm.loggers()
        for i in range(500):
            tm.publish_json("state", {"t": i})
        assert tm.flush(10)
        for out in outs:
            assert wait_lines(out, 500, 20) == 500
    for proc, out in zip(loggers, outs, strict=True):
        stop(proc)
        assert seqs(jsonl(out), "pub") == list(range(500))
        assert "rendezvous" not in proc.err_path.read_text()  # one owns it, the other reaches it


@pytest.fixture
def plain_listener():
    """Another program (not Zenoh) listening on a TCP port: (its port, its process)."""
    code = ("import socket, sys, time\ns = socket.socket()\ns.bind(('127.0.0.1', 0))\ns.listen()\n"
            "print(s.getsockname()[1], flush=True)\ntime.sleep(120)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        yield int(proc.stdout.readline()), proc
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.timeout(60)
def test_a_plain_tcp_listener_on_the_rendezvous_is_reported(plain_listener, caplog):
    """Regression: with another program on the rendezvous port nobody met anybody and nothing was ever
    logged, without a word. Now the session says so within RENDEZVOUS_WAIT, and a publisher waiting
    for loggers names the cause."""
    from mavguide.telemetry.network.config import RENDEZVOUS_WAIT, default_config, open_session

    port, _ = plain_listener
    endpoint = f"tcp/127.0.0.1:{port}"
    opened = time.monotonic()
    session = open_session(default_config(port))
    try:
        while not any(endpoint in r.getMessage() for r in caplog.records):
            assert time.monotonic() - opened < RENDEZVOUS_WAIT + 2.0, caplog.text
            time.sleep(0.05)
        print(f"rendezvous warning after {time.monotonic() - opened:.2f} s")
    finally:
        session.close()
    assert "held by another program that is not a Zenoh peer" in caplog.text
    tm = TelemetryPublisher("rocket1", default_config(port), expect_loggers=1, wait_timeout=1.0)
    try:
        assert tm.open() is False
        assert tm.loggers_problem is not None and endpoint in tm.loggers_problem
    finally:
        tm.close()


@pytest.mark.timeout(60)
def test_a_bridge_expecting_loggers_names_the_unreachable_rendezvous(procs, plain_listener):
    port, _ = plain_listener
    cfg = procs.zenoh_file(default_config_dict(port), "bridge")
    bridge = procs.start("bridge", "--mavlink", f"udpin:127.0.0.1:{udp_port()}", "--expect-loggers", "1",
                         "--wait-timeout", "1", "--zenoh-config", cfg, name="bridge")
    deadline = time.monotonic() + 40
    while "publishing anyway" not in bridge.err_path.read_text():
        assert bridge.poll() is None and time.monotonic() < deadline, bridge.err_path.read_text()
        time.sleep(0.1)
    stop(bridge, signal.SIGTERM)
    lines = bridge.err_path.read_text().splitlines()
    waited = [line for line in lines if "publishing anyway" in line]
    assert f"tcp/127.0.0.1:{port} is held by another program" in waited[0], lines


@pytest.mark.timeout(60)
def test_malformed_payloads_are_logged_not_fatal(procs, tmp_path):
    port = free_port()
    out = tmp_path / "out"
    logger = procs.logger(out, "L", isolated_config_dict(port, listen=False, connect=True))
    with zenoh.open(isolated_config(port, listen=True, connect=False)) as session:
        deadline = time.monotonic() + 20
        while not list(session.liveliness().get("mavguide/@alive/logger/L/*", timeout=1)):
            assert time.monotonic() < deadline
            time.sleep(0.1)
        put = session.put
        block = zenoh.CongestionControl.BLOCK
        put("mavguide/rocket1/state", b"{not json", encoding="application/json",
            congestion_control=block)
        put("mavguide/rocket1/mavlink/HEARTBEAT", b"\xfd\x09garbage",
            encoding="application/x-mavlink", congestion_control=block)
        put("mavguide/rocket1/mavlink/HEARTBEAT", b"\xfe\x00\x00\x00\x00\x00\x00\x00",
            encoding="application/x-mavlink", congestion_control=block)  # whole, bad CRC
        put("mavguide/rocket1/state", b'{"t": 1}', encoding="application/json",
            congestion_control=block)
        put("mavguide/rocket1/raw", b"\xff\x00", congestion_control=block)
        assert wait_lines(out, 5, 20) == 5
    report = stop(logger)
    assert report["errors"] == {"mavguide/rocket1/state": 1,
                                "mavguide/rocket1/mavlink/HEARTBEAT": 2}
    records = jsonl(out)
    assert records[0]["error"].startswith("invalid JSON") and records[3]["payload"] == {"t": 1}
    assert records[4]["payload_hex"] == "ff00"
    # The fragment stayed out of the tlog; the whole (if undecodable) frame went in.
    assert scan_tlog((out / "rocket1.tlog").read_bytes()) == (1, 16)
    check_files(out)


@pytest.mark.timeout(30)
@pytest.mark.parametrize("args", [
    ["log"], ["log", "--out", "x", "--bogus"], ["log", "--out", "x", "--zenoh-mode", "nope"],
    ["log", "--out", "x", "--zenoh-config", "/nonexistent.json5"],
    ["log", "--out", "x", "--key", "a/**/**"], ["log", "--out", "x", "--name", "a/b"],
    ["bridge", "--vehicle", "v"], ["bridge", "--vehicle", "a b", "--mavlink", "udpin:127.0.0.1:9"],
    ["router", "--bogus"], ["router", "--zenoh-connect", "nonsense"],
    # Values once accepted (or exiting 1): a NaN flush interval, negative counts, an unwritable --out.
    ["log", "--out", "x", "--flush-interval", "nan"], ["log", "--out", "a-file/sub"],
    ["bridge", "--mavlink", "udpin:127.0.0.1:9", "--sysid", "-7"],
    ["bridge", "--mavlink", "udpin:127.0.0.1:9", "--expect-loggers", "-3"],
    ["bridge", "--mavlink", "udpin:127.0.0.1:9", "--wait-timeout", "nan", "--expect-loggers", "1"],
])
def test_bad_arguments_give_one_line_and_exit_2(args, tmp_path):
    (tmp_path / "a-file").write_text("")
    result = subprocess.run([*MAVGUIDE, *args], env=ENV, capture_output=True, text=True,
                            timeout=20, cwd=tmp_path)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "Traceback" not in result.stderr


def test_what_a_turn_publishes_together_leaves_as_the_turn_ends_in_order():
    """Inside ``together()`` the publishing thread's messages wait for the block's end (one hand-off a
    turn); another thread's pass as they come, and ``flush()`` inside the block delivers the block's."""
    port = free_port()
    got: list[tuple[str, float]] = []
    arrived = threading.Condition()

    def take(sample: zenoh.Sample) -> None:
        with arrived:
            got.append((str(sample.key_expr), time.monotonic()))
            arrived.notify_all()

    sub_cfg = isolated_config(port, listen=False, connect=True)
    with TelemetryPublisher("rocket1", isolated_config(port, listen=True, connect=False)) as tm, \
            zenoh.open(sub_cfg) as session, session.declare_subscriber("mavguide/rocket1/**", take):
        time.sleep(1.0)  # the subscriber's declaration reaches the publisher's session
        with tm.together():
            for i in range(5):
                tm.publish_json("state", {"t": float(i)})
            other = threading.Thread(target=tm.publish_json, args=("event", {"event": "x"}))
            other.start()
            other.join()
            with arrived:
                assert arrived.wait_for(lambda: len(got) == 1, 5.0)
            time.sleep(0.3)
            assert [key for key, _ in got] == ["mavguide/rocket1/event"]  # the block's five are held
            ended = time.monotonic()
        with arrived:
            assert arrived.wait_for(lambda: len(got) == 6, 5.0)
        assert all(at >= ended for _, at in got[1:])
        with tm.together():
            tm.publish_json("plan", {"T": 1.0})
            assert tm.flush(5.0)
            with arrived:
                assert arrived.wait_for(lambda: len(got) == 7, 5.0)
    assert [key.rsplit("/", 1)[1] for key, _ in got] == ["event", *["state"] * 5, "plan"]
