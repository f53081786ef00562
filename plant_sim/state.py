"""The vehicle's state that its MAVLink services change (no I/O).

The services of :mod:`plant_sim.services` act on this object and on the vehicle's small
interface (``reply``, ``say``, ``advance``, ``state_changed``, ``inject``); the
vehicle reads it to fly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mavguide.mavlink import px4_modes


@dataclass
class VehicleState:
    """Mode, arming, failsafe and the offboard setpoint in force."""

    mode: int = px4_modes.AUTO_LOITER
    armed: bool = False
    failsafe: bool = False
    controller: tuple | None = None  # (src, link, address) of the setpoint source flying offboard
    setpoint_source: tuple | None = None  # the same, of the latest accepted setpoint
    setpoint: np.ndarray | None = None  # NED acceleration setpoint
    setpoint_ms: int | None = None  # the time_boot_ms that setpoint echoed
    rejected: int = 0  # setpoints refused (SYS_STATUS)
