"""A progress bar on a stream, with the time left learned per kind of task."""
from __future__ import annotations

import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Protocol, TextIO

__all__ = ["Progress", "clock"]


class _Estimated(Protocol):
    @property
    def kind(self) -> str: ...

    @property
    def prior_s(self) -> float: ...


@dataclass
class Progress:
    """Progress bar on a stream; the time left is learned per kind of task.

    Tasks may differ by orders of magnitude (a reference solve in gusts takes about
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
    unit: str = "tasks"

    @classmethod
    def for_tasks(cls, tasks: Iterable[_Estimated], workers: int, stream: TextIO, unit: str = "tasks") -> Progress:
        pending: dict[str, int] = {}  # kind -> tasks
        prior_total: dict[str, float] = {}  # kind -> sum of the prior time estimates (s)
        for task in tasks:
            pending[task.kind] = pending.get(task.kind, 0) + 1
            prior_total[task.kind] = prior_total.get(task.kind, 0.0) + task.prior_s
        priors = {kind: prior_total[kind] / n for kind, n in pending.items()}
        return cls(pending, priors, workers, stream, unit=unit)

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
        # The bar shows the share of the estimated time: tasks may differ too much to count them.
        frac = 1.0 if final or elapsed + left <= 0 else elapsed / (elapsed + left)
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        line = (f"[{bar}] {100 * frac:3.0f}% {self.done}/{total} {self.unit}  "
                f"elapsed {clock(elapsed)}  left ~{clock(left)}")
        self.stream.write(("\r" + line if tty else line + "\n") + ("\n" if tty and final else ""))
        self.stream.flush()


def clock(seconds: float) -> str:
    """``H:MM:SS`` of a duration."""
    seconds = int(round(max(seconds, 0.0)))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"
