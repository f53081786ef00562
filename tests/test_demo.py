"""`mavguide demo` end to end: real plant, node and logger processes in lockstep."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mavguide.launcher import child_env

ROOT = Path(__file__).resolve().parents[1]


env = child_env


def our_processes(marker: str) -> list[str]:
    """Command lines of live processes that mention ``marker`` (the run folder)."""
    out = subprocess.run(["ps", "-eww", "-o", "args"], capture_output=True, text=True).stdout  # ww: whole lines
    return [line for line in out.splitlines() if marker in line and "ps -eww" not in line]


def test_demo_lands_and_writes_the_run_folder(tmp_path):
    out = subprocess.run([sys.executable, "-m", "mavguide", "demo", "--out", str(tmp_path), "--seed", "3",
                          "--zenoh-isolated"],
                         capture_output=True, text=True, timeout=240, env=env(), cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    (run,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    summary = json.loads((run / "summary.json").read_text())
    td = summary["touchdown"]
    assert td["event"] == "touchdown" and td["eps_r"] < 1e-3 and td["eps_v"] < 5e-3 and 30 < td["t"] < 60
    assert summary["node"]["landed"] and summary["node"]["plans"] > 100
    # The gust profile is the plant's, and the logger's files hold the flight.
    wind = json.loads((run / "wind.json").read_text())
    assert len(wind["w"]) == len(wind["t"]) + 1
    counts = summary["messages_logged"]
    # Lossless: one state per LOCAL_POSITION_NED the node received, one setpoint
    # record per setpoint it computed (keep-alive repeats are raw frames only).
    assert counts["mavguide/rocket1/state"] == counts["mavguide/rocket1/mavlink/LOCAL_POSITION_NED"]
    assert counts["mavguide/rocket1/setpoint"] == summary["node"]["setpoints_sent"]
    assert counts["mavguide/rocket1/mavlink/SET_POSITION_TARGET_LOCAL_NED"] >= summary["node"]["setpoints_sent"]
    lines = (run / "telemetry" / "telemetry.jsonl").read_text().splitlines()
    assert len(lines) == sum(counts.values())
    assert all(json.loads(line)["key"].startswith("mavguide/rocket1/") for line in lines)
    assert (run / "telemetry" / "rocket1.tlog").stat().st_size > 10_000
    for png in ("altitude_speed.png", "trajectory.png", "control.png", "replans.png"):
        assert (run / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for log in ("plant.log", "node.log", "logger.log"):
        assert (run / log).exists()
    assert "touchdown eps_r" in out.stdout and "run folder" in out.stdout
    assert our_processes(str(tmp_path)) == []


def test_ctrl_c_stops_every_process(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "mavguide", "demo", "--out", str(tmp_path), "--realtime",
                             "--no-plots", "--zenoh-isolated"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env(), cwd=ROOT)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            logs = list(tmp_path.glob("*/node.log"))
            if logs and "Scenario started" in logs[0].read_text():
                break
            time.sleep(0.1)
        else:
            pytest.fail("the real-time flight did not start")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err
    time.sleep(0.5)
    assert our_processes(str(tmp_path)) == []


def test_a_killed_demo_takes_its_children_with_it(tmp_path):
    """A demo killed (a timeout's SIGKILL: no clean-up runs) leaves no logger, plant or node running."""
    proc = subprocess.Popen([sys.executable, "-m", "mavguide", "demo", "--out", str(tmp_path), "--realtime",
                             "--no-plots", "--zenoh-isolated"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=env(), cwd=ROOT)
    try:
        deadline = time.monotonic() + 60
        while len(our_processes(str(tmp_path))) < 4 and time.monotonic() < deadline:
            time.sleep(0.1)
        children = our_processes(str(tmp_path))
        assert len(children) >= 4, children  # the demo, its logger, plant and node
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
        deadline = time.monotonic() + 10
        while our_processes(str(tmp_path)) and time.monotonic() < deadline:
            time.sleep(0.1)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert our_processes(str(tmp_path)) == []


def test_a_failing_part_is_named_with_its_log(tmp_path):
    out = subprocess.run([sys.executable, "-m", "mavguide", "demo", "--out", str(tmp_path), "--no-plots",
                          "--zenoh-isolated", "--r0", "0", "0", "45000", "--v0", "0", "0", "-300"],
                         capture_output=True, text=True, timeout=120, env=env(), cwd=ROOT)
    assert out.returncode == 1
    assert "plant exited" in out.stderr and "plant.log" in out.stderr and "Traceback" not in out.stderr
    assert our_processes(str(tmp_path)) == []


def test_bad_flags(tmp_path):
    out = subprocess.run([sys.executable, "-m", "mavguide", "demo", "--r0", "1", "2", "3"], capture_output=True,
                         text=True, timeout=60, env=env(), cwd=ROOT)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_installed_demo_runs_from_any_folder(tmp_path):
    """`pip install .`, then `mavguide demo` from a folder outside the repository: the run
    folder lands under that folder (relative --out), every child runs the installed copy."""
    site = tmp_path / "site"
    build = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                            "--target", str(site), str(ROOT)], capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stderr[-2000:]
    work = tmp_path / "elsewhere"
    work.mkdir()
    e = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    e["PYTHONPATH"] = str(site)
    probe = subprocess.run([sys.executable, "-c", "import mavguide; print(mavguide.__file__)"],
                           capture_output=True, text=True, env=e, cwd=work, timeout=60)
    assert probe.stdout.startswith(str(site)), probe.stdout + probe.stderr
    out = subprocess.run([sys.executable, "-m", "mavguide", "demo", "--out", "runs", "--seed", "2", "--no-plots",
                          "--zenoh-isolated"], capture_output=True, text=True, timeout=240, env=e, cwd=work)
    assert out.returncode == 0, out.stderr[-3000:]
    (run,) = [p for p in (work / "runs").iterdir() if p.is_dir()]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["node"]["landed"] and summary["touchdown"]["eps_r"] < 1e-3
    assert (run / "telemetry" / "telemetry.jsonl").stat().st_size > 0
    assert not (ROOT / "runs" / run.name).exists()
