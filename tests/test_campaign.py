"""``mavguide campaign``: dispersions, an embedded campaign (report, resume, replay), bad input."""
import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import mounted_tmpfs

from mavguide.campaign import (
    DEFAULT_SPREAD,
    RESULT_FIELDS,
    DispersionError,
    Dispersions,
    dispersions_from_dict,
    draw_run,
    percentiles,
)
from mavguide.launcher import child_env, free_port
from plant_sim.profile import VehicleProfile

#: Short landings (from 300 m, about 11 s of flight) with the default gusts and vehicle errors.
LOW = {"r0_low": [-50, -50, 300], "r0_high": [50, 50, 320], "v0_low": [-5, -5, -40], "v0_high": [5, 5, -30]}
RUNS, SEED = 4, 5
#: What a run drew (its inputs), as recorded in results.csv.
INPUT_FIELDS = ("run", "x0", "y0", "z0", "vx0", "vy0", "vz0", "wind", "wind_model", "gust_seed", "vehicle_seed",
                "fault",
                *(f for f in RESULT_FIELDS if f.startswith("vehicle_")))


def campaign(*args: str, timeout: float = 400) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mavguide", "campaign", *args], capture_output=True, text=True,
                          env=child_env(), timeout=timeout)


def read_rows(out: Path) -> list[dict]:
    with (out / "results.csv").open(newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def low_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("disp") / "low.json"
    path.write_text(json.dumps(LOW))
    return path


@pytest.fixture(scope="module")
def embedded(tmp_path_factory, low_file):
    out = tmp_path_factory.mktemp("campaign") / "embedded"
    proc = campaign("--runs", str(RUNS), "--out", str(out), "--seed", str(SEED), "--dispersions", str(low_file),
                    "--workers", "2")
    return out, proc


def test_run_k_draws_everything_from_its_own_stream():
    d = Dispersions()
    a, b = draw_run(d, 7, 3), draw_run(d, 7, 3)
    assert a == b and a != draw_run(d, 7, 4) and a != draw_run(d, 8, 3)
    rng = np.random.default_rng([7, 3])  # the documented order: r0, v0, the two seeds, then the errors
    assert a.r0 == tuple(rng.uniform(d.r0_low, d.r0_high)) and a.v0 == tuple(rng.uniform(d.v0_low, d.v0_high))
    assert (a.gust_seed, a.vehicle_seed) == tuple(int(s) for s in rng.integers(0, 2**63 - 1, size=2))
    # The node is told the nominal vehicle; the plant flies the drawn one, differing only where spread.
    assert a.nominal == Dispersions().vehicle.to_dict()
    assert {k for k in a.vehicle if a.vehicle[k] != a.nominal[k]} == set(DEFAULT_SPREAD)
    VehicleProfile(**a.vehicle)  # a valid profile


def test_drawn_errors_have_the_spreads_asked_for():
    d = dispersions_from_dict({"spread": {"mass_factor": 0.05, "sensor_delay_ms": 30.0}})
    draws = [draw_run(d, 1, k).vehicle for k in range(2000)]
    mass = np.array([v["mass_factor"] for v in draws])
    delay = np.array([v["sensor_delay_ms"] for v in draws])
    assert abs(mass.mean() - 1.0) < 4 * 0.05 / np.sqrt(2000) and abs(mass.std() / 0.05 - 1) < 0.08
    assert delay.min() >= 0.0  # clipped into the field's range, centred on the nominal 20 ms
    assert all(v["cd_factor"] == 1.0 for v in draws)


@pytest.mark.parametrize("data, message", [
    ([1, 2], "the dispersions are a JSON object"),
    ({"gusts": "any"}, "unknown key(s) gusts"),
    ({"spread": {"mass_factor": -0.1}}, "spread: mass_factor must be a standard deviation in [0, 9.9], got -0.1"),
    ({"spread": {"mass": 0.1}}, "spread: unknown profile field(s) mass"),
    ({"vehicle": {"sigma_r": -1}}, "vehicle: sigma_r must be in [0, 1000], got -1"),
    ({"vehicle": "perfect"}, "vehicle: unknown preset 'perfect'"),
    ({"wind": "storm"}, "wind must be one of none, uni, any"),
    ({"r0_low": [0, 0, 500], "r0_high": [1, 1, 400]}, "r0_low [0.0, 0.0, 500.0] is above r0_high"),
    ({"r0_low": [0, 0, -5]}, "the initial altitudes must be in (0, 11000] m"),
    ({"v0_high": [0, "x", 0]}, "v0_high must be 3 finite numbers"),
])
def test_bad_dispersions_are_refused_with_the_reason(data, message):
    with pytest.raises(DispersionError) as info:
        dispersions_from_dict(data)
    assert str(info.value).startswith(message)


def test_percentiles_of_the_report():
    values = list(range(1, 101)) + [float("nan")]
    assert percentiles(values) == (50.5, pytest.approx(95.05), pytest.approx(99.01), 100.0)


@pytest.mark.parametrize("content, args, message", [
    ("{not json", (), "--dispersions: {f} is not JSON"),
    ('{"wind": "any", "seed": 3}', (), "--dispersions {f}: unknown key(s) seed"),
    ('{"spread": {"cd_factor": -1}}', (), "--dispersions {f}: spread: cd_factor must be a standard deviation"),
    ("{}", ("--scheduler", "localhost"), "argument --scheduler: expected a scheduler address tcp://HOST:PORT"),
    ("{}", ("--scheduler", "udp://127.0.0.1:8786"), "argument --scheduler: unknown scheme 'udp'"),
    ("{}", ("--scheduler", "tcp://127.0.0.1:8786", "--workers", "2"), "--workers sizes the embedded cluster"),
    ("{}", ("--runs", "0"), "argument --runs: must be >= 1"),
    ("{}", ("--rerun", "1,x"), "argument --rerun: expected comma-separated run numbers"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, content, args, message):
    f = tmp_path / "d.json"
    f.write_text(content)
    out = tmp_path / "out"
    proc = campaign("--out", str(out), "--dispersions", str(f), *(("--runs", "2") if "--runs" not in args else ()),
                    *args, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith(f"mavguide campaign: error: {message.format(f=f)}"), proc.stderr
    assert proc.stderr.count("\n") == 1 and not out.exists()


def test_an_unreachable_scheduler_is_one_line_and_exit_2(tmp_path):
    port = free_port(__import__("socket").SOCK_STREAM)
    proc = campaign("--out", str(tmp_path / "o"), "--runs", "1", "--scheduler", f"tcp://127.0.0.1:{port}", timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"mavguide campaign: error: cannot reach the Dask scheduler at tcp://127.0.0.1:{port}")
    assert proc.stderr.count("\n") == 1 and not (tmp_path / "o").exists()


def test_an_unwritable_folder_is_one_line_and_exit_2(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    proc = campaign("--out", str(blocker / "out"), "--runs", "1", timeout=60)
    assert proc.returncode == 2 and proc.stderr.startswith("mavguide campaign: error: cannot write to ")
    assert proc.stderr.count("\n") == 1


@pytest.mark.slow
@pytest.mark.integration
def test_an_embedded_campaign_lands_and_reports(embedded):
    out, proc = embedded
    assert proc.returncode == 0, proc.stderr
    assert f"{RUNS} runs to fly on the embedded cluster (2 worker(s))" in proc.stderr
    assert f"{RUNS}/{RUNS} runs" in proc.stderr and "left ~" in proc.stderr  # the progress bar
    rows = read_rows(out)
    assert sorted(int(r["run"]) for r in rows) == list(range(RUNS))
    assert all(r["status"] == "landed" and r["node_exit"] == "0" and r["message"] == "" for r in rows)
    # Realistic vehicles with unknown errors and gusts land in the realistic targets (docs/plant_sim.md).
    assert max(float(r["eps_r"]) for r in rows) < 0.25 and max(float(r["eps_v"]) for r in rows) < 0.25
    assert all(0 < float(r["flight_wall_s"]) < float(r["wall_s"]) for r in rows)
    for r in rows:  # the inputs beside the result are those of run k's draw
        run_dir = out / "runs" / f"{int(r['run']):06d}"
        inputs = json.loads((run_dir / "inputs.json").read_text())
        assert inputs == draw_run(dispersions_from_dict(LOW), SEED, int(r["run"])).to_json()
        assert json.loads((run_dir / "result.json").read_text())["touchdown"]["event"] == "touchdown"
        assert (run_dir / "wind.json").is_file()
    report = (out / "report.md").read_text()
    assert "| quantity | n | p50 | p95 | p99 | max |" in report and f"{RUNS} landed" in report
    for name in ("hist_eps_r.png", "hist_eps_v.png", "landing.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"]({name})" in report


@pytest.mark.slow
@pytest.mark.integration
def test_a_rerun_resumes_a_torn_folder_without_a_row_twice(embedded, low_file, tmp_path):
    out, _ = embedded
    copy = tmp_path / "copy"
    subprocess.run(["cp", "-r", str(out), str(copy)], check=True)
    text = (copy / "results.csv").read_text()
    last = text.rstrip("\n").rsplit("\n", 1)[1]
    (copy / "results.csv").write_text(text[: len(text) - len(last) - 1] + last[:20])  # cut mid-write
    proc = campaign("--runs", str(RUNS), "--out", str(copy), "--seed", str(SEED), "--dispersions", str(low_file),
                    "--workers", "1")
    assert proc.returncode == 0, proc.stderr
    assert "dropped 1 torn line(s)" in proc.stderr and "1 runs to fly" in proc.stderr
    rows = read_rows(copy)
    assert sorted(int(r["run"]) for r in rows) == list(range(RUNS))
    before = {r["run"]: [r[f] for f in INPUT_FIELDS] for r in read_rows(out)}
    assert {r["run"]: [r[f] for f in INPUT_FIELDS] for r in rows} == before
    again = campaign("--runs", str(RUNS), "--out", str(copy), "--seed", str(SEED), "--dispersions", str(low_file))
    assert again.returncode == 0 and "runs to fly" not in again.stderr and read_rows(copy) == rows


@pytest.mark.slow
@pytest.mark.integration
def test_other_settings_are_refused_with_the_settings_that_differ(embedded, low_file):
    out, _ = embedded
    proc = campaign("--runs", str(RUNS), "--out", str(out), "--seed", str(SEED + 1), "--dispersions", str(low_file))
    assert proc.returncode == 2
    assert proc.stderr == (f"mavguide campaign: error: {out} holds a campaign with other settings "
                           f"(seed: {SEED} there, {SEED + 1} now); rerun with the same settings to resume, "
                           "or use another --out\n")


@pytest.mark.slow
@pytest.mark.integration
def test_a_run_is_replayed_alone_from_its_inputs(embedded):
    out, _ = embedded
    before = (out / "results.csv").read_text()
    proc = campaign("--out", str(out), "--rerun", "2")
    assert proc.returncode == 0, proc.stdout + proc.stderr  # bit for bit: no field differs
    assert proc.stdout.startswith("run 2: landed eps_r ")
    replay = json.loads((out / "runs" / "000002" / "rerun.json").read_text())
    recorded = next(r for r in read_rows(out) if r["run"] == "2")
    assert [str(replay["row"][f]) for f in INPUT_FIELDS] == [recorded[f] for f in INPUT_FIELDS]
    assert replay["row"]["status"] == "landed"
    assert (out / "results.csv").read_text() == before  # a replay writes no row
    assert replay["differences"] == []


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MiB tmpfs to fill; skipped where mounting is not permitted."""
    yield from mounted_tmpfs(tmp_path / "disk", "size=2m")


def fill(disk: Path) -> Path:
    """Write zeros into ``disk`` until it is full; the filler file."""
    filler = disk / "filler"
    with filler.open("wb", buffering=0) as handle:
        try:
            while True:
                handle.write(b"\0" * 4096)
        except OSError as exc:
            assert exc.errno == 28  # ENOSPC
    return filler


@pytest.mark.slow
@pytest.mark.integration
def test_a_full_disk_stops_the_campaign_in_one_line_and_the_rerun_resumes(small_disk, low_file):
    out = small_disk / "c"
    args = ("--out", str(out), "--seed", str(SEED), "--dispersions", str(low_file), "--workers", "1")
    first = campaign("--runs", "1", *args)
    assert first.returncode == 0, first.stderr
    saved = (out / "results.csv").read_text()
    filler = fill(small_disk)
    full = campaign("--runs", "2", *args)
    assert full.returncode == 2 and "Traceback" not in full.stderr, full.stderr
    last = full.stderr.strip().splitlines()[-1]
    assert full.stderr.count("error:") == 1 and last.startswith(f"mavguide campaign: error: cannot write to {out}: "
                                                                "No space left on device; the runs with a row in ")
    assert (out / "results.csv").read_text() == saved  # run 0's row is whole, no torn line
    filler.unlink()
    resumed = campaign("--runs", "2", *args)
    assert resumed.returncode == 0 and "1 runs to fly" in resumed.stderr, resumed.stderr
    rows = read_rows(out)
    assert sorted(int(r["run"]) for r in rows) == [0, 1] and (out / "results.csv").read_text().startswith(saved)


FAULT_CASES = [[], [{"unit": "motor", "type": "wrong", "parameter": 0.7, "at_altitude": 3000}],
               [{"unit": "gps", "type": "off", "at_t": 10, "duration": 5}]]


def test_a_campaign_sweeps_fault_cases_and_names_the_fault_flown():
    d = dispersions_from_dict({"faults": FAULT_CASES})
    runs = [draw_run(d, SEED, k) for k in range(6)]
    assert [r.fault for r in runs] == ["none", "motor wrong 0.7 @3000m", "gps off 5s @t10"] * 2
    plain = draw_run(dispersions_from_dict({}), SEED, 1)
    assert (runs[1].r0, runs[1].vehicle) == (plain.r0, plain.vehicle)  # the faults draw nothing
    again = type(runs[2]).from_json(json.loads(json.dumps(runs[2].to_json())))
    assert again == runs[2] and again.fault == "gps off 5s @t10"
    assert "fault" in RESULT_FIELDS


@pytest.mark.parametrize("faults, message", [
    ({"unit": "gps"}, "faults must be a list of fault schedules"),
    ([[{"unit": "gps", "type": "off"}]], "faults case 0: fault 0: give exactly one onset"),
    ([[], [{"unit": "engine", "type": "off", "at_t": 1}]], "faults case 1: fault 0: unit 'engine' not simulated"),
    ([[{"unit": "motor", "type": "wrong", "at_t": 1, "parameter": float("nan")}]], "faults case 0: fault 0: parameter"),
])
def test_bad_fault_cases_are_refused(faults, message):
    with pytest.raises(DispersionError) as info:
        dispersions_from_dict({"faults": faults})
    assert str(info.value).startswith(message), str(info.value)
