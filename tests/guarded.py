"""The attack on a guarded Zenoh router that the ACL and mTLS tests share.

A router and a real ``mavguide log`` run with the given configs; a guest session
(authenticated, no policy) declares a fake logger token and puts under
``mavguide/rocket1/**`` beside the legitimate node. Returns the states the logger
wrote to its JSONL, so the caller can check that only the node's are there.
"""
from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import zenoh
from conftest import MAVGUIDE

from mavguide.telemetry.publisher import TelemetryPublisher
from plant_sim.harness import child_env

SAMPLES = 20


def _stop(process: subprocess.Popen) -> None:
    process.send_signal(signal.SIGINT)
    process.communicate(timeout=20)


def guarded_router(router_cfg: Path, cwd: Path) -> subprocess.Popen:
    """A ``mavguide router`` with ``router_cfg``, given a second to listen."""
    router = subprocess.Popen([*MAVGUIDE, "router", "--zenoh-config", str(router_cfg)], cwd=cwd, env=child_env(),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(1.0)
    return router


def attack_and_log(router: subprocess.Popen, logger_cfg: Path, node_cfg: Path, guest_cfg: Path, out: Path,
                   cwd: Path, before_guest=None) -> list[dict]:
    """Run the logger, the guest's forgeries and the node's samples; stop both processes; the states logged.

    ``before_guest()`` runs first, with the router and logger up (e.g. sessions that must fail to connect).
    """
    logger = subprocess.Popen([*MAVGUIDE, "log", "--out", str(out), "--name", "L", "--zenoh-config",
                               str(logger_cfg)], cwd=cwd, env=child_env(), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    try:
        if before_guest is not None:
            before_guest()
        guest = zenoh.open(zenoh.Config.from_file(str(guest_cfg)))
        try:
            token = guest.liveliness().declare_token("mavguide/@alive/logger/fake/0")
            # The real logger is one: a publisher expecting two is not fooled by the guest's token.
            with TelemetryPublisher("rocket1", zenoh.Config.from_file(str(node_cfg)), expect_loggers=2,
                                    wait_timeout=3.0, name="doubter") as doubter:
                assert doubter.loggers_ready is False
            with TelemetryPublisher("rocket1", zenoh.Config.from_file(str(node_cfg)), expect_loggers=1,
                                    wait_timeout=20.0, name="node") as tm:
                assert tm.loggers_ready
                for i in range(SAMPLES):
                    tm.publish_json("state", {"i": i, "who": "node"})
                    guest.put("mavguide/rocket1/state", json.dumps({"i": i, "who": "guest"}),
                              encoding=zenoh.Encoding.APPLICATION_JSON)
                    time.sleep(0.02)
                time.sleep(1.0)
            token.undeclare()
        finally:
            guest.close()
    finally:
        _stop(logger)
        _stop(router)
    records = [json.loads(line) for line in (out / "telemetry.jsonl").read_text().splitlines()]
    return [r["payload"] for r in records if r["key"] == "mavguide/rocket1/state"]
