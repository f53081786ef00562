"""The README's own snippets and multi-machine commands, run as written (on loopback)."""
import json
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from support.net import wait_listening
from support.plant import PlantProcess

from mavguide.launcher import child_env, free_port, free_udp_port

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def free_tcp_port() -> int:
    return free_port(socket.SOCK_STREAM)


def start(args, **kw):
    return subprocess.Popen([sys.executable, "-m", "mavguide", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=child_env(), cwd=ROOT, **kw)


def stop(proc, sig=signal.SIGINT, timeout=10):
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            return proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
    return proc.communicate()


def test_the_subscriber_snippet_prints_the_states(tmp_path):
    snippet = re.search(r"```python\n(.*?)```", README, re.S).group(1)
    script = tmp_path / "subscriber.py"
    script.write_text(snippet)
    sub = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, env=child_env(), cwd=ROOT)
    try:
        from mavguide.telemetry.network.config import default_config
        from mavguide.telemetry.publish.publisher import TelemetryPublisher

        with TelemetryPublisher("readme1", default_config()) as tm:
            for k in range(40):  # for 4 s: the subscriber's session needs a moment to join
                tm.publish_json("state", {"t": k * 0.1, "pos_enu": [0.0, 0.0, 100.0 - k]})
                time.sleep(0.1)
    finally:
        out, err = stop(sub)
    assert "mavguide/readme1/state" in out, err[-2000:]
    assert "pos_enu" in out


def test_the_several_machines_commands_on_loopback(tmp_path):
    """As README says: the router first, then its clients (a client that finds no router exits)."""
    port = free_tcp_port()
    router = start(["router", "--zenoh-listen", f"tcp/127.0.0.1:{port}"])
    wait_listening(port, timeout=60.0)
    logger = start(["log", "--zenoh-mode", "client", "--zenoh-connect", f"tcp/127.0.0.1:{port}",
                    "--out", str(tmp_path / "logs")])
    try:
        with PlantProcess(["--lockstep", "--exit-on-touchdown", "--wind", "uni", "--seed", "2"]) as plant:
            node = subprocess.run(
                [sys.executable, "-m", "mavguide", "node", "--mavlink", f"udpin:127.0.0.1:{plant.offboard_port}",
                 "--json", "--expect-loggers", "1", "--zenoh-mode", "client", "--zenoh-connect",
                 f"tcp/127.0.0.1:{port}"], capture_output=True, text=True, timeout=120, env=child_env(), cwd=ROOT)
        assert node.returncode == 0, node.stderr[-2000:]
        assert "logger(s) expected" not in node.stderr  # the handshake went through the router
        summary = json.loads(node.stdout.strip().splitlines()[-1])
        time.sleep(1.0)  # let the last samples reach the logger
    finally:
        out, _ = stop(logger)
        stop(router)
    report = json.loads(out.strip().splitlines()[-1])
    assert report["counts"]["mavguide/rocket1/setpoint"] == summary["setpoints_sent"]
    assert report["counts"]["mavguide/rocket1/event"] >= 3


def test_the_faulty_link_commands_on_loopback():
    """The README's 'Flying through a real link' commands, on free ports: the node lands through the proxy."""
    block = re.search(r"## Flying through a real link.*?```sh\n(.*?)```", README, re.S).group(1)
    assert "--delay-ms 20 --loss 0.05 --reorder 0.1" in block
    vehicle_side, node_port = free_udp_port(), free_udp_port()
    plant = start(["plant-sim", "--speedup", "5", "--offboard", f"127.0.0.1:{vehicle_side}", "--exit-on-touchdown"])
    proxy = start(["link-proxy", "--vehicle-side", f"127.0.0.1:{vehicle_side}", "--node", f"127.0.0.1:{node_port}",
                   "--delay-ms", "20", "--loss", "0.05", "--reorder", "0.1", "--seed", "4"])
    try:
        node = subprocess.run([sys.executable, "-m", "mavguide", "node", "--mavlink", f"udpin:127.0.0.1:{node_port}",
                               "--json", "--no-telemetry"], capture_output=True, text=True, timeout=150,
                              env=child_env(), cwd=ROOT)
    finally:
        stop(proxy)
        stop(plant, signal.SIGTERM)
    assert node.returncode == 0, node.stderr[-2000:]
    summary = json.loads(node.stdout.strip().splitlines()[-1])
    assert summary["outcome"] == "landed" and summary["eps_source"] == "vehicle"
    assert summary["eps_r"] < 0.1 and summary["eps_v"] < 0.1
