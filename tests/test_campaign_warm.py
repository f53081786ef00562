"""Warm processes and per-run telemetry of ``mavguide campaign``, with the real parts: a run flies the
same on a reused plant/node pair as on new processes, and each run's telemetry log, made on a Zenoh
network of its own, holds its own vehicle's samples only, even with two runs flying at once."""
import json
import subprocess
import sys
import threading

import pytest

from mavguide.campaign import COMPARED_FIELDS, dispersions_from_dict, draw_run, fly_run
from mavguide.campaign.task import vehicle_name
from mavguide.campaign.warm import LandingPool
from mavguide.launcher import child_env

LOW = {"r0_low": [-50, -50, 300], "r0_high": [50, 50, 320], "v0_low": [-5, -5, -40], "v0_high": [5, 5, -30]}
SEED = 5


def keys_of(jsonl: bytes) -> set[str]:
    return {json.loads(line)["key"] for line in jsonl.decode().splitlines() if line.strip()}


def rx_span(jsonl: bytes) -> tuple[float, float]:
    stamps = [json.loads(line)["rx"] for line in jsonl.decode().splitlines() if line.strip()]
    return min(stamps), max(stamps)


@pytest.mark.slow
@pytest.mark.integration
def test_a_run_flies_the_same_on_a_reused_pair_as_on_new_processes():
    d = dispersions_from_dict(LOW)
    pool = LandingPool()
    try:
        pool.warm_up(draw_run(d, SEED, 2))
        pair = pool._idle[0]
        assert pair.compiled == 0  # its kernels were all loaded from numba's cache
        pids = (pair.plant.proc.pid, pair.node.proc.pid)
        first = fly_run(draw_run(d, SEED, 0), fly=pool.fly)
        reused = fly_run(draw_run(d, SEED, 1), fly=pool.fly)
        assert pool._idle == [pair] and (pair.plant.proc.pid, pair.node.proc.pid) == pids
        assert pair.landings == 3 and pair.healthy
    finally:
        pool.close()
    assert pair.plant.proc.poll() is not None and pair.node.proc.poll() is not None  # closed: stdin's end
    fresh = fly_run(draw_run(d, SEED, 1))
    assert first.row["status"] == reused.row["status"] == fresh.row["status"] == "landed"
    assert first.row["eps_r"] != reused.row["eps_r"]  # two different runs on one pair
    assert {f: reused.row.get(f) for f in COMPARED_FIELDS} == {f: fresh.row.get(f) for f in COMPARED_FIELDS}
    # Warm: no process start, and the plant's first heartbeat is heard (no wait for its next).
    assert reused.timings["start_s"] == 0.0 and reused.timings["handshake_s"] < 1.0
    assert "start_s" not in fresh.timings


@pytest.mark.slow
@pytest.mark.integration
def test_two_runs_at_once_log_only_their_own_vehicle():
    d = dispersions_from_dict(LOW)
    results = {}

    def run(k):
        results[k] = fly_run(draw_run(d, SEED, k), record=True)

    threads = [threading.Thread(target=run, args=(k,)) for k in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(300)
    spans = []
    for k, result in results.items():
        assert result.row["status"] == "landed", result.row["message"]
        name = vehicle_name(k)
        keys = keys_of(result.files["telemetry.jsonl"])
        assert f"mavguide/{name}/state" in keys and f"mavguide/{name}/plan" in keys
        assert all(key.startswith(f"mavguide/{name}/") for key in keys), sorted(keys)[:5]
        assert f"{name}.tlog" in result.files and f"{name}.state.csv" in result.files
        spans.append(rx_span(result.files["telemetry.jsonl"]))
    assert spans[0][0] < spans[1][1] and spans[1][0] < spans[0][1]  # the two flew at the same time


@pytest.mark.slow
@pytest.mark.integration
def test_campaign_telemetry_lands_in_each_runs_folder(tmp_path):
    disp = tmp_path / "low.json"
    disp.write_text(json.dumps(LOW))
    out = tmp_path / "c"
    proc = subprocess.run([sys.executable, "-m", "mavguide", "campaign", "--runs", "2", "--out", str(out), "--seed",
                           str(SEED), "--dispersions", str(disp), "--workers", "2", "--telemetry"],
                          capture_output=True, text=True, env=child_env(), timeout=400)
    assert proc.returncode == 0, proc.stderr
    for k in (0, 1):
        folder = out / "runs" / f"{k:06d}" / "telemetry"
        keys = keys_of((folder / "telemetry.jsonl").read_bytes())
        assert keys and all(key.startswith(f"mavguide/{vehicle_name(k)}/") for key in keys)
        assert (folder / "telemetry.mcap").is_file() and (folder / f"{vehicle_name(k)}.tlog").is_file()
        timings = json.loads((out / "runs" / f"{k:06d}" / "result.json").read_text())["timings"]
        assert timings["flight_s"] > 0 and "log_stop_s" in timings
    # The telemetry changes no number: the run replays bit for bit on new processes, without it.
    replay = subprocess.run([sys.executable, "-m", "mavguide", "campaign", "--out", str(out), "--rerun", "0,1"],
                            capture_output=True, text=True, env=child_env(), timeout=400)
    assert replay.returncode == 0, replay.stdout + replay.stderr


def test_serve_takes_only_the_served_commands():
    proc = subprocess.run([sys.executable, "-m", "mavguide", "campaign", "--serve", "log"], capture_output=True,
                          text=True, env=child_env(), timeout=60)
    assert proc.returncode == 2
    assert proc.stderr == "mavguide campaign: error: --serve takes one of plant-sim, node\n"
