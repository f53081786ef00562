"""``mavguide experiment``: end to end (small), resume, torn-line repair, bad flags."""
import csv
import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mavguide.cli import experiment
from mavguide.experiment import CsvTable, Progress, draw_case
from mavguide.experiment.report import _ranges

ROOT = Path(__file__).resolve().parents[1]
# A --quick-like run made small: 4 cases per scenario and a tiny convergence sweep.
SMALL = ["--runs", "4", "--convergence-runs", "2", "--n-values", "1,10", "--m-values", "10,100", "--workers", "2"]
FIGURES = ("convergence_N.png", "convergence_M.png", *(f"{kind}_{s}.png" for kind in ("hist", "landing")
                                                       for s in ("none", "uni", "any")))


def run_cli(out: Path, *extra: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "mavguide", "experiment", "--out", str(out), *SMALL, *extra],
                          capture_output=True, text=True, env=env, timeout=240)


def read_rows(path: Path) -> list[dict]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("exp") / "run"
    proc = run_cli(out)
    assert proc.returncode == 0, proc.stderr
    return out


def test_outputs_exist_and_hold_sane_numbers(small_run):
    for name in ("report.md", "results.csv", "convergence.csv", "settings.json", *FIGURES):
        path = small_run / name
        assert path.is_file() and path.stat().st_size > 0, name
    for name in FIGURES:
        assert (small_run / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = read_rows(small_run / "results.csv")
    # Every (scenario, case, solver) once: nothing dropped, nothing doubled.
    keys = [(r["scenario"], r["case"], r["solver"]) for r in rows]
    assert len(keys) == len(set(keys)) == 3 * 4 * 3
    for r in rows:
        if r["solver"].startswith("alg1"):
            assert r["outcome"] == "ok", r
            assert 30.0 < float(r["T"]) < 60.0
            assert float(r["eps_r"]) < 0.1 and float(r["eps_v"]) < 0.01
            assert np.isfinite([float(r[f]) for f in ("eps_rx", "eps_vz", "land_x", "cost")]).all()
        else:
            assert r["outcome"] in ("ok", "not_converged", "failed")
            assert float(r["compute_s"]) > 0.0
    assert len(read_rows(small_run / "convergence.csv")) == 2 * 2 * 2 * 2  # sweeps x variants x values x cases


def test_report_has_the_papers_tables_beside_ours(small_run):
    report = (small_run / "report.md").read_text()
    for title in ("Table 2", "Table 3", "Table 4", "Convergence", "optimality gap", "Failures"):
        assert title in report
    assert "0.1661" in report and "1.3180" in report  # the paper's mean times
    assert "Python" in report and "numpy" in report and "CPU" in report
    assert "nan" not in report.lower()


def test_rerun_resumes_without_recomputing(small_run):
    before = (small_run / "results.csv").read_text()
    proc = run_cli(small_run)
    assert proc.returncode == 0, proc.stderr
    assert "0 tasks to run" in proc.stderr
    assert (small_run / "results.csv").read_text() == before


def test_torn_last_line_is_dropped_and_recomputed(small_run, tmp_path):
    out = tmp_path / "torn"
    shutil.copytree(small_run, out)
    path = out / "results.csv"
    text = path.read_text()
    path.write_text(text[:-15])  # cut the last row mid-write, as a kill would
    proc = run_cli(out)
    assert proc.returncode == 0, proc.stderr
    assert "dropped 1 torn line" in proc.stderr and "1 tasks to run" in proc.stderr
    repaired = path.read_text()
    assert repaired.endswith("\n") and len(read_rows(path)) == 3 * 4 * 3
    # The recomputed row holds the same numbers (all but its measured time).
    def numbers(rows):
        return sorted(tuple(v for k, v in r.items() if k != "compute_s") for r in rows)
    assert numbers(read_rows(path)) == numbers(csv.DictReader(io.StringIO(text)))


def test_other_settings_refuse_to_resume(small_run, capsys):
    code = experiment.main(["--out", str(small_run), *SMALL, "--seed", "7"])
    err = capsys.readouterr().err
    assert code == 2 and "different settings" in err and "seed" in err
    assert err.count("\n") == 1


def exit_code(argv: list[str]) -> int:
    """``experiment.main``'s exit code, whether argparse exits or main returns."""
    try:
        return experiment.main(argv)
    except SystemExit as exc:
        return exc.code


@pytest.mark.parametrize("argv", [
    ["--runs", "0"], ["--scenarios", "none,fog"], ["--workers", "0"], ["--n-values", "1,x"],
    ["--m-values", "1"], ["--seed", "-1"], ["--runs", "many"], ["--bogus"],
])
def test_bad_flags_exit_2_with_one_line(argv, tmp_path, capsys):
    assert exit_code(["--out", str(tmp_path / "o"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()  # flags are checked before anything is written


def test_missing_out_exits_2(capsys):
    assert exit_code([]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_unwritable_output_folder_exits_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert experiment.main(["--out", str(blocker / "sub"), *SMALL]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot write" in err


def test_case_k_is_reproducible_on_its_own():
    a, b = draw_case(3, 1, 17, "uni"), draw_case(3, 1, 17, "uni")
    assert np.array_equal(a.r0, b.r0) and np.array_equal(a.env.gusts.w, b.env.gusts.w)
    c = draw_case(3, 2, 17, "any")
    assert not np.array_equal(a.r0, c.r0)
    assert -1000 <= a.r0[0] <= 1000 and 8000 <= a.r0[2] <= 10000 and -500 <= a.v0[2] <= -300


def test_csv_table_repair_keeps_good_rows(tmp_path):
    table = CsvTable(tmp_path / "t.csv", ("scenario", "case", "T"), ("scenario", "case"))
    assert table.repair() == (set(), 0)
    table.path.write_text("scenario,case,T\nx,1,2.5\ny,2,3.5\nz,3,4")
    keys, dropped = table.repair()
    assert keys == {("x", "1"), ("y", "2")} and dropped == 1
    assert table.read()[1] == {"scenario": "y", "case": 2, "T": 3.5}


def test_ranges_and_progress_estimate():
    assert _ranges([5, 0, 1, 2, 7, 8]) == "0-2, 5, 7-8"
    progress = Progress({"slow": 3, "fast": 10, "new": 4}, {"slow": 1.0, "fast": 1.0, "new": 0.5},
                        workers=2, stream=io.StringIO())
    progress.update("slow", 2.0)
    progress.update("fast", 0.1)
    # Measured means where seen (2 slow at 2 s, 9 fast at 0.1 s), the prior elsewhere, on 2 workers.
    assert progress.seconds_left() == pytest.approx((2 * 2.0 + 9 * 0.1 + 4 * 0.5) / 2)
