"""Authenticated telemetry: the shipped docs/zenoh-secure configs on a real router and logger.

A user without the publisher policy cannot write mavguide/rocket1/** into a logger's files,
nor pass for a logger with a liveliness token; an unknown user cannot connect at all; the
legitimate publisher's samples are logged. (Without these, a rogue peer wrote samples under
a spoofed publisher name into a logger's JSONL, CSV and tlog, and a fake logger token
satisfied --expect-loggers at once.) Every record of the logger's files names the session that
published it (Zenoh's source info: its zid, and the publisher's eid); the guest's forged
attachment and source info never reach them.
"""
from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest
import zenoh
from conftest import MAVGUIDE
from pymavlink.dialects.v20 import common as mavlink2

from mavguide.telemetry.publisher import TelemetryPublisher
from plant_sim.harness import child_env, free_port

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

SECURE = Path(__file__).resolve().parents[1] / "docs" / "zenoh-secure"
HEARTBEAT = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mavlink2.MAVLink(None, 1, 1))


def configs(tmp_path: Path, port: int) -> dict[str, Path]:
    """The shipped files on the test's own port, with a guest user (authenticated, no policy)."""
    endpoint = f"tcp/127.0.0.1:{port}"
    out = {}
    credentials = tmp_path / "credentials.txt"
    credentials.write_text((SECURE / "credentials.txt").read_text() + "guest:guest-password\n")
    for name in ("router", "node", "logger"):
        cfg = json.loads((SECURE / f"{name}.json5").read_text())
        if name == "router":
            cfg["listen"]["endpoints"] = [endpoint]
            cfg["transport"]["auth"]["usrpwd"]["dictionary_file"] = str(credentials)
        else:
            cfg["connect"]["endpoints"] = [endpoint]
        out[name] = tmp_path / f"{name}.json5"
        out[name].write_text(json.dumps(cfg))
    guest = json.loads(out["node"].read_text())
    guest["transport"]["auth"]["usrpwd"] = {"user": "guest", "password": "guest-password"}
    out["guest"] = tmp_path / "guest.json5"
    out["guest"].write_text(json.dumps(guest))
    stranger = json.loads(out["node"].read_text())
    stranger["transport"]["auth"]["usrpwd"] = {"user": "node", "password": "wrong"}
    out["stranger"] = tmp_path / "stranger.json5"
    out["stranger"].write_text(json.dumps(stranger))
    return out


def session(path: Path):
    return zenoh.open(zenoh.Config.from_file(str(path)))


def test_only_the_authorised_publisher_is_logged(tmp_path):
    files = configs(tmp_path, free_port())
    out = tmp_path / "log"
    router = subprocess.Popen([*MAVGUIDE, "router", "--zenoh-config", str(files["router"])], env=child_env(),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    logger = None
    try:
        time.sleep(1.0)
        logger = subprocess.Popen([*MAVGUIDE, "log", "--out", str(out), "--name", "L", "--zenoh-config",
                                   str(files["logger"])], env=child_env(), stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        with pytest.raises(zenoh.ZError):
            session(files["stranger"])  # a wrong password does not connect
        guest = session(files["guest"])
        guest_zid = guest.zid()
        try:
            token = guest.liveliness().declare_token("mavguide/@alive/logger/fake/0")
            # The real logger is one: a publisher expecting two is not fooled by the guest's token.
            with TelemetryPublisher("rocket1", zenoh.Config.from_file(str(files["node"])), expect_loggers=2,
                                    wait_timeout=3.0, name="doubter") as doubter:
                assert doubter.loggers_ready is False
            # The guest forges what a record says of its sender: the node's publisher name in the
            # attachment, and source info of its own (a zid is self-chosen).
            forged = guest.declare_publisher("mavguide/rocket1/state", encoding=zenoh.Encoding.APPLICATION_JSON)
            with TelemetryPublisher("rocket1", zenoh.Config.from_file(str(files["node"])), expect_loggers=1,
                                    wait_timeout=20.0, name="node") as tm:
                assert tm.loggers_ready
                node_zid = tm.zid
                for i in range(20):
                    tm.publish_json("state", {"i": i, "who": "node"})
                    tm.mavlink("HEARTBEAT", HEARTBEAT)
                    forged.put(json.dumps({"i": i, "who": "guest"}), attachment=f"node/{2 * i}".encode(),
                               source_info=zenoh.SourceInfo(forged.id, i))
                    time.sleep(0.02)
                time.sleep(1.0)
            token.undeclare()
        finally:
            guest.close()
    finally:
        if logger is not None:
            logger.send_signal(signal.SIGINT)
            logger.communicate(timeout=20)
        router.send_signal(signal.SIGINT)
        router.communicate(timeout=20)
    records = [json.loads(line) for line in (out / "telemetry.jsonl").read_text().splitlines()]
    states = [r["payload"] for r in records if r["key"] == "mavguide/rocket1/state"]
    assert [s["who"] for s in states] == ["node"] * 20, states[:3]
    assert_records_name(out, node_zid, guest_zid=str(guest_zid))


def assert_records_name(out: Path, zid: str, guest_zid: str) -> None:
    """Every record of every file names the legitimate publisher's session (and one publisher per key)."""
    from mavguide.telemetry.mcap_log import read_messages

    records = [json.loads(line) for line in (out / "telemetry.jsonl").read_text().splitlines()]
    assert len(records) == 40 and {r["zid"] for r in records} == {zid} != {guest_zid}
    eids = {key: {r["eid"] for r in records if r["key"] == key} for key in {r["key"] for r in records}}
    assert all(len(e) == 1 and isinstance(next(iter(e)), int) for e in eids.values()), eids
    rows = (out / "rocket1.state.csv").read_text().splitlines()
    assert rows[0].split(",")[-3:] == ["zid", "eid", "extra"]
    assert [row.split(",")[-3:-1] for row in rows[1:]] == [[zid, str(*eids["mavguide/rocket1/state"])]] * 20
    messages = [(channel.topic, channel.metadata) for _, channel, _ in read_messages(out / "telemetry.mcap")]
    assert len(messages) >= 60  # states (and their view channels), heartbeats, frames
    assert {m["zenoh.zid"] for _, m in messages} == {zid}
    assert {m["zenoh.eid"] for t, m in messages if t == "mavguide/rocket1/state"} == \
        {str(*eids["mavguide/rocket1/state"])}
