"""`mavguide foxglove`: a real WebSocket client speaking foxglove.websocket.v1 watches a real flight
(plant_sim and the guidance node in lockstep, the node's telemetry over Zenoh)."""
from __future__ import annotations

import json
import os
import re
import signal
import socket
import ssl
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support.telemetry import ENV, MAVGUIDE, free_port
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from mavguide.certificates import loopback_certificate
from mavguide.defaults import DEMO_R0, DEMO_V0
from mavguide.launcher import free_port as harness_free_port
from mavguide.telemetry.live.origin import OriginGate
from mavguide.telemetry.network.config import isolated_config, isolated_config_dict
from mavguide.telemetry.publish.publisher import TelemetryPublisher

ROOT = Path(__file__).resolve().parents[1]
# foxglove-sdk 0.30 speaks foxglove.sdk.v1, the successor of foxglove.websocket.v1 (the same
# messages and opcodes); it refuses a client that offers only the older name. The client offers both.
SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
MESSAGE_DATA = 0x01  # binary opcode: subscription id (u32), log time (u64), payload
DRAIN = 2.0  # s of quiet after the node exits: what the server still queues for this client is read


def start(args: list[str], log: Path, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([*MAVGUIDE, *args], env=ENV, cwd=ROOT, stderr=open(log, "w"), **kwargs)


def wait_for_text(path: Path, text: str, proc: subprocess.Popen, timeout: float = 30) -> None:
    deadline = time.monotonic() + timeout
    while text not in path.read_text():
        assert proc.poll() is None and time.monotonic() < deadline, path.read_text()
        time.sleep(0.05)


@pytest.mark.timeout(180)
def test_a_foxglove_client_receives_the_state_during_a_flight(tmp_path):
    zport, wsport, mav_port = free_port(), free_port(), harness_free_port(socket.SOCK_DGRAM)
    server_cfg = tmp_path / "server.json5"
    server_cfg.write_text(json.dumps(isolated_config_dict(zport, listen=True, connect=False)))
    node_cfg = tmp_path / "node.json5"
    node_cfg.write_text(json.dumps(isolated_config_dict(zport, listen=False, connect=True)))
    procs = []
    try:
        server = start(["foxglove", "--port", str(wsport), "--zenoh-config", str(server_cfg)],
                       tmp_path / "server.err", stdout=subprocess.PIPE, text=True)
        procs.append(server)
        wait_for_text(tmp_path / "server.err", "serving", server)
        with connect(f"ws://127.0.0.1:{wsport}", subprotocols=SUBPROTOCOLS, open_timeout=10) as ws:
            assert ws.subprotocol in SUBPROTOCOLS
            info = json.loads(ws.recv(timeout=10))
            assert info["op"] == "serverInfo"
            procs.append(start(["plant-sim", "--r0", *map(str, DEMO_R0), "--v0", *map(str, DEMO_V0),
                                "--wind", "none", "--offboard", f"127.0.0.1:{mav_port}", "--gcs", "127.0.0.1:9",
                                "--exit-on-touchdown", "--lockstep"], tmp_path / "plant.err",
                               stdout=subprocess.DEVNULL))
            procs.append(start(["node", "--mavlink", f"udpin:127.0.0.1:{mav_port}", "--json", "--vehicle",
                                "rocket1", "--zenoh-config", str(node_cfg)], tmp_path / "node.err",
                               stdout=subprocess.DEVNULL))
            channels: dict[int, dict] = {}
            subscribed: dict[int, str] = {}
            states: list[dict] = []
            kinds: set[str] = set()
            statuses: list[dict] = []
            deadline = time.monotonic() + 120
            quiet = None  # since when nothing came after the node's exit (a busy client reads behind the flight)
            while time.monotonic() < deadline and (quiet is None or time.monotonic() - quiet < DRAIN):
                done = procs[2].poll() is not None
                try:
                    frame = ws.recv(timeout=0.25)
                except TimeoutError:
                    quiet = quiet or (time.monotonic() if done else None)
                    continue
                quiet = None
                if isinstance(frame, str):
                    message = json.loads(frame)
                    if message["op"] == "advertise":
                        new = [c for c in message["channels"] if c["id"] not in channels]
                        channels.update({c["id"]: c for c in new})
                        subs = [{"id": 100 + c["id"], "channelId": c["id"]} for c in new]
                        subscribed.update({s["id"]: channels[s["channelId"]]["topic"] for s in subs})
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    elif message["op"] == "status":
                        statuses.append(message)
                    continue
                assert frame[0] == MESSAGE_DATA
                sub_id, log_ns = struct.unpack_from("<IQ", frame, 1)
                topic = subscribed[sub_id]
                kinds.add(topic)
                if topic == "mavguide/rocket1/state":
                    states.append(json.loads(frame[13:]))
                    assert abs(log_ns / 1e9 - time.time()) < 5
            assert procs[2].wait(30) == 0, (tmp_path / "node.err").read_text()[-2000:]
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait(10)
    by_topic = {c["topic"]: c for c in channels.values()}
    state = by_topic["mavguide/rocket1/state"]
    assert state["encoding"] == "json" and state["schemaName"] == "mavguide.state"
    assert "pos_enu" in json.loads(state["schema"])["properties"]
    assert by_topic["mavguide/rocket1/view/transform"]["schemaName"] == "foxglove.FrameTransform"
    assert by_topic["mavguide/rocket1/view/fix"]["schemaName"] == "foxglove.LocationFix"
    assert by_topic["mavguide/rocket1/view/scene"]["schemaName"] == "foxglove.SceneUpdate"
    # The flight, as it flew: hundreds of states, descending from the start to the pad.
    assert len(states) > 200, len(states)
    altitudes = [s["pos_enu"][2] for s in states]
    assert altitudes[0] > 1000 and altitudes[-1] < 1.0
    expected = {"mavguide/rocket1/setpoint", "mavguide/rocket1/view/transform", "mavguide/rocket1/mavlink_frames"}
    assert expected <= kinds, \
        (sorted(by_topic), sorted(kinds), statuses, (tmp_path / "server.err").read_text()[-3000:])


def test_bad_flags_give_one_line_and_exit_2(tmp_path):
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    try:
        for args in (["--port", "70000"], ["--bogus"], ["--key", "a/**/**"], ["--allow-origin", "https://a.b/c"],
                     ["--allow-origin", "null"],
                     ["--zenoh-config", "/nonexistent.json5"], ["--port", str(busy.getsockname()[1])]):
            out = subprocess.run([*MAVGUIDE, "foxglove", *args], capture_output=True, text=True, timeout=30,
                                 env=ENV, cwd=ROOT)
            assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, (args, out.stderr)
            assert "Traceback" not in out.stderr
    finally:
        busy.close()


def _advertised(url: str, origin: str | None, tm: TelemetryPublisher) -> set[str]:
    """The topics advertised to a client sending ``origin``, publishing states until one is."""
    with connect(url, subprotocols=SUBPROTOCOLS, origin=origin, open_timeout=10) as ws:
        assert json.loads(ws.recv(timeout=10))["op"] == "serverInfo"
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            tm.publish_json("state", {"t": 0.0, "pos_enu": [1.0, 2.0, 3.0]})
            try:
                message = json.loads(ws.recv(timeout=0.2))
            except TimeoutError:
                continue
            if message["op"] == "advertise":
                return {c["topic"] for c in message["channels"]}
    return set()


@pytest.mark.timeout(120)
def test_a_browser_page_of_another_site_cannot_read_the_telemetry(tmp_path):
    """Regression: the server checked no Origin, so any web page open in a browser on the machine read the
    telemetry over a cross-site WebSocket. Now only no Origin, this machine's pages and --allow-origin."""
    zport, wsport = free_port(), free_port()
    cfg = tmp_path / "server.json5"
    cfg.write_text(json.dumps(isolated_config_dict(zport, listen=True, connect=False)))
    server = start(["foxglove", "--port", str(wsport), "--zenoh-config", str(cfg),
                    "--allow-origin", "https://App.Foxglove.dev/"], tmp_path / "server.err",
                   stdout=subprocess.PIPE, text=True)
    url = f"ws://127.0.0.1:{wsport}"
    try:
        wait_for_text(tmp_path / "server.err", "serving", server)
        with TelemetryPublisher("rocket1", isolated_config(zport, listen=False, connect=True)) as tm:
            for foreign in ("https://evil.example", "http://localhost.evil.example", "null",
                            "https://app.foxglove.dev.evil.example"):
                with pytest.raises(InvalidStatus) as refused:
                    connect(url, subprotocols=SUBPROTOCOLS, origin=foreign, open_timeout=10)
                assert refused.value.response.status_code == 403
            for origin in (None, "http://localhost:3000", "http://127.0.0.1", "http://[::1]:8080",
                           "https://app.foxglove.dev"):
                assert "mavguide/rocket1/state" in _advertised(url, origin, tm), origin
        server.send_signal(signal.SIGINT)
        out, _ = server.communicate(timeout=30)
    finally:
        if server.poll() is None:
            server.kill()
            server.wait(10)
    assert server.returncode == 0, (tmp_path / "server.err").read_text()
    stats = json.loads(out.strip().splitlines()[-1])
    assert stats["origins_refused"] == 4 and stats["viewers"] == 5



TOPICS = 30  # new topics, each advertised to a viewer that subscribes as soon as it reads the advertisement


def _on_cpu(cpu: int, nice: int = 0):
    def pin() -> None:
        os.sched_setaffinity(0, {cpu})
        os.nice(nice)
    return pin


@pytest.mark.timeout(180)
def test_a_viewer_that_subscribes_at_once_gets_every_new_topic(tmp_path):
    """Regression: the SDK's server advertises a new channel before it records the channel for its viewers'
    subscriptions; a subscription arriving in between was refused ("Unknown channel ID") and that topic never
    reached the viewer (a loaded CI: no mavlink_frames during a flight). Here the server's main thread, which
    declares the channels, gets the CPU last (SCHED_IDLE, on one CPU with the server's other threads and a busy
    loop), so the viewer's subscription often comes in that moment unless the gate holds it."""
    zport, wsport = free_port(), free_port()
    cfg = tmp_path / "server.json5"
    cfg.write_text(json.dumps(isolated_config_dict(zport, listen=True, connect=False)))
    cpu = max(os.sched_getaffinity(0))
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"], preexec_fn=_on_cpu(cpu, nice=5))
    server = start(["foxglove", "--port", str(wsport), "--zenoh-config", str(cfg)], tmp_path / "server.err",
                   stdout=subprocess.DEVNULL, preexec_fn=_on_cpu(cpu))
    topics: dict[int, str] = {}  # subscription id -> topic
    received: set[str] = set()
    refused: set[str] = set()  # the server answered our subscription: no such channel
    try:
        wait_for_text(tmp_path / "server.err", "serving", server)
        os.sched_setscheduler(server.pid, os.SCHED_IDLE, os.sched_param(0))  # the main thread only
        with TelemetryPublisher("rocket1", isolated_config(zport, listen=False, connect=True)) as tm, \
                connect(f"ws://127.0.0.1:{wsport}", subprotocols=SUBPROTOCOLS, open_timeout=10) as ws:
            assert json.loads(ws.recv(timeout=10))["op"] == "serverInfo"
            deadline = time.monotonic() + 90
            published = 0.0
            while time.monotonic() < deadline and len(received | refused) < TOPICS:
                if time.monotonic() - published > 0.5:  # again: a channel's first message comes before any viewer
                    published = time.monotonic()  # (and the server is kept busy: its main thread does not sleep)
                    for i in range(TOPICS):
                        tm.publish_json(f"probe{i}", {"i": i})
                try:
                    frame = ws.recv(timeout=0.05)
                except TimeoutError:
                    continue
                if isinstance(frame, bytes):
                    received.add(topics[struct.unpack_from("<I", frame, 1)[0]])
                    continue
                message = json.loads(frame)
                if message["op"] == "advertise":
                    subs = [{"id": 100 + c["id"], "channelId": c["id"]} for c in message["channels"]]
                    topics.update({100 + c["id"]: c["topic"] for c in message["channels"]})
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                elif message["op"] == "status" and (unknown := re.fullmatch(r"Unknown channel ID: (\d+)",
                                                                             message["message"])):
                    refused.add(topics[100 + int(unknown[1])])
    finally:
        busy.kill()  # first: the server's main thread gets the CPU to exit once the loop is gone
        server.kill()
        for proc in (busy, server):
            proc.wait(30)
    assert not refused and len(received) == TOPICS, (sorted(refused), len(topics), len(received))


@pytest.mark.timeout(60)
def test_the_gate_holds_what_a_viewer_sends_while_a_channel_is_declared(tmp_path):
    """The fix's mechanism, deterministic: while OriginGate.held is held a viewer's bytes wait at the gate, and pass,
    unchanged, when it ends."""
    ca, cert, key = loopback_certificate()
    (tmp_path / "cert.pem").write_bytes(cert)
    (tmp_path / "key.pem").write_bytes(key)
    tls = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    tls.load_cert_chain(tmp_path / "cert.pem", tmp_path / "key.pem")
    with socket.create_server(("127.0.0.1", 0)) as backend:
        gate = OriginGate("127.0.0.1", 0, backend.getsockname()[1], ca, frozenset()).start()
        try:
            with socket.create_connection(("127.0.0.1", gate.port), timeout=10) as viewer:
                head = b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\n\r\n"
                viewer.sendall(head)
                backend.settimeout(10)
                with tls.wrap_socket(backend.accept()[0], server_side=True) as server:
                    server.settimeout(10)
                    got = b""
                    while len(got) < len(head):
                        got += server.recv(4096)
                    assert got == head
                    with gate.held:
                        viewer.sendall(b'{"op":"subscribe"}')
                        server.settimeout(0.5)
                        with pytest.raises(TimeoutError):
                            server.recv(4096)
                    server.settimeout(10)
                    assert server.recv(4096) == b'{"op":"subscribe"}'
        finally:
            gate.stop()


def test_a_gate_that_cannot_serve_says_so_at_start():
    """A gate whose socket cannot be served (here: closed under it) raises from start() (its thread
    died and start() waited for ever)."""
    import threading

    ca, _, _ = loopback_certificate()
    gate = OriginGate("127.0.0.1", 0, 1, ca, frozenset())
    gate._sock.close()
    outcome: list[BaseException | None] = []

    def start() -> None:
        try:
            gate.start()
            outcome.append(None)
        except BaseException as exc:  # noqa: BLE001 - what start() raised is the result
            outcome.append(exc)

    thread = threading.Thread(target=start, daemon=True)
    thread.start()
    thread.join(10)
    assert outcome and isinstance(outcome[0], OSError), outcome
    gate.stop()
