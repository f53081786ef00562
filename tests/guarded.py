"""The attack on a guarded Zenoh router that the ACL and mTLS tests share.

A ``mavguide router`` and a real ``mavguide log`` run with the given configs; a
guest session (admitted, but with no policy) declares a fake logger token and puts
under ``mavguide/rocket1/**`` beside the legitimate node, forging what a record
says of its sender (the node's publisher name in the attachment, source info of
its own). The caller checks the logger's files with :func:`assert_only_the_node`.
"""
from __future__ import annotations

import json
import re
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh
from conftest import MAVGUIDE
from pymavlink.dialects.v20 import common as mavlink2
from support.net import wait_listening

from mavguide.launcher import child_env
from mavguide.telemetry.publish.publisher import TelemetryPublisher

SAMPLES = 20
HEARTBEAT = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mavlink2.MAVLink(None, 1, 1))


@dataclass(frozen=True)
class Attack:
    out: Path  # the logger's folder
    node_zid: str
    guest_zid: str


def _stop(process: subprocess.Popen) -> None:
    process.send_signal(signal.SIGINT)
    process.communicate(timeout=20)


def _router_port(router_cfg: Path) -> int:
    """The port of the router's listen endpoint."""
    return int(re.search(r'"(?:tls|tcp)/127\.0\.0\.1:(\d+)"', router_cfg.read_text()).group(1))


def _start(args: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([*MAVGUIDE, *args], cwd=cwd, env=child_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _forge_beside_the_node(guest: zenoh.Session, node_cfg: Path) -> str:
    token = guest.liveliness().declare_token("mavguide/@alive/logger/fake/0")
    # The real logger is one: a publisher expecting two is not fooled by the guest's token.
    with TelemetryPublisher("rocket1", zenoh.Config.from_file(str(node_cfg)), expect_loggers=2,
                            wait_timeout=3.0, name="doubter") as doubter:
        assert doubter.loggers_ready is False
    forged = guest.declare_publisher("mavguide/rocket1/state", encoding=zenoh.Encoding.APPLICATION_JSON)
    with TelemetryPublisher("rocket1", zenoh.Config.from_file(str(node_cfg)), expect_loggers=1,
                            wait_timeout=20.0, name="node") as tm:
        assert tm.loggers_ready
        for i in range(SAMPLES):
            tm.publish_json("state", {"i": i, "who": "node"})
            tm.mavlink("HEARTBEAT", HEARTBEAT)
            forged.put(json.dumps({"i": i, "who": "guest"}), attachment=f"node/{2 * i}".encode(),
                       source_info=zenoh.SourceInfo(forged.id, i))
            time.sleep(0.02)
        time.sleep(1.0)
        node_zid = tm.zid
    token.undeclare()
    return node_zid


def attack(router_cfg: Path, logger_cfg: Path, node_cfg: Path, guest_cfg: Path, out: Path, cwd: Path,
           before_guest=None) -> Attack:
    """Run the router, the logger, the guest's forgeries and the node's samples; stop everything.

    ``before_guest()`` runs once the router and logger are up (e.g. sessions that must fail to connect).
    """
    router = _start(["router", "--zenoh-config", str(router_cfg)], cwd)
    logger = None
    try:
        # the sessions that must be refused are refused by a router that listens, and the guest
        # does not race its start (a fixed second was too short for a router on a loaded machine)
        wait_listening(_router_port(router_cfg), process=router)
        logger = _start(["log", "--out", str(out), "--name", "L", "--zenoh-config", str(logger_cfg)], cwd)
        if before_guest is not None:
            before_guest()
        guest = zenoh.open(zenoh.Config.from_file(str(guest_cfg)))
        try:
            guest_zid = str(guest.zid())
            node_zid = _forge_beside_the_node(guest, node_cfg)
        finally:
            guest.close()
    finally:
        if logger is not None:
            _stop(logger)
        _stop(router)
    return Attack(out, node_zid, guest_zid)


def assert_only_the_node(result: Attack) -> None:
    """Only the node's samples were logged, and every record of every file names its session."""
    from support.mcapfile import read_messages

    out, zid = result.out, result.node_zid
    records = [json.loads(line) for line in (out / "telemetry.jsonl").read_text().splitlines()]
    states = [r["payload"] for r in records if r["key"] == "mavguide/rocket1/state"]
    assert [s["who"] for s in states] == ["node"] * SAMPLES, states[:3]
    assert len(records) == 2 * SAMPLES and {r["zid"] for r in records} == {zid} != {result.guest_zid}
    eids = {key: {r["eid"] for r in records if r["key"] == key} for key in {r["key"] for r in records}}
    assert all(len(e) == 1 and isinstance(next(iter(e)), int) for e in eids.values()), eids
    rows = (out / "rocket1.state.csv").read_text().splitlines()
    assert rows[0].split(",")[-3:] == ["zid", "eid", "extra"]
    assert [row.split(",")[-3:-1] for row in rows[1:]] == [[zid, str(*eids["mavguide/rocket1/state"])]] * SAMPLES
    messages = [(channel.topic, channel.metadata) for _, channel, _ in read_messages(out / "telemetry.mcap")]
    assert len(messages) >= 3 * SAMPLES  # states (and their view channels), heartbeats, frames
    assert {m["zenoh.zid"] for _, m in messages} == {zid}
    assert {m["zenoh.eid"] for t, m in messages if t == "mavguide/rocket1/state"} == \
        {str(*eids["mavguide/rocket1/state"])}
