"""The bounded-plan search in a worker thread, so a real-time caller goes on meanwhile (pure numerics).

:func:`~mavguide.guidance.closed_loop.bounded.bounded_plan` tries up to 16 fixed-time plans:
tens of milliseconds on a quiet machine, over a second on two shared cores. A caller that
feeds a real-time vehicle its setpoints (PX4 drops out of offboard after ``COM_OF_LOSS_T``,
1 s, without them) cannot wait for it: :class:`BoundsSearch` runs one search at a time in a
daemon thread and hands its result back when asked. The search is Python over small numpy
arrays and short kernels (each well under a millisecond), so the interpreter's switch interval
bounds how long the caller's thread waits for the interpreter each time it wants it back (after
every socket call): at Python's default of 5 ms a setpoint loop doing a few of those per step
fell 20-50 ms behind; while a search runs the interval is :data:`SWITCH_INTERVAL`.

The plan found was made from the state the search started from (its ``t0``); the caller flies
it from there on, as it flies any plan made at an earlier state.
"""
from __future__ import annotations

import sys
import threading
from dataclasses import dataclass

import numpy as np

from mavguide.guidance.closed_loop.bounded import BoundedPlan, bounded_plan
from mavguide.guidance.closed_loop.engine import EngineSettings
from mavguide.guidance.planning.algorithm1 import Plan
from mavguide.model.physics import Environment

__all__ = ["BoundsSearch", "SearchJob", "SWITCH_INTERVAL", "warm_up"]

SWITCH_INTERVAL = 0.0005  # s: the interpreter's thread switch interval while a search runs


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
        interval = sys.getswitchinterval()
        sys.setswitchinterval(min(interval, SWITCH_INTERVAL))
        try:
            self._result = bounded_plan(job.optimal, job.rf, job.vf, job.env, job.engine, keep_T=job.keep_T,
                                        search=job.search)
        except BaseException as exc:  # handed to the caller on collect
            self._error = exc
        finally:
            sys.setswitchinterval(interval)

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


def warm_up() -> None:
    """Load (or compile, the first time) the kernels of a bounded search in this thread, before a
    flight: compiled in the worker during one, they would hold the interpreter for seconds."""
    from mavguide.guidance.planning.algorithm1 import plan_landing

    env, rf, vf = Environment(), np.zeros(3), np.array([0.0, 0.0, -0.5])
    optimal = plan_landing(np.array([20.0, -30.0, 40.0]), np.zeros(3), rf, vf, env)
    bounded_plan(optimal, rf, vf, env, EngineSettings(thrust_min=6.8, thrust_max=13.8, tilt_max_deg=45.0))
