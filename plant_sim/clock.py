"""Sim-time grid and real-time pacing.

Sim time is a frame counter ``k``: frame ``k`` is sim time ``k / rate`` and is
stamped ``time_boot_ms = round(1000 k / rate)``. Counting integers (not adding
``dt`` repeatedly) keeps the stamps exact and identical between runs.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StepGrid:
    """Frame ``k`` <-> sim time and its ``time_boot_ms`` stamp."""

    rate: float

    @property
    def dt(self) -> float:
        return 1.0 / self.rate

    def time(self, k: int) -> float:
        """Sim time of frame ``k`` (s)."""
        return k / self.rate

    def ms(self, k: int) -> int:
        """``time_boot_ms`` of frame ``k`` (wraps like the uint32 field)."""
        return int(round(1000.0 * k / self.rate)) % (1 << 32)

    def ns(self, k: int) -> int:
        """Sim time of frame ``k`` in ns (TIMESYNC)."""
        return int(round(1e9 * k / self.rate))


@dataclass
class RealTimePacer:
    """Wall-clock deadlines of the frames in real-time mode (``--speedup K``)."""

    grid: StepGrid
    speedup: float
    start_wall: float

    def due(self, k: int) -> float:
        """Wall time (``time.monotonic``) at which frame ``k`` is due."""
        return self.start_wall + self.grid.time(k) / self.speedup
