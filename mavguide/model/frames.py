"""Frame conversions between the paper's ENU frame and MAVLink's LOCAL_NED, and from ENU about a home
to geodetic coordinates.

ENU -> NED is ``(n, e, d) = (y, x, -z)``; the map is its own inverse and applies
to positions, velocities and accelerations alike.
"""
from __future__ import annotations

import math

import numpy as np

from mavguide.model.vehicle import G0

#: ENU -> NED as a gather and a sign flip (one indexing and one product: the node and the plant
#: convert every state and setpoint of every step).
_SWAP = np.array([1, 0, 2])
_FLIP = np.array([1.0, 1.0, -1.0])
EARTH_RADIUS = 6_378_137.0  # m, WGS-84 equatorial: the local tangent plane's scale


def enu_to_ned(vec) -> np.ndarray:
    """ENU ``(..., 3)`` -> NED ``(..., 3)``."""
    return np.asarray(vec, dtype=float)[..., _SWAP] * _FLIP


ned_to_enu = enu_to_ned  # the swap-and-negate map is an involution


def enu_to_geodetic(pos_enu, home) -> tuple[float, float, float]:
    """Latitude, longitude (degrees) and altitude (m) of an ENU position about ``home`` (latitude,
    longitude, altitude) on the local tangent plane (spherical Earth: metres off at tens of km)."""
    lat0, lon0, alt0 = home
    east, north, up = pos_enu
    lat = lat0 + math.degrees(north / EARTH_RADIUS)
    lon = lon0 + math.degrees(east / (EARTH_RADIUS * math.cos(math.radians(lat0))))
    return lat, lon, alt0 + up


def control_to_setpoint_ned(a_c_enu) -> np.ndarray:
    """The paper's control ``a_c`` (ENU) -> MAVLink acceleration setpoint (NED).

    Setpoints carry the kinematic acceleration with standard gravity compensated
    by the vehicle, so ``a_sp = ned(a_c) + (0, 0, g0)``.
    """
    sp = enu_to_ned(a_c_enu)
    sp[..., 2] += G0
    return sp


def setpoint_ned_to_thrust_enu(a_sp_ned) -> np.ndarray:
    """MAVLink acceleration setpoint (NED) -> the vehicle's thrust (specific force, ENU).

    Inverse of :func:`control_to_setpoint_ned`: ``thrust_ned = a_sp - (0, 0, g0)``.
    """
    thrust_ned = np.array(a_sp_ned, dtype=float)
    thrust_ned[..., 2] -= G0
    return ned_to_enu(thrust_ned)
