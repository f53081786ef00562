"""The MCAP file and the complete logs of a demo landing, read back with the ``mcap`` reader
and pymavlink's log tools."""
from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from foxglove import messages as fm
from mcap.reader import make_reader
from support.mcapfile import read_messages
from support.telemetry import ENV, MAVGUIDE, jsonl

from mavguide.defaults import HOME
from mavguide.telemetry.live.view import TRAJECTORY_PIECE

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
VEHICLE = "mavguide/rocket1/"


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("demo")
    run = subprocess.run([*MAVGUIDE, "demo", "--out", str(out), "--seed", "3", "--zenoh-isolated", "--no-plots"],
                         capture_output=True, text=True, timeout=240, env=ENV, cwd=ROOT)
    assert run.returncode == 0, run.stderr[-3000:]
    (folder,) = [p for p in out.iterdir() if p.is_dir()]
    (folder / "demo.out").write_text(run.stdout)
    return folder


def ns(seconds: float) -> int:
    return int(seconds * 1e9)


@pytest.mark.timeout(300)
def test_demo_mcap_holds_every_channel_schema_and_message_of_the_jsonl(demo_run):
    summary = json.loads((demo_run / "summary.json").read_text())
    mcap_path = Path(summary["mcap"])
    assert mcap_path == demo_run / "telemetry" / "telemetry.mcap"
    assert str(mcap_path) in (demo_run / "demo.out").read_text()  # the printed table names it
    lines = jsonl(demo_run / "telemetry")
    # The indexed reader (summary, footer): a cleanly stopped logger finished the file.
    with open(mcap_path, "rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert stats.message_count > len(lines)
    got: dict[str, list] = {}
    kinds: dict[str, tuple] = {}
    for schema, channel, message in read_messages(mcap_path):
        got.setdefault(channel.topic, []).append(message)
        kinds[channel.topic] = (channel.message_encoding, schema.name if schema else None,
                                schema.encoding if schema else None)
    assert stats.message_count == sum(len(v) for v in got.values())
    json_keys = {r["key"] for r in lines if "frame" not in r}
    mavlink_keys = {r["key"] for r in lines if "frame" in r}
    assert json_keys >= {VEHICLE + t for t in ("state", "setpoint", "plan", "event")}
    # One channel per JSON topic: its schema, every payload as logged, both times, the sequence.
    for key in json_keys:
        topic = key[len(VEHICLE):]
        assert kinds[key] == ("json", f"mavguide.{topic}", "jsonschema")
        records = [r for r in lines if r["key"] == key]
        assert [json.loads(m.data) for m in got[key]] == [r["payload"] for r in records]
        # Lockstep: the log time is the vehicle's clock (never going back), the publish time the wall's.
        assert [m.log_time for m in got[key]] == sorted(m.log_time for m in got[key])
        assert [m.publish_time for m in got[key]] == [ns(r["ts"]) for r in records]
        assert [m.sequence for m in got[key]] == [int(r["src"].rsplit("/", 1)[1]) for r in records]
    # The decoded MAVLink per message name, and every raw frame on its own channel, in order.
    for key in mavlink_keys:
        name = key.rsplit("/", 1)[1]
        assert kinds[key] == ("json", f"mavlink.{name}", "jsonschema")
        assert [json.loads(m.data) for m in got[key]] == [r["payload"] for r in lines if r["key"] == key]
    frames = [r for r in lines if "frame" in r]
    assert kinds[VEHICLE + "mavlink_frames"] == ("mavlink", None, None)
    assert [m.data.hex() for m in got[VEHICLE + "mavlink_frames"]] == [r["frame"] for r in frames]
    # Foxglove's well-known schemas, derived from every state.
    states = [r for r in lines if r["key"] == VEHICLE + "state"]
    for topic, name in (("view/transform", "foxglove.FrameTransform"), ("view/pose", "foxglove.PoseInFrame"),
                        ("view/fix", "foxglove.LocationFix"), ("view/scene", "foxglove.SceneUpdate")):
        assert kinds[VEHICLE + topic] == ("protobuf", name, "protobuf")
    for topic in ("view/transform", "view/pose", "view/fix"):
        assert [m.log_time for m in got[VEHICLE + topic]] == [m.log_time for m in got[VEHICLE + "state"]]
    # The fix of the last state, on the pad: the plant's home, to the encoding's last bit.
    last = states[-1]
    lat0, lon0, alt0 = HOME
    east, north, up = last["payload"]["pos_enu"]
    vx, vy, vz = last["payload"]["vel_enu"]
    radius = 6378137.0
    last_ns = got[VEHICLE + "state"][-1].log_time
    expected = fm.LocationFix(timestamp=fm.Timestamp(last_ns // 10**9, last_ns % 10**9),
                              frame_id="rocket1", latitude=lat0 + math.degrees(north / radius),
                              longitude=lon0 + math.degrees(east / (radius * math.cos(math.radians(lat0)))),
                              altitude=alt0 + up, velocity=fm.Vector3(x=vx, y=vy, z=vz))
    assert abs(north) < 1e-3 and abs(east) < 1e-3  # landed within a millimetre: the home itself
    assert got[VEHICLE + "view/fix"][-1].data == expected.encode()
    # The scene: a trajectory piece every TRAJECTORY_PIECE - 1 states after the first, one path per plan.
    plans_after_first_state = sum(1 for r in lines[lines.index(states[0]):]
                                  if r["key"] == VEHICLE + "plan" and r["payload"].get("T"))
    pieces = 1 + (len(states) - TRAJECTORY_PIECE) // (TRAJECTORY_PIECE - 1)
    assert len(got[VEHICLE + "view/scene"]) == pieces + plans_after_first_state
    expected_topics = json_keys | mavlink_keys | {VEHICLE + t for t in ("mavlink_frames", "view/transform",
                                                                          "view/pose", "view/fix", "view/scene")}
    assert set(got) == expected_topics


def test_demo_mcap_spans_the_flight_on_the_vehicles_clock(demo_run):
    """A lockstep flight's MCAP plays at the flight's own pace: its log times span the vehicle's clock
    (``time_boot_ms`` from first to last frame), while the publish times keep the wall time."""
    lines = jsonl(demo_run / "telemetry")
    boot_ms = [r["payload"]["time_boot_ms"] for r in lines
               if "frame" in r and isinstance(r["payload"], dict) and "time_boot_ms" in r["payload"]]
    flight_s = (max(boot_ms) - min(boot_ms)) / 1000
    messages = [m for _, _, m in read_messages(demo_run / "telemetry" / "telemetry.mcap")]
    span_s = (max(m.log_time for m in messages) - min(m.log_time for m in messages)) / 1e9
    assert abs(span_s - flight_s) < 0.5, (span_s, flight_s)
    touchdown_t = json.loads((demo_run / "summary.json").read_text())["touchdown"]["t"]
    assert touchdown_t - 1 < span_s < touchdown_t + 5
    wall = {ns(r["rx"] if r["ts"] is None else r["ts"]) for r in lines}
    assert {m.publish_time for m in messages} <= wall


def test_demo_logs_hold_the_flight_to_disarm_and_on_ground(demo_run):
    """Issue 16 item 4: the flight's end is in the JSONL and the tlog (touchdown text, disarmed, ON_GROUND)."""
    from pymavlink import mavutil

    lines = jsonl(demo_run / "telemetry")
    texts = [r["payload"]["text"] for r in lines if r["key"] == VEHICLE + "mavlink/STATUSTEXT"]
    assert any(t.startswith("Touchdown") for t in texts)
    conn = mavutil.mavlink_connection(str(demo_run / "telemetry" / "rocket1.tlog"), dialect="common")
    heartbeats, landed, stamps = [], [], []
    while (msg := conn.recv_match()) is not None:
        stamps.append(msg._timestamp)
        if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 1:
            heartbeats.append(msg.base_mode)
        elif msg.get_type() == "EXTENDED_SYS_STATE":
            landed.append(msg.landed_state)
    conn.close()
    assert heartbeats[-1] & 128 == 0 and any(b & 128 for b in heartbeats)  # armed in flight, disarmed at the end
    assert landed[-1] == 1  # MAV_LANDED_STATE_ON_GROUND
    # Lockstep: the tlog's clock is the vehicle's, so the log lasts as long as the flight.
    touchdown_t = json.loads((demo_run / "summary.json").read_text())["touchdown"]["t"]
    assert touchdown_t - 1 < stamps[-1] - stamps[0] < touchdown_t + 5
    assert stamps == sorted(stamps)


def log_tool(name: str, tlog: Path) -> str:
    out = subprocess.run([sys.executable, str(BIN / name), str(tlog)], capture_output=True, text=True,
                         timeout=120, env=ENV, cwd=tlog.parent)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_mavflightmodes_sees_the_flight_in_vehicle_time(demo_run):
    tlog = demo_run / "telemetry" / "rocket1.tlog"
    out = log_tool("mavflightmodes.py", tlog)
    stamps = [int(s) for s in re.findall(r"MAV\.timestamp=(\d+)", out)]
    touchdown_t = json.loads((demo_run / "summary.json").read_text())["touchdown"]["t"]
    # Mode changes seen over tens of seconds of a flight that took a few seconds of wall time: the
    # vehicle's clock, with PX4's mode names.
    assert len(stamps) >= 2 and 10 < stamps[-1] - stamps[0] < touchdown_t + 5, out
    assert "OFFBOARD" in out and "Mode(" not in out, out
    # Its "Time per mode" is not checked: with the generic identity the node's own heartbeats
    # read as mode changes, and it extrapolates the last mode from the file size.
    assert "Time per mode" in out


def test_mavflighttime_and_mavtogpx_see_the_track(demo_run):
    """The plant's GPS_RAW_INT gives the log tools a flight: its time in air and its track."""
    tlog = demo_run / "telemetry" / "rocket1.tlog"
    counts = Counter(r["key"].rsplit("/", 1)[1] for r in jsonl(demo_run / "telemetry") if "frame" in r)
    assert counts["GPS_RAW_INT"] > 0
    out = log_tool("mavflighttime.py", tlog)
    minutes, seconds = map(int, re.search(r"Total time in air: (\d+):(\d+)", out).groups())
    touchdown_t = json.loads((demo_run / "summary.json").read_text())["touchdown"]["t"]
    assert abs(60 * minutes + seconds - touchdown_t) < 5, out
    gpx = log_tool("mavtogpx.py", tlog)
    points = int(re.search(r"with (\d+) points", gpx).group(1))
    assert points >= counts["GPS_RAW_INT"] // 2


def test_the_shipped_foxglove_layout_names_channels_and_fields_of_a_demo(demo_run):
    """Every message path of the layout is a channel of the demo's MCAP and a field its samples hold."""
    layout = json.loads((ROOT / "mavguide" / "telemetry" / "live" / "foxglove_layout.json").read_text())
    text = json.dumps(layout)
    topics = {c.topic for _, c, _ in read_messages(demo_run / "telemetry" / "telemetry.mcap")}
    lines = jsonl(demo_run / "telemetry")
    paths = re.findall(r'\\"(mavguide/[^"\\]+)\\"(?:\{event==\\"(\w+)\\"\})?((?:\.\w+|\[\d+\])*)', text)
    assert len(paths) >= 10
    for topic, event, fields in paths:
        assert topic in topics, topic
        samples = [r["payload"] for r in lines if r["key"] == topic
                   and (not event or r["payload"].get("event") == event)]
        assert samples, (topic, event)
        for part in re.findall(r"\.(\w+)|\[(\d+)\]", fields):
            samples = [s[part[0]] if part[0] else s[int(part[1])] for s in samples
                       if (part[0] and isinstance(s, dict) and s.get(part[0]) is not None)
                       or (part[1] and isinstance(s, list))]
            assert samples, (topic, fields)
    for topic in re.findall(r'"(mavguide/rocket1/view/\w+)"', text):
        assert topic in topics, topic
