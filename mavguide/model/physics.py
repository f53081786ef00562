"""Earth-landing perturbation models of the paper (Sec. 4), pure numerics.

Everything here works in the paper's frame (ENU: x east, y north, z up, landing
pad at the origin) and SI units, and is vectorised: positions and velocities are
arrays of shape ``(..., 3)``, wind values of shape ``(..., 2)``.

The perturbation acceleration is ``f(t, r, v) = a_d + a_w + a_g`` (Eq. 40):

- drag and wind by one of two models (``wind_model``, the two readings of Eq. 38):
  ``"push"``: ``a_d = -(C_D / 2m) rho(z) |v| (A v)`` with ``A = diag(A_x, A_y, A_z)``
  plus ``a_w = (C_D / 2m) rho(z) (A_x |w_x| w_x, A_y |w_y| w_y, 0)``;
  ``"airspeed"``: ``a_d + a_w = -(C_D / 2m) rho(z) |u| (A u)``, ``u = v - (w_x, w_y, 0)``;
- gravity ``a_g = -GM / (R_E + z)^2`` along z.

The formula is written once, as a compiled function on plain numbers
(:func:`mavguide.model.perturbation.perturbation`); :func:`perturbation` here is its
vectorised numpy face and :func:`physics_params` the one packing of the constants
that every compiled caller receives. The Jacobians are analytic (numpy).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mavguide.defaults import WIND_MODEL
from mavguide.model import perturbation as _pert
from mavguide.model.gusts import GustProfile
from mavguide.model.vehicle import FALCON9, GM, ISA_EXPONENT, LAPSE, R_EARTH, RHO0, T0, Vehicle


def isa_density(z):
    """ISA troposphere air density (kg/m^3) at altitude ``z`` (m), Eq. 35.

    ``rho(z) = rho0 (1 - L z / T0)^(g0 / (L R) - 1)``. Valid below 11 km; it is
    evaluated as written above that; beyond 44.3 km its base turns negative and
    the result is NaN, which callers detect and report.
    """
    with np.errstate(invalid="ignore"):
        return RHO0 * (1.0 - (LAPSE / T0) * np.asarray(z, dtype=float)) ** ISA_EXPONENT


def isa_density_slope(z):
    """``d rho / dz`` of :func:`isa_density` (kg/m^4), for the Jacobians."""
    base = 1.0 - (LAPSE / T0) * np.asarray(z, dtype=float)
    with np.errstate(invalid="ignore"):
        return -RHO0 * ISA_EXPONENT * (LAPSE / T0) * base ** (ISA_EXPONENT - 1.0)


def gravity(z):
    """Inverse-square gravity along z (m/s^2, negative: pointing down), Eq. 39."""
    return -GM / (R_EARTH + np.asarray(z, dtype=float)) ** 2


def physics_params(vehicle: Vehicle = FALCON9, wind_model: str = WIND_MODEL) -> np.ndarray:
    """The constants of :func:`mavguide.model.perturbation.perturbation` packed in one array.

    The index layout is documented in :mod:`mavguide.model.perturbation`
    (``C_D / 2m``, areas, ``GM``, ``R_E``, ISA constants, wind model).
    ``ValueError`` for a wind model not in :data:`~mavguide.model.perturbation.WIND_MODELS`.
    """
    phys = np.empty(_pert.SIZE)
    phys[_pert.I_KD] = vehicle.drag_factor
    phys[_pert.I_AREA_X:_pert.I_AREA_Z + 1] = (vehicle.area_x, vehicle.area_y, vehicle.area_z)
    phys[_pert.I_GM] = GM
    phys[_pert.I_R_EARTH] = R_EARTH
    phys[_pert.I_RHO0] = RHO0
    phys[_pert.I_LAPSE_T0] = LAPSE / T0
    phys[_pert.I_EXPONENT] = ISA_EXPONENT
    phys[_pert.I_WIND_MODEL] = _pert.wind_model_code(wind_model)
    return phys


def perturbation(r, v, wind_xy, vehicle: Vehicle = FALCON9, wind_model: str = WIND_MODEL) -> np.ndarray:
    """External acceleration ``f = a_d + a_w + a_g`` (m/s^2).

    Parameters
    ----------
    r, v : array_like, shape (..., 3)
        Position and velocity, ENU.
    wind_xy : array_like, shape (..., 2)
        Horizontal gust speeds ``(w_x, w_y)`` at the same instants.
    vehicle : Vehicle
        Mass, drag coefficient and areas.
    wind_model : {"push", "airspeed"}
        How the gust enters (module docstring).

    Returns
    -------
    ndarray, shape (..., 3)
        The leading dimensions of the inputs broadcast against each other.
    """
    return perturbation_packed(r, v, wind_xy, physics_params(vehicle, wind_model))


def perturbation_packed(r, v, wind_xy, phys: np.ndarray) -> np.ndarray:
    """:func:`perturbation` with the constants already packed by :func:`physics_params`."""
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    w = np.asarray(wind_xy, dtype=float)
    if r.ndim == v.ndim == w.ndim == 2 and len(r) == len(v) == len(w) \
            and r.flags.c_contiguous and v.flags.c_contiguous and w.flags.c_contiguous:
        return _pert.perturbation_rows(r, v, w, phys)  # rows already: the closed loop's case, every step
    shape = np.broadcast_shapes(r.shape[:-1], v.shape[:-1], w.shape[:-1])
    rows = [np.ascontiguousarray(np.broadcast_to(x, shape + x.shape[-1:]).reshape(-1, x.shape[-1]))
            for x in (r, v, w)]
    return _pert.perturbation_rows(*rows, phys).reshape(shape + (3,))


def perturbation_jacobians(r, v, wind_xy, vehicle: Vehicle = FALCON9, wind_model: str = WIND_MODEL):
    """Analytic Jacobians ``df/dr`` and ``df/dv`` of :func:`perturbation`.

    Parameters
    ----------
    r, v : array_like, shape (n, 3)
    wind_xy : array_like, shape (n, 2)
    vehicle : Vehicle
    wind_model : {"push", "airspeed"}

    Returns
    -------
    dfdr, dfdv : ndarray, shape (n, 3, 3)
        ``dfdr[k, i, j] = d f_i / d r_j`` at sample ``k``; likewise for ``v``.
        Only the z column of ``dfdr`` is non-zero (density and gravity depend on
        altitude alone). With ``u`` the velocity the drag acts on (``v`` for the
        push, ``v - w`` for the airspeed model; ``docs/derivations.md``),
        ``dfdv = -k rho (|u| A + (A u) u^T / |u|)``. At ``u = 0`` the drag is
        ``O(|u|^2)``, so its derivative there is exactly zero: both terms vanish.
    """
    r = np.atleast_2d(np.asarray(r, dtype=float))
    v = np.atleast_2d(np.asarray(v, dtype=float))
    w = np.atleast_2d(np.asarray(wind_xy, dtype=float))
    code = _pert.wind_model_code(wind_model)
    n = max(r.shape[0], v.shape[0], w.shape[0])
    z = np.broadcast_to(r[:, 2], (n,))
    kd = vehicle.drag_factor
    areas = np.array(vehicle.areas)
    rho = isa_density(z)
    drho = isa_density_slope(z)

    u = np.broadcast_to(v, (n, 3)).copy()
    if code == _pert.WIND_AIRSPEED:
        u[:, :2] -= np.broadcast_to(w, (n, 2))
    speed = np.sqrt(np.sum(u * u, axis=1))

    dfdr = np.zeros((n, 3, 3))
    # d/dz of the aerodynamic terms through rho(z), plus d/dz of gravity.
    aero_per_rho = -kd * speed[:, None] * areas * u
    if code == _pert.WIND_PUSH:
        wb = np.broadcast_to(w, (n, 2))
        aero_per_rho[:, :2] += kd * areas[:2] * np.abs(wb) * wb
    dfdr[:, :, 2] = drho[:, None] * aero_per_rho
    dfdr[:, 2, 2] += 2.0 * GM / (R_EARTH + z) ** 3

    # d/du of -kd rho |u| A u = -kd rho (|u| A + (A u) u^T / |u|); du/dv = I.
    safe_speed = np.where(speed > 0.0, speed, 1.0)
    outer = (areas * u)[:, :, None] * (u / safe_speed[:, None])[:, None, :]
    outer[speed == 0.0] = 0.0
    dfdv = -(kd * rho)[:, None, None] * (speed[:, None, None] * np.diag(areas) + outer)
    return dfdr, dfdv


@dataclass(frozen=True)
class Environment:
    """The perturbation model of one scenario: vehicle, gust profile, wind model.

    ``accel(t, r, v)`` is the paper's ``f(t, r, v)``; time is the scenario's
    time (t = 0 at the start of the landing), the time axis of ``gusts``.
    ``wind_model`` is ``"push"`` or ``"airspeed"`` (module docstring); a name not
    in :data:`~mavguide.model.perturbation.WIND_MODELS` is a ``ValueError``.
    """

    vehicle: Vehicle = FALCON9
    gusts: GustProfile = field(default_factory=GustProfile.calm)
    wind_model: str = WIND_MODEL
    #: :func:`physics_params` of ``vehicle`` and ``wind_model``, packed once for the compiled callers.
    params: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "params", physics_params(self.vehicle, self.wind_model))

    def accel(self, t, r, v, left=None) -> np.ndarray:
        """``f(t, r, v)``; ``left`` picks the gust before a switch at ``t``."""
        return perturbation_packed(r, v, self.gusts.at(t, left), self.params)

    def step_accel(self, t_start: float, r_start, v_start, t_end: float, r_end, v_end) -> np.ndarray:
        """``f`` at the two ends of one step, shape (2, 3), each with the step's gust (:meth:`GustProfile.ends`)."""
        return _pert.perturbation_rows(np.array([r_start, r_end]), np.array([v_start, v_end]),
                                       self.gusts.ends(t_start, t_end), self.params)

    def vehicle_accel(self, r, v, wind_xy) -> np.ndarray:
        """``f`` with the gust given explicitly (integrators that hold it per segment)."""
        return perturbation_packed(r, v, wind_xy, self.params)

    def jacobians(self, t, r, v):
        """``(df/dr, df/dv)``, each of shape ``(n, 3, 3)``."""
        return perturbation_jacobians(r, v, self.gusts.at(t), self.vehicle, self.wind_model)
