"""``run_experiment``: the paper's Section 5 Monte Carlo, beside the reference solver.

Runs on the Dask executor (:mod:`mavguide.executor`: an embedded cluster of one
worker process per core by default, or a running Dask scheduler):

- the convergence study (Figs. 2-3): mean ``eps_r`` and ``eps_v`` of Algorithm 1
  against ``N`` (at ``M = 100``) and against ``M`` (at ``N = 100``), random
  initial conditions and random-direction gusts, for the paper's plain variant
  and for our default variant;
- the three scenarios (Tables 2-4): no wind, unidirectional and random-direction
  gusts; each random case solved by Algorithm 1 (paper variant, N = 50,
  M = 1000), Algorithm 1 (our default) and the ``solve_bvp`` reference, every
  plan flown in the true dynamics to get its landing error (Eq. 33).

Every finished row is appended to a CSV in the output folder at once, so an
interrupted run loses only the solves in flight; rerunning with the same
settings resumes. Case ``k`` of scenario ``s`` draws from
``default_rng([seed, s, k])``, so neither the resume nor the number of workers
changes any number.

At the end it writes ``report.md`` (see :mod:`mavguide.experiment.report`) and
the PNG figures (see :mod:`mavguide.experiment.plots`).
"""
from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from mavguide.executor import Remote, open_client, probe, worker_count
from mavguide.experiment.cases import build_tasks, compile_kernels, pending_tasks
from mavguide.experiment.plots import write_figures
from mavguide.experiment.pool import PoolResult, run_pool, warm_workers
from mavguide.experiment.report import RunInfo, write_report
from mavguide.experiment.settings import MAX_WORKERS, SOLVERS, Settings
from mavguide.experiment.tables import open_folder


@dataclass(frozen=True)
class ExperimentResult:
    """What :func:`run_experiment` did and where it wrote it."""

    out: Path
    report: Path
    workers: int
    tasks_run: int
    rows_written: int  # rows computed by this call
    rows_resumed: int  # rows found in ``out`` from earlier calls
    tasks_lost: int  # tasks whose every worker died (not written: a rerun resumes them)
    lines_dropped: int  # torn lines repaired before resuming
    wall_s: float
    figures: tuple[tuple[str, str], ...]  # (file name, caption)
    figure_note: str | None  # why the figures were skipped, if they were


def run_experiment(settings: Settings, out: Path | str, workers: int | None = None, *,
                   scheduler: Remote | None = None, solvers: Sequence[str] = SOLVERS, command: Sequence[str] = (),
                   log: Callable[[str], None] | None = None, progress: TextIO | None = None) -> ExperimentResult:
    """Run (or resume) the experiment of ``settings`` in folder ``out``.

    The tasks run on the embedded Dask cluster of ``workers`` processes (default
    every core), or on the running Dask cluster of ``scheduler``
    (:func:`~mavguide.executor.remote`; ``workers`` is then ignored). Only the
    solvers named in ``solvers`` run (the solvers are no setting: a later call
    with other solvers adds their rows to the same folder). ``command``
    is the command line named in the report; ``log`` receives one-line messages
    (torn lines dropped, tasks to run); the progress bar goes to ``progress``
    (default stderr).

    Raises :class:`~mavguide.experiment.tables.FolderError` if ``out`` cannot
    hold the run, :class:`~mavguide.executor.ExecutorError` if the scheduler
    cannot be reached, and ``KeyboardInterrupt`` after the queued tasks are
    cancelled (the finished rows are saved).
    """
    start = time.monotonic()
    workers = workers or os.cpu_count() or 1
    if not 1 <= workers <= MAX_WORKERS:
        raise ValueError(f"workers must be from 1 to {MAX_WORKERS} (got {workers})")
    out = Path(out)
    say = log or (lambda message: None)
    if scheduler is not None:
        scheduler = probe(scheduler)  # before anything is written
    folder = open_folder(out, settings)
    for name, dropped in folder.dropped.items():
        if dropped:
            say(f"dropped {dropped} torn line(s) from {folder.tables[name].path}")
    tasks = pending_tasks(build_tasks(settings, tuple(solvers)), folder.done)
    resumed = folder.rows_present
    already = f", {resumed} rows already in {out}" if resumed else ""
    pool = PoolResult(0, 0)
    if not tasks or scheduler is None:
        say(f"{len(tasks)} tasks to run on {workers} worker(s)" + already)
    if tasks:
        compile_kernels()  # the embedded cluster's workers load these from the cache
        with open_client(scheduler, workers) as client:
            if scheduler is not None:
                workers = worker_count(client)
                say(f"{len(tasks)} tasks to run on the Dask cluster at {scheduler.address} ({workers} worker thread(s))"
                    + already)
            warm_workers(client)
            pool = run_pool(tasks, folder.tables, client, progress or sys.stderr)
    written = pool.written

    results, convergence = folder.tables["results"].read(), folder.tables["convergence"].read()
    # The tables and figures are of the run's wind model; the other models' rows feed the comparison.
    main_rows = [r for r in results if r["wind_model"] == settings.wind_model]
    figures, figure_note = write_figures(out, settings, main_rows, convergence)
    info = RunInfo(argv=list(command), workers=workers, wall_s=time.monotonic() - start,
                   rows_now=written, rows_resumed=resumed)
    write_report(out / "report.md", settings, results, convergence, info, figures, figure_note)
    return ExperimentResult(out=out, report=out / "report.md", workers=workers, tasks_run=len(tasks),
                            rows_written=written, rows_resumed=resumed, tasks_lost=pool.lost,
                            lines_dropped=sum(folder.dropped.values()), wall_s=info.wall_s,
                            figures=tuple(figures), figure_note=figure_note)
