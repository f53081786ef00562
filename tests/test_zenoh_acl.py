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
from pathlib import Path

import pytest
import zenoh
from guarded import assert_only_the_node, attack

from mavguide.launcher import free_port

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

SECURE = Path(__file__).resolve().parents[1] / "docs" / "zenoh-secure"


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


def test_only_the_authorised_publisher_is_logged(tmp_path):
    files = configs(tmp_path, free_port())

    def a_wrong_password_does_not_connect():
        with pytest.raises(zenoh.ZError):
            zenoh.open(zenoh.Config.from_file(str(files["stranger"])))

    result = attack(files["router"], files["logger"], files["node"], files["guest"], tmp_path / "log", tmp_path,
                    before_guest=a_wrong_password_does_not_connect)
    assert_only_the_node(result)
