"""``mavguide experiment``: end to end (small), resume, torn-line repair, bad flags."""
import ast
import csv
import dataclasses
import io
import json
import re
import shutil
import subprocess
import sys
from argparse import ArgumentTypeError
from pathlib import Path

import numpy as np
import pytest

from mavguide.cli import experiment
from mavguide.executor.progress import Progress
from mavguide.experiment.cases import draw_case
from mavguide.experiment.report import _ranges
from mavguide.experiment.run import ExperimentResult, run_experiment
from mavguide.experiment.settings import MAX_M, MAX_RUNS, MAX_WORKERS, Settings
from mavguide.experiment.tables import CsvTable
from mavguide.launcher import child_env

ROOT = Path(__file__).resolve().parents[1]
# A --quick-like run made small: CASES cases per scenario and a tiny convergence sweep (CI runs
# `experiment --quick --runs 4` besides).
CASES = 2
SMALL = ["--runs", str(CASES), "--convergence-runs", "2", "--n-values", "1,10", "--m-values", "10,100",
         "--workers", "2"]
FIGURES = ("convergence_N.png", "convergence_M.png", *(f"{kind}_{s}.png" for kind in ("hist", "landing")
                                                       for s in ("none", "uni", "any")))


def run_cli(out: Path, *extra: str) -> subprocess.CompletedProcess:
    env = child_env()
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
    # Every (scenario, case, solver, wind model) once: nothing dropped, nothing doubled. The run's
    # model: 3 scenarios x CASES cases x 4 solvers; the other model: Algorithm 1's 2 variants in gusts.
    keys = [(r["scenario"], r["case"], r["solver"], r["wind_model"]) for r in rows]
    assert len(keys) == len(set(keys)) == 3 * CASES * 4 + 2 * CASES * 2
    for r in rows:
        if r["solver"].startswith("alg1"):
            assert r["outcome"] == "ok", r
            assert 30.0 < float(r["T"]) < 60.0
            if r["solver"] == "alg1-paper" and r["wind_model"] == "airspeed":
                # Drag on v - w: the paper variant's errors are the paper's size (its maxima 2.67 m, 0.13 m/s).
                assert float(r["eps_r"]) < 3.0 and float(r["eps_v"]) < 0.2
            else:
                assert float(r["eps_r"]) < 0.1 and float(r["eps_v"]) < 0.01
            assert np.isfinite([float(r[f]) for f in ("eps_rx", "eps_vz", "land_x", "cost")]).all()
        else:
            assert r["outcome"] in ("ok", "not_converged", "failed")
            assert float(r["compute_s"]) > 0.0
    assert len(read_rows(small_run / "convergence.csv")) == 2 * 2 * 2 * 2  # sweeps x variants x values x cases


def test_report_has_the_papers_tables_beside_ours(small_run):
    report = (small_run / "report.md").read_text()
    for title in ("Table 2", "Table 3", "Table 4", "Convergence", "optimality gap", "Failures",
                  "Which wind model the paper flew", "Verdict", "split reference"):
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
    assert repaired.endswith("\n") and len(read_rows(path)) == 3 * CASES * 4 + 2 * CASES * 2
    # The recomputed row holds the same numbers (all but its measured time).
    def numbers(rows):
        return sorted(tuple(v for k, v in r.items() if k != "compute_s") for r in rows)
    assert numbers(read_rows(path)) == numbers(csv.DictReader(io.StringIO(text)))


def test_other_settings_refuse_to_resume(small_run, capsys):
    code = experiment.main(["--out", str(small_run), *SMALL, "--seed", "7"])
    err = capsys.readouterr().err
    assert code == 2 and "other settings" in err and "seed" in err
    assert err.count("\n") == 1


def exit_code(argv: list[str]) -> int:
    """``experiment.main``'s exit code, whether argparse exits or main returns."""
    try:
        return experiment.main(argv)
    except SystemExit as exc:
        return exc.code


@pytest.mark.parametrize("argv", [
    ["--runs", "0"], ["--scenarios", "none,fog"], ["--workers", "0"], ["--n-values", "1,x"],
    ["--m-values", "1"], ["--seed", "-1"], ["--runs", "many"], ["--bogus"], ["--solvers", "alg1-paper,bvp4c"],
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


# ----------------------------------------------------------------------------
# Bounds of the sizes, the library entry point, the module layout


@pytest.mark.parametrize("argv, message", [
    (["--runs", "100000000000"], r"argument --runs: must be from 1 to 100000 \(got 100000000000\)"),
    (["--runs", "1e11"], r"argument --runs: expected an integer from 1 to 100000 \(got '1e11'\)"),
    (["--convergence-runs", "100001"], r"argument --convergence-runs: must be from 1 to 100000"),
    (["--workers", "257"], r"argument --workers: must be from 1 to 256 \(got 257\)"),
    (["--m-values", "10,2000000"], r"argument --m-values: expected integers from 2 to 1000000"),
    (["--n-values", "1,10001"], r"argument --n-values: expected integers from 1 to 10000"),
    (["--out", ""], r"argument --out: expected a folder name"),
])
def test_sizes_out_of_bounds_exit_2_with_their_bound(argv, message, tmp_path, capsys):
    argv = ["--out", str(tmp_path / "o"), *argv]
    with pytest.raises(SystemExit) as exc:
        experiment.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("mavguide experiment: error: ")
    assert re.search(message, err), err
    assert not (tmp_path / "o").exists()


def test_bound_types_name_the_range():
    with pytest.raises(ArgumentTypeError, match=r"must be from 1 to 100000 \(got 0\)"):
        experiment.bounded_int(1, MAX_RUNS)("0")
    with pytest.raises(ArgumentTypeError, match=r"expected integers from 2 to 1000000 \(got '1'\)"):
        experiment.int_list(2, MAX_M)("1")
    assert experiment.int_list(2, MAX_M)("100, 10,100") == (10, 100)
    assert experiment.scenario_list("any,none") == ("none", "any")


def test_runs_too_large_from_the_dispatcher_exits_2(tmp_path):
    env = child_env()
    proc = subprocess.run([sys.executable, "-m", "mavguide", "experiment", "--out", str(tmp_path / "o"),
                           "--runs", "100000000000"], capture_output=True, text=True, env=env, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr == ("mavguide experiment: error: argument --runs: "
                           "must be from 1 to 100000 (got 100000000000)\n")
    assert not (tmp_path / "o").exists()


def test_run_experiment_resumes_a_finished_folder(small_run, tmp_path):
    out = tmp_path / "again"
    shutil.copytree(small_run, out)
    stored = json.loads((out / "settings.json").read_text())
    settings = Settings(**{k: tuple(v) if isinstance(v, list) else v for k, v in stored.items()})
    messages = []
    result = run_experiment(settings, out, workers=2, log=messages.append)
    assert isinstance(result, ExperimentResult)
    assert (result.tasks_run, result.rows_written, result.rows_resumed) == (0, 0, 3 * CASES * 4 + 2 * CASES * 2 + 16)
    assert result.report == out / "report.md" and result.report.is_file()
    assert {name for name, _ in result.figures} == set(FIGURES)
    assert messages == [f"0 tasks to run on 2 worker(s), {3 * CASES * 4 + 2 * CASES * 2 + 16} rows already in {out}"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.wall_s = 0.0


def test_solvers_choose_what_runs_and_a_rerun_with_others_adds_their_rows(tmp_path):
    out = tmp_path / "solvers"
    base = ["--out", str(out), "--runs", "2", "--scenarios", "none,uni", "--convergence-runs", "1", "--n-values", "2",
            "--m-values", "10", "--workers", "1"]
    env = child_env()
    first = subprocess.run([sys.executable, "-m", "mavguide", "experiment", *base, "--solvers", "alg1-paper"],
                           capture_output=True, text=True, env=env, timeout=240)
    assert first.returncode == 0, first.stderr
    rows = read_rows(out / "results.csv")
    # Alg. 1 under both wind models on the gusty scenario, under one on the calm one.
    assert {r["solver"] for r in rows} == {"alg1-paper"} and len(rows) == 2 * 2 + 2
    assert {r["variant"] for r in read_rows(out / "convergence.csv")} == {"alg1-paper"}
    second = subprocess.run([sys.executable, "-m", "mavguide", "experiment", *base, "--solvers",
                             "reference-split,alg1-paper"], capture_output=True, text=True, env=env, timeout=240)
    assert second.returncode == 0, second.stderr
    rows = read_rows(out / "results.csv")
    split = [r for r in rows if r["solver"] == "reference-split"]
    assert len(rows) == 6 + 4 and len(split) == 4 and all(r["outcome"] == "ok" for r in split)
    assert "reference (solve_bvp) 0 (0 converged" in (out / "report.md").read_text()


def test_run_experiment_refuses_a_bad_worker_count(tmp_path):
    settings = Settings(runs=1, seed=0, scenarios=("none",), convergence=False, convergence_runs=1,
                        n_values=(1,), m_values=(10,))
    with pytest.raises(ValueError, match="workers must be from 1 to 256"):
        run_experiment(settings, tmp_path / "o", workers=MAX_WORKERS + 1)
    assert not (tmp_path / "o").exists()


def experiment_imports() -> dict[str, set[str]]:
    """Module -> the ``mavguide`` modules it imports, at the top or inside a function."""
    graph = {}
    for path in sorted((ROOT / "mavguide" / "experiment").glob("*.py")):
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                found.add(node.module)
            elif isinstance(node, ast.Import):
                found.update(alias.name for alias in node.names)
        graph[path.stem] = {name for name in found if name.startswith("mavguide")}
    return graph


def test_experiment_modules_are_short_acyclic_and_import_only_lower_layers():
    for path in (ROOT / "mavguide" / "experiment").glob("*.py"):
        assert len(path.read_text().splitlines()) <= 500, path.name
    graph = experiment_imports()
    allowed = ("mavguide.defaults", "mavguide.jsonfile", "mavguide.results_folder", "mavguide.model.",
               "mavguide.truth.", "mavguide.guidance.planning.", "mavguide.reference.", "mavguide.executor",
               "mavguide.experiment.")
    for module, imports in graph.items():
        assert all(name.startswith(allowed) for name in imports), (module, imports)
    # The package's own modules (the __init__ aside, which gathers them) in an order
    # where each imports only those before it: no cycle, lazy imports included.
    inner = {m: {i.rsplit(".", 1)[1] for i in imports if i.startswith("mavguide.experiment.")}
             for m, imports in graph.items() if m != "__init__"}
    ordered: list[str] = []
    while len(ordered) < len(inner):
        ready = [m for m in inner if m not in ordered and inner[m] <= set(ordered)]
        assert ready, f"import cycle among {sorted(set(inner) - set(ordered))}"
        ordered += sorted(ready)
    assert ordered[0] == "settings" and ordered[-1] == "run"


@pytest.mark.parametrize("args, message", [
    (["--scheduler", "nohost"],
     "argument --scheduler: expected a scheduler address tcp://HOST:PORT or tls://HOST:PORT, got 'nohost'"),
    (["--scheduler", "tcp://127.0.0.1:8786", "--workers", "2"], "--workers sizes the embedded cluster"),
])
def test_bad_scheduler_flags_exit_2_with_one_line(args, message, tmp_path, capsys):
    assert exit_code(["--out", str(tmp_path / "o"), "--quick", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"mavguide experiment: error: {message}") and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_an_unreachable_scheduler_exits_2_before_writing(tmp_path, capsys):
    from mavguide.launcher import free_port

    port = free_port(__import__("socket").SOCK_STREAM)
    assert experiment.main(["--out", str(tmp_path / "o"), "--quick", "--scheduler", f"tcp://127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"mavguide experiment: error: cannot reach the Dask scheduler at tcp://127.0.0.1:{port}: ")
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
@pytest.mark.integration
def test_the_experiment_on_a_dask_cluster_gives_the_embedded_numbers(tmp_path):
    """``dask scheduler`` + ``dask worker`` on loopback: the same rows as the embedded cluster."""
    import socket
    import time

    from mavguide.launcher import free_port

    port = free_port(socket.SOCK_STREAM)
    dask = str(Path(sys.executable).with_name("dask"))
    small = ["--runs", "1", "--skip-convergence", "--scenarios", "none,uni"]
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=child_env())]
    try:
        deadline = time.monotonic() + 30
        while socket.socket().connect_ex(("127.0.0.1", port)) != 0:
            assert time.monotonic() < deadline, "no scheduler"
            time.sleep(0.2)
        procs.append(subprocess.Popen([dask, "worker", f"tcp://127.0.0.1:{port}", "--nthreads", "1",
                                       "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      env=child_env()))
        cluster = subprocess.run([sys.executable, "-m", "mavguide", "experiment", "--out", str(tmp_path / "c"),
                                  *small, "--scheduler", f"tcp://127.0.0.1:{port}"],
                                 capture_output=True, text=True, env=child_env(), timeout=300)
    finally:
        for proc in reversed(procs):
            proc.terminate()
            proc.wait(20)
    assert cluster.returncode == 0, cluster.stderr
    assert f"tasks to run on the Dask cluster at tcp://127.0.0.1:{port}" in cluster.stderr
    embedded = subprocess.run([sys.executable, "-m", "mavguide", "experiment", "--out", str(tmp_path / "e"),
                               *small, "--workers", "1"], capture_output=True, text=True, env=child_env(), timeout=300)
    assert embedded.returncode == 0, embedded.stderr

    def numbers(out):  # every column but the compute times, by key
        return sorted(tuple(v for k, v in r.items() if k != "compute_s") for r in read_rows(out / "results.csv"))

    assert numbers(tmp_path / "c") == numbers(tmp_path / "e")


def test_figures_of_a_convergence_study_with_one_sweep_missing(tmp_path):
    # A stopped run (or one whose tasks were lost) has rows of the M sweep only: its figure is
    # written, the N sweep's is left out (a log axis of no data raised ValueError).
    from mavguide.experiment.plots import write_figures
    settings = Settings(runs=1, seed=0, scenarios=(), convergence=True, convergence_runs=1,
                        n_values=(1, 10), m_values=(10, 100))
    rows = [{"sweep": "M", "variant": "alg1-paper", "N": 100, "M": m, "case": 0, "status": 1, "outcome": "ok",
             "eps_r": 1.0 / m, "eps_v": 0.1 / m} for m in (10, 100)]
    figures, note = write_figures(tmp_path, settings, [], rows)
    assert [name for name, _ in figures] == ["convergence_M.png"] and note is None
    assert (tmp_path / "convergence_M.png").stat().st_size > 0
