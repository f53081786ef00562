"""The tasks of ``mavguide experiment`` on the Dask executor, and their progress bar.

Each finished row is appended to its CSV and flushed at once, so an interrupted
run loses only the solves in flight. The executor is :mod:`mavguide.executor`:
the embedded cluster or a running Dask scheduler.
"""
from __future__ import annotations

import csv
import subprocess
import sys
from dataclasses import dataclass
from typing import TextIO

from mavguide.executor import Lost, Progress, clock, run_stream, worker_count
from mavguide.experiment.cases import Task, run_task
from mavguide.results_folder import CsvTable

__all__ = ["PoolResult", "Progress", "clock", "run_pool", "warm_workers"]

# Tasks queued per worker: enough to keep every worker busy, few enough that a
# run of a million tasks does not hold a million futures.
TASKS_IN_FLIGHT_PER_WORKER = 4


@dataclass(frozen=True)
class PoolResult:
    """Rows written, and the tasks lost because every worker that ran them died."""

    written: int
    lost: int


def run_pool(tasks: list[Task], tables: dict[str, CsvTable], client, stream: TextIO) -> PoolResult:
    """Run the tasks on ``client``'s cluster, appending each row as it finishes.

    ``KeyboardInterrupt`` propagates after the queued tasks are cancelled; every
    row written so far is on disk. A lost task writes nothing: a rerun resumes it.
    """
    if not tasks:
        return PoolResult(0, 0)
    workers = worker_count(client)
    progress = Progress.for_tasks(tasks, workers, stream)
    handles = {name: table.open_append() for name, table in tables.items()}
    writers = {name: csv.writer(handle, lineterminator="\n") for name, handle in handles.items()}
    written = lost = 0
    try:
        for task, outcome in run_stream(client, run_task, tasks, TASKS_IN_FLIGHT_PER_WORKER * workers):
            if isinstance(outcome, Lost):
                lost += 1
                progress.update(task.kind, 0.0)
                continue
            rows, wall = outcome
            for row in rows:
                writers[task.table].writerow(tables[task.table].cells(row))
            handles[task.table].flush()  # a finished case is on disk before the next
            written += len(rows)
            progress.update(task.kind, wall)
        progress.show(final=True)
    finally:
        for handle in handles.values():
            handle.close()
    return PoolResult(written, lost)


def warm_workers(client) -> None:
    """Have every worker load Algorithm 1's kernels from numba's cache, compiled by another process.

    numba's kernels freshly compiled in a process and those loaded from its on-disk
    cache differ in the last bits (see :func:`~mavguide.experiment.cases.compile_kernels`):
    a short-lived process compiles them first on each worker's machine, so that every
    worker, on any machine, runs the cached code.
    """
    client.run(_compile_then_load)


def _compile_then_load() -> None:
    from mavguide.experiment.cases import compile_kernels

    subprocess.run([sys.executable, "-c", "from mavguide.experiment.cases import compile_kernels; "
                    "compile_kernels()"], check=True, capture_output=True, timeout=600)
    compile_kernels()


_ = clock  # re-exported: the command line prints durations with it
