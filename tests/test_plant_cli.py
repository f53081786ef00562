"""plant-sim command line: defaults, wind files, bad flags (one line, exit 2)."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from support.plant import REPO_ROOT

from mavguide.cli.plant import main, parse_config
from mavguide.launcher import child_env

pytestmark = pytest.mark.timeout(30)


def test_defaults_are_inside_the_papers_ranges():
    cfg, _ = parse_config([])
    x, y, z = cfg.r0
    vx, vy, vz = cfg.v0
    assert abs(x) <= 1000 and abs(y) <= 1000 and 8000 <= z <= 10000
    assert abs(vx) <= 100 and abs(vy) <= 100 and -500 <= vz <= -300
    assert (cfg.rate, cfg.loss_timeout, cfg.lockstep, cfg.thrust_limit) == (50.0, 1.0, False, 0.0)
    assert cfg.offboard == ("127.0.0.1", 14540) and cfg.gcs == ("127.0.0.1", 14550)
    assert cfg.gusts.is_calm


def test_wind_file_round_trip(tmp_path):
    path = tmp_path / "w.json"
    written, _ = parse_config(["--wind", "any", "--seed", "4", "--write-wind", str(path)])
    read, _ = parse_config(["--wind-file", str(path)])
    assert json.loads(path.read_text()) == written.gusts.to_dict()
    assert np.array_equal(read.gusts.t, written.gusts.t) and np.array_equal(read.gusts.w, written.gusts.w)
    assert read.wind_label == "file"


BAD = [
    ["--bogus"],
    ["--r0", "1", "2"],
    ["--r0", "0", "0", "-5"],
    ["--v0", "0", "nan", "0"],
    ["--wind", "storm"],
    ["--rate", "0"],
    ["--rate", "5000"],
    ["--speedup", "-1"],
    ["--gcs", "localhost"],
    ["--offboard", "127.0.0.1:99999"],
    ["--loss-timeout", "x"],
    ["--seed", "1.5"],
    ["--wind-file", "/nonexistent/wind.json"],
    ["--wind", "uni", "--wind-file", "x.json"],
    ["--home-lat", "95"],
    ["--thrust-limit", "-3"],
    # Values that do not fit the MAVLink fields or the models (each crashed the plant once).
    ["--r0", "1e39", "0", "9000"],
    ["--v0", "1e300", "0", "-400"],
    ["--home-alt", "3e6"],
    ["--home-lat", "90"],
    ["--loss-timeout", "1e39"],
    ["--thrust-limit", "1e39"],
    ["--rf", "1e39", "0", "0"],
    ["--seed", str(2**200)],
    ["--no-gcs", "--gcs", "127.0.0.1:5000"],
    ["--no-gcs", "--gcs-local-port", "5000"],
]


@pytest.mark.parametrize("argv", BAD, ids=[" ".join(a) for a in BAD])
def test_bad_flags_one_line_exit_2(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("mavguide plant-sim: error:") and "Traceback" not in err


@pytest.mark.parametrize("content", ["{not json", '{"t": [1.0], "w": [[0, 0]]}', '{"t": [], "w": [["a", 0]]}', "[]"])
def test_bad_wind_file_one_line_exit_2(tmp_path, capsys, content):
    path = tmp_path / "bad.json"
    path.write_text(content)
    assert main(["--wind-file", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--wind-file" in err


def test_deep_wind_file_one_line_exit_2(tmp_path, capsys):
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)  # once a RecursionError in the JSON parser
    assert main(["--wind-file", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nests deeper" in err


def test_python_dash_m_bad_flag_exits_2():
    proc = subprocess.run([sys.executable, "-m", "mavguide", "plant-sim", "--rate", "fast"], capture_output=True,
                          text=True, env=child_env(), cwd=REPO_ROOT, timeout=20)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.strip().splitlines() == ["mavguide plant-sim: error: argument --rate: not a number: 'fast'"]


@pytest.mark.integration
def test_a_plant_without_a_ground_station_link_streams_the_offboard_link_alone(tmp_path):
    """``--no-gcs`` (a campaign's landings): one socket, its link logged; its peer gets the
    heartbeat and the frames."""
    import os

    from support.plant import PlantClient

    from mavguide import launcher
    from mavguide.launcher import free_udp_port, mavguide_command

    port = free_udp_port()
    client = PlantClient(port)
    err = tmp_path / "plant.err"
    proc = launcher.start(mavguide_command("plant-sim", "-v", "--no-gcs", "--offboard", f"127.0.0.1:{port}"),
                          stdout=tmp_path / "plant.out", stderr=err)
    try:
        assert client.recv("HEARTBEAT", timeout=30.0) is not None
        assert client.recv("LOCAL_POSITION_NED", timeout=5.0) is not None
        fds = Path(f"/proc/{proc.pid}/fd")
        sockets = [fd for fd in os.listdir(fds) if os.readlink(fds / fd).startswith("socket:")]
        log = err.read_text()
    finally:
        launcher.stop(proc)
        client.close()
    assert len(sockets) == 1 and "offboard link: local UDP port" in log and "gcs link" not in log, log
