"""Piecewise-constant horizontal wind gusts (paper Sec. 4.2), pure numerics.

A :class:`GustProfile` holds explicit switch times ``t`` (strictly increasing) and
the gust values ``w`` with one more row than switch times: ``w[0]`` holds before
``t[0]``, ``w[k]`` on ``[t[k-1], t[k])`` and ``w[-1]`` after the last switch. The
switch times are public so that integrators can restart there and the guidance
can put time nodes on them.

Scenarios: ``none`` (no wind), ``uni`` (w_x uniform in
[0, 10] m/s, w_y = 0) and ``any`` (w_x, w_y independent, uniform in [-10, 10]).
Gust durations are exponential with a mean of 5 s (a Poisson switching process,
our reading of "the average duration of each gust is 5 s").
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass, field

import numpy as np

from mavguide.defaults import GUST_SCENARIOS

MAX_GUST_SPEED = 10.0  # m/s
MEAN_GUST_DURATION = 5.0  # s
DEFAULT_HORIZON = 200.0  # s, far beyond a ~45 s landing; the last gust holds after it


@dataclass(frozen=True, eq=False)
class GustProfile:
    """Piecewise-constant gusts ``w(t) = (w_x, w_y)``.

    Parameters
    ----------
    t : ndarray, shape (S,)
        Switch times (s), strictly increasing.
    w : ndarray, shape (S + 1, 2)
        Gust values (m/s); row 0 holds before the first switch.
    """

    t: np.ndarray
    w: np.ndarray
    #: ``t`` as plain floats, for the lookups of one time at a time (:meth:`row`).
    switches: tuple[float, ...] = field(init=False, repr=False)

    def __post_init__(self):
        t = np.asarray(self.t, dtype=float).reshape(-1)
        w = np.asarray(self.w, dtype=float).reshape(-1, 2)
        if w.shape[0] != t.size + 1:
            raise ValueError(
                f"gust profile needs one more value row than switch times "
                f"(got {t.size} switch times and {w.shape[0]} rows)"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(w))):
            raise ValueError("gust profile holds a non-finite number")
        if t.size > 1 and np.any(np.diff(t) <= 0.0):
            raise ValueError("gust switch times must be strictly increasing")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "w", w)
        object.__setattr__(self, "switches", tuple(t.tolist()))

    @classmethod
    def calm(cls) -> GustProfile:
        """No wind at any time."""
        return cls(np.empty(0), np.zeros((1, 2)))

    @property
    def is_calm(self) -> bool:
        return not np.any(self.w)

    def index(self, t, left=None) -> np.ndarray:
        """Index of the gust row in force at ``t``.

        At a switch time the value after the switch is used, unless ``left`` (a
        boolean array like ``t``) asks for the value before it there.
        """
        idx = np.searchsorted(self.t, t, side="right")
        if left is not None:
            idx = idx - (np.asarray(left) & (np.searchsorted(self.t, t, side="left") != idx))
        return idx

    def at(self, t, left=None) -> np.ndarray:
        """Gust values at times ``t`` (shape ``t.shape + (2,)``)."""
        return self.w[self.index(t, left)]

    def row(self, t: float, left: bool = False) -> int:
        """:meth:`index` of one time (plain floats: the closed loop looks up one or two a step)."""
        return bisect.bisect_left(self.switches, t) if left else bisect.bisect_right(self.switches, t)

    def ends(self, t_start: float, t_end: float) -> np.ndarray:
        """The gusts in force over a step ``[t_start, t_end]`` at its ends, shape (2, 2): after a switch
        at ``t_start``, before one at ``t_end`` (``at([t_start, t_end], left=[False, True])``)."""
        return self.w[[self.row(t_start), self.row(t_end, left=True)]]

    def switches_between(self, t_start: float, t_end: float) -> np.ndarray:
        """Switch times strictly inside ``(t_start, t_end)``."""
        return self.t[(self.t > t_start) & (self.t < t_end)]

    def shifted(self, dt: float) -> GustProfile:
        """The same profile seen from a clock that starts ``dt`` seconds later."""
        keep = self.t > dt
        first = np.searchsorted(self.t, dt, side="right")
        return GustProfile(self.t[keep] - dt, self.w[first:])

    def to_dict(self) -> dict:
        """``{"t": [...], "w": [[wx, wy], ...]}``, the project's JSON form."""
        return {"t": self.t.tolist(), "w": self.w.tolist()}

    @classmethod
    def from_dict(cls, data) -> GustProfile:
        """Inverse of :meth:`to_dict`; raises ``ValueError`` with the reason."""
        if not isinstance(data, dict) or "t" not in data or "w" not in data:
            raise ValueError('gust profile must be an object with keys "t" and "w"')
        try:
            t = np.asarray(data["t"], dtype=float)
            w = np.asarray(data["w"], dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"gust profile holds a non-number: {exc}") from None
        if t.ndim != 1 or w.ndim != 2 or w.shape[1] != 2:
            raise ValueError('gust profile: "t" must be a list of numbers and "w" a list of [wx, wy] pairs')
        return cls(t, w)


def generate_gusts(
    scenario: str,
    seed: int | None = None,
    horizon: float = DEFAULT_HORIZON,
    mean_duration: float = MEAN_GUST_DURATION,
    max_speed: float = MAX_GUST_SPEED,
    rng: np.random.Generator | None = None,
) -> GustProfile:
    """Random gusts of a scenario (``none``, ``uni`` or ``any``).

    Parameters
    ----------
    scenario : str
    seed : int, optional
        Seed of a fresh ``numpy.random.default_rng``; ignored when ``rng`` is given.
    horizon : float
        Switches are drawn up to this time (s); the last gust holds after it.
    mean_duration : float
        Mean gust (constant piece) duration (s).
    max_speed : float
        Maximum gust speed per axis (m/s).
    rng : numpy.random.Generator, optional

    Returns
    -------
    GustProfile
    """
    if scenario not in GUST_SCENARIOS:
        raise ValueError(f"unknown wind scenario {scenario!r} (choose from {', '.join(GUST_SCENARIOS)})")
    if scenario == "none":
        return GustProfile.calm()
    rng = rng if rng is not None else np.random.default_rng(seed)
    # Draw more durations than needed, then cut at the horizon.
    count = int(3 * horizon / mean_duration) + 10
    times = np.cumsum(rng.exponential(mean_duration, size=count))
    times = times[times < horizon]
    rows = times.size + 1
    if scenario == "uni":
        w = np.column_stack([rng.uniform(0.0, max_speed, rows), np.zeros(rows)])
    else:
        w = rng.uniform(-max_speed, max_speed, size=(rows, 2))
    return GustProfile(times, w)
