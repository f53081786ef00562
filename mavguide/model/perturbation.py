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
9      ``I_WIND_MODEL``  wind model code: :data:`WIND_PUSH` or :data:`WIND_AIRSPEED`
=====  ================  ================================================

The two wind models (two readings of the paper's Eq. 38, see ``docs/design.md``):

- ``push`` (:data:`WIND_PUSH`): still-air drag on ``v`` plus a push from the gust
  alone, ``a_d + a_w = -k rho |v| A v + k rho (A_x |w_x| w_x, A_y |w_y| w_y, 0)``;
- ``airspeed`` (:data:`WIND_AIRSPEED`): drag on the air-relative velocity
  ``u = v - w`` with ``w = (w_x, w_y, 0)``: ``a_d + a_w = -k rho |u| A u``.

New effects append indices (and raise :data:`SIZE`).
"""
from __future__ import annotations

import math

import numpy as np

from mavguide.defaults import WIND_MODEL_NAMES
from mavguide.model.jit import jit

__all__ = [
    "I_KD", "I_AREA_X", "I_AREA_Y", "I_AREA_Z", "I_GM", "I_R_EARTH", "I_RHO0", "I_LAPSE_T0", "I_EXPONENT",
    "I_WIND_MODEL", "SIZE", "WIND_PUSH", "WIND_AIRSPEED", "WIND_MODELS", "wind_model_code",
    "density", "perturbation", "perturbation_rows", "jacobians",
]

I_KD, I_AREA_X, I_AREA_Y, I_AREA_Z, I_GM, I_R_EARTH, I_RHO0, I_LAPSE_T0, I_EXPONENT, I_WIND_MODEL = range(10)
SIZE = 10

#: Wind model codes (``phys[I_WIND_MODEL]``).
WIND_PUSH = 0.0
WIND_AIRSPEED = 1.0
#: The wind models by name (:data:`mavguide.defaults.WIND_MODEL_NAMES`, what command lines offer),
#: the registry every dataclass checks against.
WIND_MODELS = dict(zip(WIND_MODEL_NAMES, (WIND_PUSH, WIND_AIRSPEED), strict=True))


def wind_model_code(name: str) -> float:
    """The code of a wind model name; ``ValueError`` naming the choices otherwise."""
    try:
        return WIND_MODELS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown wind model {name!r} (choose from {', '.join(WIND_MODELS)})") from None


@jit
def density(z, phys):
    """ISA troposphere density ``rho0 (1 - L z / T0)^(g0 / (L R) - 1)`` (Eq. 35); NaN above ~44 km."""
    return phys[I_RHO0] * (1.0 - phys[I_LAPSE_T0] * z) ** phys[I_EXPONENT]


@jit
def perturbation(z, vx, vy, vz, wx, wy, phys):
    """``f = a_d + a_w + a_g`` (Eq. 40) at altitude ``z``, velocity ``v``, gust ``w``.

    Aerodynamics by ``phys[I_WIND_MODEL]`` (module docstring), gravity
    ``-GM / (R_E + z)^2`` along z, with ``k = C_D / 2m``. Returns ``(fx, fy, fz)``.
    """
    k_rho = phys[I_KD] * density(z, phys)
    gravity = -phys[I_GM] / (phys[I_R_EARTH] + z) ** 2
    if phys[I_WIND_MODEL] == WIND_AIRSPEED:
        ux, uy = vx - wx, vy - wy
        air = math.sqrt(ux * ux + uy * uy + vz * vz)
        return (-k_rho * air * (phys[I_AREA_X] * ux), -k_rho * air * (phys[I_AREA_Y] * uy),
                -k_rho * air * (phys[I_AREA_Z] * vz) + gravity)
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    fx = -k_rho * speed * (phys[I_AREA_X] * vx) + k_rho * (phys[I_AREA_X] * abs(wx) * wx)
    fy = -k_rho * speed * (phys[I_AREA_Y] * vy) + k_rho * (phys[I_AREA_Y] * abs(wy) * wy)
    fz = -k_rho * speed * (phys[I_AREA_Z] * vz) + gravity
    return fx, fy, fz


@jit
def perturbation_rows(r, v, w, phys):
    """:func:`perturbation` for each row of ``r`` (n, 3), ``v`` (n, 3), ``w`` (n, 2): (n, 3)."""
    n = r.shape[0]
    out = np.empty((n, 3))
    for k in range(n):
        out[k, 0], out[k, 1], out[k, 2] = perturbation(r[k, 2], v[k, 0], v[k, 1], v[k, 2], w[k, 0], w[k, 1], phys)
    return out


@jit
def jacobians(z, vx, vy, vz, wx, wy, phys):
    """``df/dr`` and ``df/dv`` (3 x 3 each) of :func:`perturbation` at one state.

    Only the z column of ``df/dr`` is non-zero (density and gravity depend on altitude
    alone). With ``u`` the velocity the drag acts on, ``df/dv = -k rho (|u| A + (A u) u^T / |u|)``,
    exactly zero at ``u = 0`` (the drag is ``O(|u|^2)`` there). The numpy form for many states is
    :func:`mavguide.model.physics.perturbation_jacobians`.
    """
    base = 1.0 - phys[I_LAPSE_T0] * z
    rho = phys[I_RHO0] * base ** phys[I_EXPONENT]
    drho = -phys[I_RHO0] * phys[I_EXPONENT] * phys[I_LAPSE_T0] * base ** (phys[I_EXPONENT] - 1.0)
    kd = phys[I_KD]
    areas = (phys[I_AREA_X], phys[I_AREA_Y], phys[I_AREA_Z])
    airspeed = phys[I_WIND_MODEL] == WIND_AIRSPEED
    u = (vx - wx, vy - wy, vz) if airspeed else (vx, vy, vz)
    speed = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    dfdr = np.zeros((3, 3))
    dfdv = np.zeros((3, 3))
    for i in range(3):
        aero_per_rho = -kd * speed * areas[i] * u[i]
        if not airspeed and i < 2:
            w = wx if i == 0 else wy
            aero_per_rho += kd * areas[i] * abs(w) * w
        dfdr[i, 2] = drho * aero_per_rho
        dfdv[i, i] = -kd * rho * speed * areas[i]
        if speed > 0.0:
            for j in range(3):
                dfdv[i, j] -= kd * rho * areas[i] * u[i] * u[j] / speed
    dfdr[2, 2] += 2.0 * phys[I_GM] / (phys[I_R_EARTH] + z) ** 3
    return dfdr, dfdv
