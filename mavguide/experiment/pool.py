"""The process pool of ``mavguide experiment`` and its progress bar.

Tasks run in a spawn process pool; each finished row is appended to its CSV and
flushed at once, so an interrupted run loses only the solves in flight.
"""
from __future__ import annotations

import csv
import multiprocessing
import os
import signal
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import TextIO

from mavguide.experiment.cases import Task, run_task
from mavguide.experiment.tables import CsvTable

# Tasks queued per worker: enough to keep every worker busy, few enough that a
# run of a million tasks does not hold a million futures.
TASKS_IN_FLIGHT_PER_WORKER = 4


@dataclass
class Progress:
    """Progress bar on a stream; the time left is learned per kind of task.

    Tasks differ by orders of magnitude (a reference solve in gusts takes about
    a second, an Algorithm 1 solve a hundredth), so the estimate uses the mean
    wall time seen so far for each kind, with a rough prior before the first.
    """

    pending: dict[str, int]  # kind -> tasks left
    priors: dict[str, float]  # kind -> mean prior wall time of its tasks
    workers: int
    stream: TextIO = field(default_factory=lambda: sys.stderr)
    start: float = field(default_factory=time.monotonic)
    seen: dict[str, list] = field(default_factory=dict)  # kind -> [count, total wall]
    done: int = 0
    last_print: float = 0.0

    @classmethod
    def for_tasks(cls, tasks: list[Task], workers: int, stream: TextIO) -> Progress:
        pending: dict[str, int] = {}  # kind -> tasks
        prior_total: dict[str, float] = {}  # kind -> sum of the prior time estimates (s)
        for task in tasks:
            pending[task.kind] = pending.get(task.kind, 0) + 1
            prior_total[task.kind] = prior_total.get(task.kind, 0.0) + task.prior_s
        priors = {kind: prior_total[kind] / n for kind, n in pending.items()}
        return cls(pending, priors, workers, stream)

    def update(self, kind: str, wall: float) -> None:
        self.pending[kind] -= 1
        self.done += 1
        count_total = self.seen.setdefault(kind, [0, 0.0])
        count_total[0] += 1
        count_total[1] += wall
        self.show()

    def seconds_left(self) -> float:
        def mean(kind):
            if kind in self.seen:
                return self.seen[kind][1] / self.seen[kind][0]
            return self.priors[kind]
        return sum(n * mean(k) for k, n in self.pending.items()) / self.workers

    def show(self, final: bool = False) -> None:
        now = time.monotonic()
        tty = getattr(self.stream, "isatty", lambda: False)()
        # On a terminal redraw a few times a second; in a log, a line every 10 s.
        if not final and now - self.last_print < (0.2 if tty else 10.0):
            return
        self.last_print = now
        total = self.done + sum(self.pending.values())
        elapsed, left = now - self.start, self.seconds_left()
        # The bar shows the share of the estimated time: tasks differ too much to count them.
        frac = 1.0 if final or elapsed + left <= 0 else elapsed / (elapsed + left)
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        line = (f"[{bar}] {100 * frac:3.0f}% {self.done}/{total} tasks  "
                f"elapsed {clock(elapsed)}  left ~{clock(left)}")
        self.stream.write(("\r" + line if tty else line + "\n") + ("\n" if tty and final else ""))
        self.stream.flush()


def clock(seconds: float) -> str:
    """``H:MM:SS`` of a duration."""
    seconds = int(round(max(seconds, 0.0)))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


def _worker_init() -> None:
    # Ctrl-C reaches the whole process group: let the main process alone handle
    # it, so that the workers finish quietly instead of printing tracebacks.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_pool(tasks: list[Task], tables: dict[str, CsvTable], workers: int, stream: TextIO) -> int:
    """Run the tasks in a spawn process pool, appending each row as it finishes.

    Returns the number of rows written. ``KeyboardInterrupt`` propagates after
    the queued tasks are cancelled; every row written so far is on disk.
    """
    if not tasks:
        return 0
    progress = Progress.for_tasks(tasks, workers, stream)
    handles = {name: table.open_append() for name, table in tables.items()}
    writers = {name: csv.writer(handle, lineterminator="\n") for name, handle in handles.items()}
    # One BLAS thread per worker: the workers already fill the cores, and
    # oversubscription would distort the measured compute times.
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init)
    queue = iter(tasks)
    in_flight: dict[Future, Task] = {}
    written = 0
    try:
        _submit(pool, queue, in_flight, TASKS_IN_FLIGHT_PER_WORKER * workers)
        while in_flight:
            finished, _ = wait(in_flight, timeout=1.0, return_when=FIRST_COMPLETED)
            for future in finished:
                task = in_flight.pop(future)
                rows, wall = future.result()
                for row in rows:
                    writers[task.table].writerow(tables[task.table].cells(row))
                handles[task.table].flush()  # a finished case is on disk before the next
                written += len(rows)
                progress.update(task.kind, wall)
            _submit(pool, queue, in_flight, TASKS_IN_FLIGHT_PER_WORKER * workers)
            if not finished:
                progress.show()
        progress.show(final=True)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        for handle in handles.values():
            handle.close()
    return written


def _submit(pool: ProcessPoolExecutor, queue, in_flight: dict[Future, Task], limit: int) -> None:
    """Top up the pool's queue from ``queue`` to ``limit`` tasks in flight."""
    while len(in_flight) < limit:
        task = next(queue, None)
        if task is None:
            return
        in_flight[pool.submit(run_task, task)] = task
