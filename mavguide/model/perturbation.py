"""The perturbation ``f = a_d + a_w + a_g``, written once, compiled, on plain numbers.

Every integrator and kernel of the project (the guidance nodes, the true-dynamics
RK4, the numpy API :func:`mavguide.model.physics.perturbation`) calls
:func:`perturbation` here. The vehicle and environment constants arrive as one
packed float array ``phys`` (built by :func:`mavguide.model.physics.physics_params`)
with this index layout:

=====  ================  ================================================
index  name              value
=====  ================  ================================================
0      ``I_KD``          ``C_D / (2 m)`` (1/m)
1..3   ``I_AREA_X..Z``   the diagonal of the area matrix ``A`` (m^2)
4      ``I_GM``          gravitational parameter ``GM`` (m^3/s^2)
5      ``I_R_EARTH``     Earth radius ``R_E`` (m)
6      ``I_RHO0``        ISA sea-level density (kg/m^3)
7      ``I_LAPSE_T0``    ``L / T0`` (1/m)
8      ``I_EXPONENT``    ISA density exponent ``g0 / (L R) - 1``
9      ``I_WIND_MODEL``  wind model selector: :data:`WIND_PUSH` (the only one)
=====  ================  ================================================

New effects append indices (and raise :data:`SIZE`); a second wind model
(drag on the airspeed ``v - w``) would branch on ``phys[I_WIND_MODEL]``.
"""
from __future__ import annotations

import math

import numpy as np

from mavguide.model.jit import jit

__all__ = [
    "I_KD", "I_AREA_X", "I_AREA_Y", "I_AREA_Z", "I_GM", "I_R_EARTH", "I_RHO0", "I_LAPSE_T0", "I_EXPONENT",
    "I_WIND_MODEL",
    "SIZE", "WIND_PUSH", "density", "perturbation", "perturbation_rows",
]

I_KD, I_AREA_X, I_AREA_Y, I_AREA_Z, I_GM, I_R_EARTH, I_RHO0, I_LAPSE_T0, I_EXPONENT, I_WIND_MODEL = range(10)
SIZE = 10

#: Wind model codes (``phys[I_WIND_MODEL]``). "push": the paper's Eq. 37, a force
#: ``k rho(z) A |w| w`` from the gust alone, added to the still-air drag.
WIND_PUSH = 0.0


@jit
def density(z, phys):
    """ISA troposphere density ``rho0 (1 - L z / T0)^(g0 / (L R) - 1)`` (Eq. 35); NaN above ~44 km."""
    return phys[I_RHO0] * (1.0 - phys[I_LAPSE_T0] * z) ** phys[I_EXPONENT]


@jit
def perturbation(z, vx, vy, vz, wx, wy, phys):
    """``f = a_d + a_w + a_g`` (Eq. 40) at altitude ``z``, velocity ``v``, gust ``w``.

    Drag ``-k rho |v| A v``, wind push ``k rho (A_x |w_x| w_x, A_y |w_y| w_y, 0)``,
    gravity ``-GM / (R_E + z)^2`` along z, with ``k = C_D / 2m``. Returns ``(fx, fy, fz)``.
    """
    k_rho = phys[I_KD] * density(z, phys)
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    fx = -k_rho * speed * (phys[I_AREA_X] * vx) + k_rho * (phys[I_AREA_X] * abs(wx) * wx)
    fy = -k_rho * speed * (phys[I_AREA_Y] * vy) + k_rho * (phys[I_AREA_Y] * abs(wy) * wy)
    fz = -k_rho * speed * (phys[I_AREA_Z] * vz) - phys[I_GM] / (phys[I_R_EARTH] + z) ** 2
    return fx, fy, fz


@jit
def perturbation_rows(r, v, w, phys):
    """:func:`perturbation` for each row of ``r`` (n, 3), ``v`` (n, 3), ``w`` (n, 2): (n, 3)."""
    n = r.shape[0]
    out = np.empty((n, 3))
    for k in range(n):
        out[k, 0], out[k, 1], out[k, 2] = perturbation(r[k, 2], v[k, 0], v[k, 1], v[k, 2], w[k, 0], w[k, 1], phys)
    return out
