"""Offboard setpoint checks and the setpoint-stream monitor (no I/O)."""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from mavguide.mavlink.vocabulary import FORCE_SET, FRAME_LOCAL_NED, TYPE_MASK_ACCEL

MAX_SETPOINT = 1.0e4  # m/s^2 (~1000 g): anything larger is a corrupted or absurd setpoint
EPS = 1e-9  # s: a frame's sim time k / rate exactly a span old is not older than it


@dataclass(frozen=True)
class Rejection:
    """Why a setpoint was refused: ``key`` for rate limiting, ``text`` for STATUSTEXT."""

    key: str
    text: str


def check_setpoint(msg, sysid: int, compid: int) -> Rejection | np.ndarray:
    """Validate a SET_POSITION_TARGET_LOCAL_NED.

    Returns
    -------
    ndarray or Rejection
        The acceleration setpoint ``(afx, afy, afz)`` (NED, m/s^2) if it can be
        honoured, else the reason it cannot.
    """
    if msg.target_system not in (0, sysid):
        return Rejection("system", f"Setpoint rejected: target system {msg.target_system}")
    if msg.target_component not in (0, compid):
        return Rejection("component", f"Setpoint rejected: target component {msg.target_component}")
    if msg.coordinate_frame != FRAME_LOCAL_NED:
        return Rejection("frame", f"Setpoint rejected: frame {msg.coordinate_frame} (need {FRAME_LOCAL_NED})")
    if msg.type_mask & FORCE_SET:
        return Rejection("force", "Setpoint rejected: FORCE_SET unsupported")
    if msg.type_mask != TYPE_MASK_ACCEL:
        return Rejection("mask", f"Setpoint rejected: type_mask {msg.type_mask} (need {TYPE_MASK_ACCEL})")
    accel = (float(msg.afx), float(msg.afy), float(msg.afz))  # plain floats: checked on every step
    if not all(map(math.isfinite, accel)):
        return Rejection("nonfinite", "Setpoint rejected: non-finite acceleration")
    if max(map(abs, accel)) > MAX_SETPOINT:
        return Rejection("range", "Setpoint rejected: acceleration > 1e4 m/s^2")
    return np.array(accel)


@dataclass
class SetpointMonitor:
    """Arrival times of accepted setpoints, each as (sim time, wall time).

    In real-time mode a setpoint goes stale only when it is older than a span in
    both sim time and wall time: at ``--speedup K > 1`` a gap of 0.3 s of wall time on a
    loaded machine (1.5 s of sim time at K = 5) is no silence of the sender, which could
    not have sent in it; in slow motion (K < 1) the span is sim time, as in PX4 SITL; at
    K = 1 the two clocks agree. In lockstep, sim time stands still without setpoints, so
    there loss is wall time alone.

    The stream counts as "streaming" when at least ``min_count`` setpoints are younger
    than ``window`` (> 2 Hz over 0.5 s, like PX4's offboard entry check; in lockstep the
    window is sim time and the last setpoint must also be younger than the loss timeout
    in wall time).
    """

    window: float = 0.5
    min_count: int = 2
    stamps: deque = field(default_factory=lambda: deque(maxlen=64))

    def record(self, sim_t: float, wall_t: float) -> None:
        self.stamps.append((sim_t, wall_t))

    def lost(self, sim_now: float, wall_now: float, lockstep: bool, timeout: float) -> bool:
        """Whether the last setpoint is older than ``timeout`` (or none came): the loss failsafe's test."""
        if not self.stamps:
            return True
        sim_t, wall_t = self.stamps[-1]
        if lockstep:
            return wall_now - wall_t > timeout + EPS
        return _stale(sim_now - sim_t, wall_now - wall_t, timeout)

    def streaming(self, sim_now: float, wall_now: float, lockstep: bool, loss_timeout: float) -> bool:
        if lockstep:
            recent = sum(1 for sim_t, _ in self.stamps if sim_now - sim_t <= self.window + EPS)
            return recent >= self.min_count and not self.lost(sim_now, wall_now, lockstep, loss_timeout)
        recent = sum(1 for sim_t, wall_t in self.stamps if not _stale(sim_now - sim_t, wall_now - wall_t, self.window))
        return recent >= self.min_count


def _stale(sim_age: float, wall_age: float, span: float) -> bool:
    """Real-time mode: older than ``span`` in sim time and in wall time."""
    return sim_age > span + EPS and wall_age > span + EPS
