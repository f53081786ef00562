"""The vehicle and the physics' pinned constants, as plain numbers.

Light on purpose (no numpy): command lines, profiles and settings name the vehicle
without loading the models. :mod:`mavguide.model.physics` computes with them.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["GM", "R_EARTH", "G0", "RHO0", "T0", "LAPSE", "R_GAS", "ISA_EXPONENT", "ISA_CEILING", "Vehicle",
           "FALCON9"]

# Pinned constants: every part of the project computes the same physics.
GM = 3.986004418e14  # m^3/s^2
R_EARTH = 6.371e6  # m
G0 = 9.80665  # m/s^2, standard gravity (density exponent, setpoint compensation)
RHO0 = 1.225  # kg/m^3, ISA sea level
T0 = 288.15  # K, ISA sea level
LAPSE = 0.0065  # K/m, troposphere temperature decrease with altitude
R_GAS = 287.1  # J/(kg K)
ISA_EXPONENT = G0 / (LAPSE * R_GAS) - 1.0
ISA_CEILING = 11_000.0  # m, the troposphere model is valid below this


@dataclass(frozen=True)
class Vehicle:
    """Rigid point-mass vehicle: mass, drag coefficient and per-axis areas.

    The defaults are the paper's Falcon 9 first stage (Table 1 and Sec. 5.1).
    """

    mass: float = 1.39e5  # kg
    cd: float = 0.82
    area_x: float = 110.16  # m^2, lateral
    area_y: float = 110.16  # m^2, lateral
    area_z: float = 10.52  # m^2, axial

    @property
    def areas(self) -> tuple[float, float, float]:
        """The diagonal of the area matrix ``A``, ``(A_x, A_y, A_z)``."""
        return (self.area_x, self.area_y, self.area_z)

    @property
    def drag_factor(self) -> float:
        """``C_D / (2 m)``, the factor in front of every aerodynamic term."""
        return self.cd / (2.0 * self.mass)


FALCON9 = Vehicle()
