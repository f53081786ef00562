"""``run_campaign``: N dispersed SITL landings on the Dask executor; ``rerun``: one run again, alone.

Run ``k`` draws its inputs from ``default_rng([seed, k])``
(:func:`~mavguide.campaign.dispersions.draw_run`), so neither the workers, nor
their number, nor a resume changes a number. Each run's row is appended to
``results.csv`` and flushed as it ends, its files beside it in ``runs/``.
"""
from __future__ import annotations

import csv
import functools
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from mavguide.campaign.dispersions import Dispersions, RunInputs, draw_run
from mavguide.campaign.folder import FolderError, open_folder, settings_json
from mavguide.campaign.report import ReportInfo, write_figures, write_report
from mavguide.campaign.task import COMPARED_FIELDS, FAILED, RUN_TIMEOUT, RunResult, fly_run
from mavguide.executor import Lost, Progress, Remote, open_client, probe, run_stream, worker_count
from mavguide.jsonfile import JsonFileError, read_json_object
from mavguide.results_folder import to_text

__all__ = ["CampaignResult", "Replay", "rerun", "run_campaign"]

#: Wall seconds of a run before the first one ends (the progress bar's prior).
PRIOR_RUN_S = 8.0
#: Runs queued per worker: each worker has its next run at hand, the queue stays short.
RUNS_IN_FLIGHT_PER_WORKER = 2


@dataclass(frozen=True)
class CampaignResult:
    """What :func:`run_campaign` did and where it wrote it."""

    out: Path
    report: Path
    workers: int
    runs_flown: int  # by this call
    runs_resumed: int  # found in the folder
    runs_lost: int  # every worker that ran them died: recorded as failed
    lines_dropped: int
    warm_up_s: float
    wall_s: float
    counts: dict[str, int]  # status -> runs in the folder
    figure_note: str | None


def run_campaign(dispersions: Dispersions, out: Path | str, runs: int, seed: int = 0, *,
                 scheduler: Remote | None = None, workers: int | None = None, command: Sequence[str] = (),
                 log: Callable[[str], None] | None = None, progress: TextIO | None = None,
                 timeout: float = RUN_TIMEOUT, telemetry: bool = False) -> CampaignResult:
    """Fly (or resume) runs ``0 .. runs-1`` of the campaign of ``seed`` and ``dispersions`` in ``out``.

    The runs go to the embedded cluster of ``workers`` processes (default one per
    core) or to the Dask scheduler ``scheduler`` (:func:`~mavguide.executor.remote`); each worker flies them on
    its warm plant and node processes (:mod:`~mavguide.campaign.warm`). ``telemetry``
    logs each run's node telemetry into ``runs/NNNNNN/telemetry/``. Raises
    :class:`~mavguide.campaign.folder.FolderError`, :class:`~mavguide.executor.ExecutorError`,
    or ``KeyboardInterrupt`` (every finished row is saved).
    """
    start = time.monotonic()
    say = log or (lambda message: None)
    out = Path(out)
    settings = settings_json(seed, dispersions)
    if scheduler is not None:
        scheduler = probe(scheduler)
    folder = open_folder(out, settings)
    if folder.dropped:
        say(f"dropped {folder.dropped} torn line(s) from {folder.results}")
    todo = [k for k in range(runs) if k not in folder.done]
    flown = lost = 0
    warm_s = 0.0
    where = "the embedded cluster" if scheduler is None else f"the Dask cluster at {scheduler.address}"
    count = 0
    if todo:
        with open_client(scheduler, workers) as client:
            count = worker_count(client)
            say(f"{len(todo)} runs to fly on {where} ({count} worker(s))"
                + (f", {len(folder.done)} already in {out}" if folder.done else ""))
            warm_s = _warm_up(client, dispersions)
            say(f"warm-up: one short landing on every worker, then its warm processes, {warm_s:.1f} s")
            bar = Progress({"run": len(todo)}, {"run": PRIOR_RUN_S}, count, progress or sys.stderr, unit="runs")
            fly = functools.partial(fly_on_worker, timeout=timeout, record=telemetry)
            inputs = (draw_run(dispersions, seed, k) for k in todo)
            with folder.appending() as (writer, handle):
                for run_inputs, outcome in run_stream(client, fly, inputs, RUNS_IN_FLIGHT_PER_WORKER * count):
                    if isinstance(outcome, Lost):
                        lost += 1
                        outcome = _lost_result(run_inputs, outcome.message)
                    folder.save(run_inputs, outcome, writer, handle)
                    flown += 1
                    bar.update("run", outcome.wall_s)
            bar.show(final=True)
    rows = folder.read()
    wall = time.monotonic() - start
    info = ReportInfo(command=list(command), where=where, workers=count, runs_now=flown, wall_s=wall)
    try:
        figures, note = write_figures(out, rows)
        write_report(out / "report.md", settings, rows, info, figures, note)
    except OSError as exc:
        raise folder.write_error(exc) from None
    counts: dict[str, int] = {}
    for row in rows:
        counts[row["status"]] = counts.get(row["status"], 0) + 1
    return CampaignResult(out=out, report=out / "report.md", workers=count, runs_flown=flown,
                          runs_resumed=len(folder.done), runs_lost=lost, lines_dropped=folder.dropped,
                          warm_up_s=warm_s, wall_s=wall, counts=counts, figure_note=note)


def _warm_up(client, dispersions: Dispersions) -> float:
    """On every worker: start its warm processes and fly one short landing on them.

    A kernel compiled in a process and one loaded from numba's on-disk cache differ
    in the last bits. The short landing (in the campaign's gusts and wind model, so
    the same kernels) writes the caches if they are cold; a pair that had to compile
    is replaced by one that loads them (:meth:`~mavguide.campaign.warm.LandingPool.warm_up`),
    as every replay's new processes do, so a run and its replay agree bit for bit.
    Workers that join later get the pool plugin too and start their pair at their first run
    (the caches are written by then).
    """
    from mavguide.campaign.warm import PoolPlugin

    start = time.monotonic()
    client.register_plugin(PoolPlugin())
    nominal = dispersions.vehicle.to_dict()
    inputs = RunInputs(run=-1, r0=(0.0, 0.0, 150.0), v0=(0.0, 0.0, -15.0), wind=dispersions.wind,
                       wind_model=dispersions.wind_model, gust_seed=0, vehicle_seed=0, vehicle=nominal,
                       nominal=nominal)
    client.run(_warm_up_worker, inputs)
    return time.monotonic() - start


def _warm_up_worker(inputs: RunInputs, dask_worker=None) -> None:
    from mavguide.campaign.warm import worker_pool

    pool = worker_pool(dask_worker)
    if pool is not None:
        pool.warm_up(inputs)
    else:
        fly_run(inputs)


def fly_on_worker(inputs: RunInputs, timeout: float = RUN_TIMEOUT, record: bool = False) -> RunResult:
    """The campaign's task (:func:`mavguide.campaign.warm.fly_on_worker`, imported on the worker)."""
    from mavguide.campaign.warm import fly_on_worker as fly_warm

    return fly_warm(inputs, timeout, record)


def _lost_result(inputs: RunInputs, message: str) -> RunResult:
    row = {"run": inputs.run, "status": FAILED, "message": message}
    return RunResult(row=row, touchdown={}, summary={}, wind=None, node_stderr="", plant_stderr="", wall_s=0.0)


@dataclass(frozen=True)
class Replay:
    """A run flown again from its recorded inputs, beside its recorded row."""

    run: int
    differences: tuple[str, ...]  # "field: recorded X, now Y" for each compared field that changed
    row: dict

    @property
    def identical(self) -> bool:
        return not self.differences


def rerun(out: Path | str, runs: Sequence[int], timeout: float = RUN_TIMEOUT) -> list[Replay]:
    """Fly runs of the campaign in ``out`` again, here, one at a time, from their ``inputs.json``.

    Each replay is written to ``runs/NNNNNN/rerun.json`` (``results.csv`` is not
    touched) and compared with the recorded row on :data:`~mavguide.campaign.task.COMPARED_FIELDS`.
    """
    out = Path(out)
    try:
        settings = read_json_object(out / "settings.json", f"--out {out}")
    except JsonFileError as exc:
        raise FolderError(f"{exc}: not a campaign folder") from None
    folder = open_folder(out, settings)
    recorded = _recorded_rows(folder.results)
    missing = [k for k in runs if k not in recorded]
    if missing:
        raise FolderError(f"no recorded run {', '.join(map(str, missing))} in {folder.results}")
    replays = []
    for k in runs:
        result = fly_run(folder.inputs(k), timeout=timeout)
        diffs = tuple(f"{name}: recorded {recorded[k][name] or '-'}, now {to_text(result.row.get(name)) or '-'}"
                      for name in COMPARED_FIELDS if recorded[k][name] != to_text(result.row.get(name)))
        (folder.run_dir(k) / "rerun.json").write_text(json.dumps(
            {"row": result.row, "differences": diffs, "touchdown": result.touchdown, "summary": result.summary},
            indent=1, default=str) + "\n")
        replays.append(Replay(k, diffs, result.row))
    return replays


def _recorded_rows(path: Path) -> dict[int, dict[str, str]]:
    with path.open(newline="") as handle:
        return {int(row["run"]): row for row in csv.DictReader(handle)}
