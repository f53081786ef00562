"""`mavguide plan`: the JSON contract, both solvers, and bad input."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CASE = ["--r0", "300", "-200", "9000", "--v0", "-30", "20", "-400"]


def run(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "mavguide", "plan", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def test_json_contract_for_algorithm_1_with_gusts():
    out = run(*CASE, "--wind", "any", "--seed", "3", "--repeat", "3", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    for key in ("T", "a0", "a1", "iterations", "compute_s", "cost", "eps_r", "eps_v",
                "eps_r_xyz", "eps_v_xyz", "status", "wind"):
        assert key in data
    assert len(data["a0"]) == 3 and len(data["a1"]) == 3
    assert 40 < data["T"] < 50 and data["status"] == 0 and data["eps_r"] < 2e-3
    assert len(data["wind"]["w"]) == len(data["wind"]["t"]) + 1 and len(data["wind"]["t"]) > 0
    assert data["compute_s"] > 0


def test_autonomous_step_paper_variant_and_reference():
    auto = json.loads(run(*CASE, "--N", "0", "--json").stdout)
    assert auto["iterations"] == 1 and auto["eps_r"] > 100
    paper = json.loads(run(*CASE, "--paper", "--json").stdout)
    assert paper["iterations"] == 50 and paper["variant"] == "paper"
    bvp = json.loads(run(*CASE, "--solver", "bvp", "--json").stdout)
    assert "a0" not in bvp and bvp["status"] == 0 and bvp["T"] > 0 and bvp["eps_r"] < 1e-2


def test_the_integration_methods_plan_the_same_landing():
    spectral = json.loads(run(*CASE, "--wind", "any", "--seed", "3", "--json").stdout)
    cubic = json.loads(run(*CASE, "--wind", "any", "--seed", "3", "--integration", "cubic", "--json").stdout)
    # Two integrations of the same problem: the same T to far better than either's landing error allows.
    assert abs(spectral["T"] - cubic["T"]) < 1e-6 and max(spectral["eps_r"], cubic["eps_r"]) < 1e-6
    assert spectral["iterations"] < cubic["iterations"]  # Anderson-accelerated


def test_human_readable_table():
    out = run(*CASE)
    assert out.returncode == 0 and "eps_r (m)" in out.stdout and "T (s)" in out.stdout


@pytest.mark.parametrize("args, needle", [
    (["--r0", "1", "x", "9000", "--v0", "0", "0", "-400"], "not a number"),
    (["--r0", "1", "2", "--v0", "0", "0", "-400"], "expected 3 arguments"),
    (["--r0", "1", "2", "-5", "--v0", "0", "0", "-400"], "altitude"),
    ([*CASE, "--M", "1"], "--M"),
    ([*CASE, "--M", "300000000"], "--M"),  # once ran the machine out of memory
    ([*CASE, "--N", "-1"], "--N"),
    ([*CASE, "--repeat", "0"], "--repeat"),
    ([*CASE, "--r0", "1", "2", "nan"], "finite"),
    ([*CASE, "--wind", "storm"], "invalid choice"),
    ([*CASE, "--tol", "-1"], "--tol"),
    ([*CASE, "--integration", "simpson"], "invalid choice"),
    ([*CASE, "--paper", "--integration", "cubic"], "no --integration"),
    (["--v0", "0", "0", "-400"], "--r0"),
])
def test_bad_input_is_one_line_and_exit_2(args, needle):
    out = run(*args)
    assert out.returncode == 2
    assert out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in out.stderr
