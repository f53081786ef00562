"""The bounded-plan search in a worker thread, so a real-time caller goes on meanwhile (pure numerics).

:func:`~mavguide.guidance.closed_loop.bounded.bounded_plan` tries up to 16 fixed-time plans:
tens of milliseconds on a quiet machine, over a second on two shared cores. A caller that
feeds a real-time vehicle its setpoints (PX4 drops out of offboard after ``COM_OF_LOSS_T``,
1 s, without them) cannot wait for it: :class:`BoundsSearch` runs one search at a time in a
daemon thread and hands its result back when asked. The search is Python over small numpy
arrays and short kernels (each well under a millisecond), so the interpreter's switch interval
(5 ms) bounds how long the caller's thread waits for its turn.

The plan found was made from the state the search started from (its ``t0``); the caller flies
it from there on, as it flies any plan made at an earlier state.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from mavguide.guidance.closed_loop.bounded import BoundedPlan, bounded_plan
from mavguide.guidance.closed_loop.engine import EngineSettings
from mavguide.guidance.planning.algorithm1 import Plan
from mavguide.model.physics import Environment

__all__ = ["BoundsSearch", "SearchJob"]


@dataclass(frozen=True)
class SearchJob:
    """One call of :func:`bounded_plan`: its arguments."""

    optimal: Plan
    rf: np.ndarray
    vf: np.ndarray
    env: Environment
    engine: EngineSettings
    keep_T: float | None
    search: bool


class BoundsSearch:
    """One bounded-plan search at a time, in a worker thread."""

    def __init__(self) -> None:
        self._thread: threading.Thread | None = None
        self._result: BoundedPlan | None = None
        self._error: BaseException | None = None
        self.job: SearchJob | None = None  # the search running or finished, not yet collected

    @property
    def busy(self) -> bool:
        """A search was started and its result not collected yet."""
        return self.job is not None

    def start(self, job: SearchJob) -> None:
        if self.busy:
            raise RuntimeError("a bounded-plan search is already running")
        self.job, self._result, self._error = job, None, None
        self._thread = threading.Thread(target=self._run, args=(job,), name="bounds-search", daemon=True)
        self._thread.start()

    def _run(self, job: SearchJob) -> None:
        try:
            self._result = bounded_plan(job.optimal, job.rf, job.vf, job.env, job.engine, keep_T=job.keep_T,
                                        search=job.search)
        except BaseException as exc:  # handed to the caller on collect
            self._error = exc

    def collect(self, timeout: float = 0.0) -> tuple[SearchJob, BoundedPlan] | None:
        """The finished search's job and result (waiting up to ``timeout`` s), else None. A search
        that raised raises here."""
        if self._thread is None or self.job is None:
            return None
        self._thread.join(timeout)
        if self._thread.is_alive():
            return None
        job, self.job, self._thread = self.job, None, None
        if self._error is not None:
            raise self._error
        assert self._result is not None
        return job, self._result
