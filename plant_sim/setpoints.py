"""Offboard setpoint checks and the setpoint-stream monitor (no I/O)."""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from mavguide.mavlink.vocabulary import FORCE_SET, FRAME_LOCAL_NED, TYPE_MASK_ACCEL

MAX_SETPOINT = 1.0e4  # m/s^2 (~1000 g): anything larger is a corrupted or absurd setpoint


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
    accel = np.array([msg.afx, msg.afy, msg.afz], dtype=float)
    if not np.all(np.isfinite(accel)):
        return Rejection("nonfinite", "Setpoint rejected: non-finite acceleration")
    if np.max(np.abs(accel)) > MAX_SETPOINT:
        return Rejection("range", "Setpoint rejected: acceleration > 1e4 m/s^2")
    return accel


@dataclass
class SetpointMonitor:
    """Arrival times of accepted setpoints, in sim time and wall time.

    A stream counts as "streaming" when at least ``min_count`` setpoints arrived
    within the last ``window`` seconds of sim time (> 2 Hz over 0.5 s, like PX4's
    offboard entry check). In lockstep, sim time stands still without setpoints,
    so there the last setpoint must also be younger than the loss timeout in wall
    time.
    """

    window: float = 0.5
    min_count: int = 2
    sim_stamps: deque = field(default_factory=lambda: deque(maxlen=64))
    last_wall: float | None = None

    def record(self, sim_t: float, wall_t: float) -> None:
        self.sim_stamps.append(sim_t)
        self.last_wall = wall_t

    def sim_age(self, sim_now: float) -> float:
        """Sim time since the last setpoint (inf if none)."""
        return sim_now - self.sim_stamps[-1] if self.sim_stamps else float("inf")

    def wall_age(self, wall_now: float) -> float:
        """Wall time since the last setpoint (inf if none)."""
        return wall_now - self.last_wall if self.last_wall is not None else float("inf")

    def age(self, sim_now: float, wall_now: float, lockstep: bool) -> float:
        """Age used by the loss failsafe: wall time in lockstep, sim time otherwise."""
        return self.wall_age(wall_now) if lockstep else self.sim_age(sim_now)

    def streaming(self, sim_now: float, wall_now: float, lockstep: bool, loss_timeout: float) -> bool:
        recent = sum(1 for s in self.sim_stamps if s > sim_now - self.window - 1e-9)
        if recent < self.min_count:
            return False
        return not lockstep or self.wall_age(wall_now) <= loss_timeout
