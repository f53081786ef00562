"""The true dynamics' compiled kernels, loaded while the plant already talks.

Loading them (numba's import and its cache: about a second on a warm cache) before the
first datagram would keep a new plant silent that long. :class:`KernelLoad` flies one
step of the initial state, a result thrown away, in a thread: the first HEARTBEAT goes out
at once and the links are served meanwhile (the load is mostly Python, which gives up the
GIL at every switch interval). While it loads, arming is temporarily rejected, as PX4
rejects it until its estimator is ready: on a busy machine the load takes seconds (9.6 s
once in CI), and a first flown step that waited for it stopped the plant's loop that long,
so that the node heard nothing and gave the vehicle up. The first step flown still waits
for a load that is not done (a vehicle driven without the app), so the step is never
compiled twice.

A first step that does not integrate is a :class:`StartError` (a profile and initial
state beyond the truth model), which the plant reports as a usage error.
"""
from __future__ import annotations

import logging
import threading
import time

import numpy as np

from mavguide.truth.dynamics import COAST, Dynamics, ThrustLaw

__all__ = ["KernelLoad", "StartError"]

log = logging.getLogger("plant_sim.kernels")


class StartError(ValueError):
    """The vehicle cannot be flown from its initial state (the first step does not integrate)."""


class KernelLoad:
    """One throw-away step of ``dyn`` from ``(r0, v0)``, in a thread once :meth:`start` is called."""

    def __init__(self, dyn: Dynamics, r0, v0):
        self._dyn = dyn
        self._r0, self._v0 = np.asarray(r0, float), np.asarray(v0, float)
        self._thread: threading.Thread | None = None
        self._error: str | None = None

    def start(self) -> None:
        """Start the load in the background (once)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._load, name="plant-kernels", daemon=True)
            self._thread.start()

    @property
    def done(self) -> bool:
        return self._thread is not None and not self._thread.is_alive()

    @property
    def loading(self) -> bool:
        """Started and not done: the vehicle is not ready to fly (arming is temporarily rejected)."""
        return self._thread is not None and self._thread.is_alive()

    def wait(self) -> None:
        """Until the kernels are loaded (started here if need be); :class:`StartError` if the step failed."""
        self.start()
        assert self._thread is not None  # set by start
        self._thread.join()
        if self._error is not None:
            raise StartError(self._error)

    def _load(self) -> None:
        began = time.perf_counter()
        try:
            self._dyn.step(0.0, self._r0, self._v0, 1e-3, ThrustLaw(COAST))
        except FloatingPointError as exc:
            self._error = f"the initial state does not integrate with this vehicle ({exc})"
        log.info("kernels loaded in %.3f s", time.perf_counter() - began)
