"""The vehicle's clock and the link's round trip from MAVLink TIMESYNC (v2), pure numerics (no I/O).

TIMESYNC v2: a request carries ``tc1 = 0`` and ``ts1`` = the sender's clock in ns; the
reply carries ``tc1`` = the responder's clock in ns and echoes ``ts1``. The node
requests, and answers the vehicle's requests (PX4 sends them at 10 Hz).

From each reply to one of our requests, received at ``now``: the round trip
``rtt = now - ts1`` and one sample of the vehicle's clock, ``tc1`` at the local time
``(ts1 + now) / 2``. The vehicle's clock may run faster than ours (a simulator at a
speed factor): its rate is the least-squares slope over the kept samples, and the
clock now is the median of the samples advanced at that rate. A reply that answers
no request we sent, arrives before it was sent (from the future), took longer than
:data:`MAX_RTT`, or puts the vehicle's clock far from where the others do (a jump) is
counted in ``rejected`` and not used; a clock that stays jumped (the vehicle
rebooted) replaces the samples after :data:`JUMPS_TO_RESET` replies in a row.

A request sent together with the command answering a state (``stamp``: the state's time on
the vehicle's clock) measures that command's lead directly: the vehicle stamps its reply
with its clock when the request, and so the command, arrived; ``tc1 - stamp`` is how much
vehicle time after the state the command reached it (0 for a vehicle that waits for the
answer, lockstep). No clock fit is involved: such a reply is refused (and counted) only when
its lead is negative by more than :data:`JUMP` or longer than :data:`MAX_LEAD`.

:attr:`TimeSync.state_rate` is a second, independent reading of the same rate: the slope
of the states' own stamps (``time_boot_ms``) over the local time they were answered, over
the same span as the kept TIMESYNC samples. A simulator that cannot keep its speed factor
on a loaded machine (PX4 SIH at ``PX4_SIM_SPEED_FACTOR`` 5 ran at 2-5x) slows both alike.
"""
from __future__ import annotations

import statistics
from collections import deque
from dataclasses import dataclass, field

__all__ = ["TimeSync", "MAX_RTT", "MAX_LEAD"]

MAX_RTT = 2.0  # s: a slower reply says nothing useful about the clock
KEPT = 16  # samples in the filter
STATES = 1024  # states' (local, stamp) remembered for :attr:`TimeSync.state_rate`
PENDING = 64  # requests remembered until answered
MIN_FIT_SPAN = 0.01  # s of local time two samples must span for a slope
MIN_SPAN = 0.5  # s of local time the samples must span before a sample can be refused as a jump
JUMP = 0.25  # s of vehicle time (plus the round trip) a sample may stray from the prediction
JUMPS_TO_RESET = 8
MIN_RATE, MAX_RATE = 0.05, 100.0  # believable vehicle-clock rates (simulation speed factors)
MAX_LEAD = 1.0  # s of vehicle time: a longer measured lead is not believed


@dataclass
class TimeSync:
    """Filtered estimate of the vehicle's clock (s) and the link's round trip (s, local)."""

    samples: deque = field(default_factory=lambda: deque(maxlen=KEPT))  # (local mid s, vehicle s, rtt s)
    pending: dict = field(default_factory=dict)  # ts1 of our requests (ns) -> the state's stamp (s) or None
    leads: deque = field(default_factory=lambda: deque(maxlen=KEPT))  # measured leads (s of vehicle time)
    states: deque = field(default_factory=lambda: deque(maxlen=STATES))  # (local s, state stamp s)
    rejected: int = 0
    replies: int = 0
    _jumps: list = field(default_factory=list)

    def request(self, now_ns: int, stamp: float | None = None) -> tuple[int, int]:
        """``(tc1, ts1)`` of a request sent at ``now_ns``, with the command answering the state
        stamped ``stamp`` (s of the vehicle's clock) if given."""
        self.pending[now_ns] = stamp
        while len(self.pending) > PENDING:
            self.pending.pop(next(iter(self.pending)))
        return 0, now_ns

    @staticmethod
    def answer(ts1: int, now_ns: int) -> tuple[int, int]:
        """``(tc1, ts1)`` of the reply to the vehicle's request ``ts1``."""
        return now_ns, ts1

    def reply(self, tc1: int, ts1: int, now_ns: int) -> bool:
        """Take a reply to one of our requests; False (and counted) when it is not believed."""
        rtt = (now_ns - ts1) / 1e9
        if ts1 not in self.pending or not 0.0 <= rtt <= MAX_RTT or tc1 <= 0:
            self.rejected += 1
            return False
        stamp = self.pending.pop(ts1)
        sample = ((ts1 + now_ns) / 2e9, tc1 / 1e9, rtt)
        if stamp is not None:
            return self._lead(sample, stamp)
        if self._fitted and abs(sample[1] - self.vehicle_time(sample[0])) > JUMP + self.rate * rtt:
            self.rejected += 1
            self._jumps.append(sample)
            if len(self._jumps) >= JUMPS_TO_RESET:
                self.samples.clear()
                self.samples.extend(self._jumps)
                self._jumps.clear()
            return False
        self._jumps.clear()
        self.samples.append(sample)
        self.replies += 1
        return True

    def _lead(self, sample: tuple[float, float, float], stamp: float) -> bool:
        """A reply to a request sent with a command: the command's lead."""
        lead = sample[1] - stamp
        if not -JUMP <= lead <= MAX_LEAD:
            self.rejected += 1
            return False
        self.samples.append(sample)
        self.replies += 1
        self.leads.append(lead)
        return True

    @property
    def ready(self) -> bool:
        return len(self.samples) >= 3

    @property
    def _fitted(self) -> bool:
        return len(self.samples) >= 3 and self.samples[-1][0] - self.samples[0][0] >= MIN_SPAN

    @property
    def rtt(self) -> float | None:
        """Median round trip (s of local time) of the kept samples."""
        return statistics.median(s[2] for s in self.samples) if self.samples else None

    @property
    def rate(self) -> float:
        """Vehicle seconds per local second: the least-squares slope of the samples (1 before two)."""
        if len(self.samples) < 2 or self.samples[-1][0] - self.samples[0][0] < MIN_FIT_SPAN:
            return 1.0
        return min(max(_slope([s[0] for s in self.samples], [s[1] for s in self.samples]), MIN_RATE), MAX_RATE)

    @property
    def state_rate(self) -> float | None:
        """Vehicle seconds per local second from the states' stamps over the kept samples' span
        (None before it spans :data:`MIN_SPAN`)."""
        if not self.samples:
            return None
        kept = [s for s in self.states if s[0] >= self.samples[0][0]]
        if len(kept) < 3 or kept[-1][0] - kept[0][0] < MIN_SPAN:
            return None
        return _slope([s[0] for s in kept], [s[1] for s in kept])

    def vehicle_time(self, local_s: float) -> float:
        """The vehicle's clock (s) at local time ``local_s`` (s)."""
        rate = self.rate
        return statistics.median(v + rate * (local_s - x) for x, v, _ in self.samples)

    def lead(self, stamp_s: float, now_s: float) -> float | None:
        """How much vehicle time after the state stamped ``stamp_s`` a command sent now reaches
        the vehicle: the state's age on the vehicle's clock plus half the round trip."""
        self.states.append((now_s, stamp_s))
        if not self.ready:
            return None
        rtt = self.rtt or 0.0
        return self.vehicle_time(now_s) + 0.5 * self.rate * rtt - stamp_s


def _slope(xs: list[float], ys: list[float]) -> float:
    """Least-squares slope of ys over xs."""
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    sxx = sum((x - mx) ** 2 for x in xs)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sxx
