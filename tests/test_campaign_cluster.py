"""A campaign on a real two-line Dask cluster on loopback (``dask scheduler``, ``dask worker``),
one worker killed mid-run: every run lands exactly once, with the inputs of the embedded campaign, and
flies bit for bit as it does alone."""
import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from distributed import Client
from support.net import wait_listening

from mavguide.launcher import child_env, free_port

RUNS, SEED = 4, 5
LOW = {"r0_low": [-50, -50, 300], "r0_high": [50, 50, 320], "v0_low": [-5, -5, -40], "v0_high": [5, 5, -30]}
DASK = str(Path(sys.executable).with_name("dask"))


def children(pid: int) -> list[str]:
    """Command lines of the processes whose parent is ``pid``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append((entry / "cmdline").read_bytes().replace(b"\0", b" ").decode())
        except (OSError, ValueError, IndexError):
            continue
    return found


def read_rows(out: Path) -> list[dict]:
    with (out / "results.csv").open(newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.mark.slow
@pytest.mark.integration
def test_a_campaign_survives_a_worker_killed_mid_run(tmp_path):
    from mavguide.campaign import dispersions_from_dict, draw_run

    disp = tmp_path / "low.json"
    disp.write_text(json.dumps(LOW))
    port = free_port(socket.SOCK_STREAM)
    address = f"tcp://127.0.0.1:{port}"
    env = child_env()
    logs = [open(tmp_path / f"{name}.log", "w") for name in ("scheduler", "w1", "w2")]
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              stdout=logs[0], stderr=subprocess.STDOUT, env=env)]
    try:
        wait_listening(port)
        procs += [subprocess.Popen([DASK, "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                                    "--host", "127.0.0.1"], stdout=log, stderr=subprocess.STDOUT, env=env)
                  for log in logs[1:]]
        with Client(address, timeout=60) as client:  # both workers in before the campaign counts them
            client.wait_for_workers(2, timeout=120)
        out = tmp_path / "cluster"
        camp = subprocess.Popen([sys.executable, "-m", "mavguide", "campaign", "--runs", str(RUNS), "--out", str(out),
                                 "--seed", str(SEED), "--dispersions", str(disp), "--scheduler", address],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        victim = procs[1]
        # Kill the first worker while it flies a campaign run (after the warm-up: a row is written).
        deadline = time.monotonic() + 240
        killed = False
        while time.monotonic() < deadline and camp.poll() is None:
            started = (out / "results.csv").exists() and len(read_rows(out)) >= 1
            if started and any("plant-sim" in c for c in children(victim.pid)):
                victim.send_signal(signal.SIGKILL)
                killed = True
                break
            time.sleep(0.1)
        assert killed, "the worker never flew a run"
        _, err = camp.communicate(timeout=300)
        assert camp.returncode == 0, err
        assert f"{RUNS} runs to fly on the Dask cluster at {address} (2 worker(s))" in err
    finally:
        for proc in reversed(procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(15)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        for log in logs:
            log.close()
    rows = read_rows(out)
    assert sorted(int(r["run"]) for r in rows) == list(range(RUNS))  # every run exactly once
    assert all(r["status"] == "landed" for r in rows)
    # The same runs as the embedded campaign of the same seed and dispersions: the same draws.
    d = dispersions_from_dict(LOW)
    for r in rows:
        k = int(r["run"])
        assert json.loads((out / "runs" / f"{k:06d}" / "inputs.json").read_text()) == draw_run(d, SEED, k).to_json()
        assert [float(r[f]) for f in ("x0", "y0", "z0", "vx0", "vy0", "vz0")] == [
            *draw_run(d, SEED, k).r0, *draw_run(d, SEED, k).v0]
    assert os.path.exists(out / "report.md")
    # And each flew as it flies alone here: a replay of every run (its retry included) is bit for bit.
    replay = subprocess.run([sys.executable, "-m", "mavguide", "campaign", "--out", str(out), "--rerun",
                             ",".join(str(k) for k in range(RUNS))], capture_output=True, text=True,
                            env=child_env(), timeout=400)
    assert replay.returncode == 0, replay.stdout + replay.stderr
