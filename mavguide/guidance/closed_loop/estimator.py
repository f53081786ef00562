"""State estimator: an extended Kalman filter over position, velocity and the unknown accelerations.

Pure numerics, no I/O. The state is ``x = (r, v, d, s)`` (ENU, 10 numbers): ``d`` the
acceleration the model does not know (gusts, drag and mass errors), ``s`` the
engine's relative scale error (the thrust delivered is ``(1 + s) a``), both random
walks::

    r' = v,   v' = f(t, r, v) + (1 + s) a + d,   d' = w,   s' = w_s
    E[w w^T] = q I delta(t),   E[w_s^2] = q_s delta(t)

The scale is a state of its own (off by default, see :class:`EstimatorSettings`)
because its effect follows the thrust: when the thrust drops from braking to hover
at the end of a plan, a scale error folded into ``d`` is partly gone.

``a`` is the thrust the engine delivered (:class:`~mavguide.guidance.closed_loop.engine.EngineModel`:
the commands, clipped, delayed and lagged as the engine does), ``q`` the
disturbance's walk squared. The vehicle reports ``z = (r, v) + n``, ``n ~ N(0, R)``,
``R = diag(sigma_r^2 I, sigma_v^2 I)``, of its state ``delay`` earlier than the
frame's stamp: the filter lives on that delayed time base, and
:meth:`StateEstimator.predicted` carries its estimate forward to the time the next
command takes effect.

- **Mean**: the nonlinear model over each piece of at most ``max_step``, Heun's
  rule in ``v`` and the exact double integral of a linear acceleration in ``r``.
- **Covariance**: ``P <- Phi P Phi^T + Q``, ``Phi = exp(A h)`` to third order
  (exact for the kinematic part, which is nilpotent), ``A`` holding the model's
  Jacobians ``df/dr`` and ``df/dv`` and the thrust as the column of ``s``; ``Q`` the
  exact discrete noise of the walk of ``d`` through the kinematic chain, per axis
  ``q [[h^5/20, h^4/8, h^3/6], [h^4/8, h^3/3, h^2/2], [h^3/6, h^2/2, h]]``, and
  ``q_s h`` for ``s`` (its path through the thrust is left to ``Phi``).
- **Update**: Joseph form, one source at a time (:data:`SOURCES`: the horizontal
  position, the altitude, the velocity; ``R`` is diagonal, so this is the joint
  update). A source whose numbers are not all finite is *missing* (a sensor off
  reports NaN): the others are used, and the missing part coasts on the model, its
  covariance growing by ``Q``. A source whose normalised innovation squared exceeds
  its gate (the chi-square tail ``gate_tail`` for its degrees of freedom: 1e-6 gives
  23.9, 27.6 and 30.7 for 1, 2 and 3) is *refused* and coasts too.
- **Re-acceptance**: a refused source is taken again as soon as its innovation is
  back inside the gate. A sensor that is stuck (its innovation grows as the vehicle
  moves on) stays refused; a biased one is taken again once the coasting covariance
  covers the bias, which takes the longer the larger the bias. Only when every
  source present is refused, or sources of both sensors (the GPS's position or
  velocity and the baro's altitude) are, ``max_refused`` frames in a row does the
  filter restart from the measurement: two independent sensors that agree against the
  model say the vehicle changed (its engine off or short of thrust), not a sensor.
- **Thrust shortfall**: such a restart opens the scale state (when it is off): ``s``
  starts at 0 with the prior ``fault_sigma_scale`` and walks at ``fault_scale_walk``.
  Under thrust, ``s a`` then takes the shortfall, which ``d`` (bounded at
  ``max_disturbance``, its prior 0.5 m/s^2 against ``fault_sigma_scale |a|``) cannot:
  a 30 % thrust loss at 15 m/s^2 is 4.5 m/s^2. A shortfall small enough for the filter's
  corrections to keep every source inside its gate (40 % of 8 m/s^2) restarts nothing: it
  holds ``d`` at its bound instead, and ``d`` held there for :data:`HELD_AT_BOUND` opens the
  scale state the same way (its prior added to the covariance). :attr:`StateEstimator.thrust_gain`
  is ``1 + s``, and the guidance divides its commands by it.
  :attr:`StateEstimator.status` says per source what the last measurement was
  (``ok``, ``missing``, ``refused``), and :attr:`StateEstimator.refused_in_row` how
  many frames in a row it has been refused.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from mavguide.defaults import DISTURBANCE_WALK
from mavguide.guidance.closed_loop import filter_steps
from mavguide.model.physics import Environment

__all__ = ["EstimatorSettings", "StateEstimator", "SOURCES", "walk_noise", "chi2_isf"]

N = 10  # r, v, d (3 each) and the scale s
MAX_SCALE_ERROR = 0.5  # an engine off by more than half is broken, not miscalibrated
#: The measured parts of ``(r, v)``, each updated (and gated) on its own.
SOURCES: dict[str, tuple[int, ...]] = {"position": (0, 1), "altitude": (2,), "velocity": (3, 4, 5)}
#: The sensor behind each source: two sensors refused together disagree with the model, not each other.
SENSORS = {"position": "gps", "altitude": "baro", "velocity": "gps"}
#: Each source's parts as the index array the update step takes, made once (the step's compiled
#: specialisation is for a writable int64 array: :func:`filter_steps.warm_up` loads that one).
PARTS = {name: np.array(parts) for name, parts in SOURCES.items()}
OK, MISSING, REFUSED = "ok", "missing", "refused"
HELD_AT_BOUND = 1.0  # s of the disturbance held at its bound: the model is short of thrust, not of wind
UNKNOWN_VARIANCE = 1.0e8  # of a part the first measurement lacks (m^2, (m/s)^2): any later one is taken


@dataclass(frozen=True)
class EstimatorSettings:
    """Noise figures the filter assumes (see the module docstring).

    Parameters
    ----------
    sigma_r, sigma_v : float
        Measurement noise per axis (m, m/s); > 0.
    delay : float
        Age of each measurement against its stamp (s).
    disturbance_walk : float
        ``sqrt(q)``: how fast the unknown acceleration may change (m/s^2 per sqrt(s)).
    initial_sigma_d : float
        Prior standard deviation of the unknown acceleration per axis (m/s^2).
    scale_walk, initial_sigma_scale : float
        ``sqrt(q_s)`` (1/sqrt(s)) and the prior standard deviation of the engine's scale
        error; 0 (the default) keeps ``s`` at 0. Under a steady thrust ``s a`` and ``d``
        cannot be told apart, and a wrong split is paid when the thrust drops at the end
        of the plan: on the realistic preset the scale state doubled the touchdown
        velocity error (``tools/sim_imperfect.py``: 0.03 to 0.06 m/s); ``d``'s faster walk
        follows the scale error well enough.
    max_disturbance : float
        Bound on the estimate's size (m/s^2), as for the observer.
    max_step : float
        Longest piece of one prediction (s).
    gate_tail, max_refused : float, int
        Tail probability of a source's innovation gate (chi-square), and the frames in a
        row every source present must be refused before the filter restarts.
    fault_sigma_scale, fault_scale_walk : float
        The scale state's prior standard deviation and walk once a restart has opened it
        (module docstring: thrust shortfall); 0 keeps it shut.
    """

    sigma_r: float = 0.1
    sigma_v: float = 0.05
    delay: float = 0.0
    disturbance_walk: float = DISTURBANCE_WALK
    initial_sigma_d: float = 0.5
    scale_walk: float = 0.0
    initial_sigma_scale: float = 0.0
    max_disturbance: float = 2.0
    max_step: float = 0.02
    gate_tail: float = 1e-6
    max_refused: int = 5
    fault_sigma_scale: float = 0.3
    fault_scale_walk: float = 0.02

    def __post_init__(self):
        for name in ("sigma_r", "sigma_v", "disturbance_walk", "initial_sigma_d", "max_step"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"estimator: {name} must be a positive finite number (got {value})")
        for name in ("delay", "max_disturbance", "scale_walk", "initial_sigma_scale", "fault_sigma_scale",
                     "fault_scale_walk"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"estimator: {name} must be a finite number >= 0 (got {value})")
        if not 0.0 < self.gate_tail < 1.0:
            raise ValueError(f"estimator: gate_tail must be in (0, 1) (got {self.gate_tail})")
        if self.max_refused < 1:
            raise ValueError("estimator: max_refused must be at least 1")

    @property
    def R(self) -> np.ndarray:
        return np.diag(np.repeat([self.sigma_r**2, self.sigma_v**2], 3))


@functools.lru_cache(maxsize=64)
def walk_noise(h: float, q: float, q_scale: float = 0.0) -> np.ndarray:
    """Discrete process noise (10 x 10) over ``h`` of a white ``d'`` of density ``q`` for
    ``(r, v, d)``, and of a white ``s'`` of density ``q_scale`` for ``s`` alone.

    Read-only and cached: a flight's steps are mostly of one length, and the filter asks at each."""
    axis = q * np.array([[h**5 / 20, h**4 / 8, h**3 / 6],
                         [h**4 / 8, h**3 / 3, h**2 / 2],
                         [h**3 / 6, h**2 / 2, h]])
    Q = np.zeros((N, N))
    Q[:9, :9] = np.kron(axis, np.eye(3))
    Q[9, 9] = q_scale * h
    Q.flags.writeable = False
    return Q


class StateEstimator:
    """The filter; ``x`` is ``(r, v, d, s)``, ``P`` its covariance, ``t`` its (delayed) time."""

    def __init__(self, settings: EstimatorSettings, env: Environment):
        self.settings = settings
        self.env = env
        self.x: np.ndarray | None = None
        self.P = np.zeros((N, N))
        self.t = 0.0
        self.gates = {name: chi2_isf(settings.gate_tail, len(parts)) for name, parts in SOURCES.items()}
        self.status = dict.fromkeys(SOURCES, OK)  # of the last measurement, per source
        self.refused = dict.fromkeys(SOURCES, 0)  # measurements refused for their innovation, per source
        self.missing = dict.fromkeys(SOURCES, 0)  # measurements without the source, per source
        self.refused_in_row = dict.fromkeys(SOURCES, 0)
        self._all_refused_in_row = 0
        self.scale_open = False  # opened by a restart (thrust shortfall); not the settings' own s
        self.restarts = 0  # restarts from the measurement (the model was wrong)
        self._at_bound_since: float | None = None  # filter time the disturbance reached its bound
        self._last_thrust: np.ndarray | None = None  # the thrust of the last prediction's last piece

    @property
    def ready(self) -> bool:
        return self.x is not None

    @property
    def disturbance(self) -> np.ndarray:
        return np.zeros(3) if self.x is None else self.x[6:9].copy()

    @property
    def thrust_gain(self) -> float:
        """``1 + s``: the thrust delivered per unit of thrust commanded, as estimated."""
        return 1.0 if self.x is None else 1.0 + float(self.x[9])

    def start(self, t: float, r, v) -> None:
        """Initialise from a measurement of the state at (delayed) time ``t``; a part it lacks
        (NaN) starts at 0, unknown. The scale starts at 0 with its prior (the fault prior once open)."""
        s = self.settings
        z = np.concatenate([np.asarray(r, dtype=float), np.asarray(v, dtype=float)])
        variance = np.repeat([s.sigma_r**2, s.sigma_v**2], 3)
        unknown = ~np.isfinite(z)
        z[unknown], variance[unknown] = 0.0, UNKNOWN_VARIANCE
        self.x = np.concatenate([z, np.zeros(4)])
        sigma_scale = s.fault_sigma_scale if self.scale_open else s.initial_sigma_scale
        self.P = np.diag([*variance, *np.repeat(s.initial_sigma_d**2, 3), sigma_scale**2])
        self.t = t
        self.refused_in_row = dict.fromkeys(SOURCES, 0)
        self._all_refused_in_row = 0
        self._at_bound_since = None

    def forget(self) -> None:
        """Drop the estimate: the next measurement starts the filter again."""
        self.x = None

    @property
    def lost(self) -> dict[str, str]:
        """The sources not in use, and why: ``missing`` (not measured), or ``refused`` for at
        least ``max_refused`` frames in a row (a sensor stuck or biased, not one outlier)."""
        limit = self.settings.max_refused
        return {name: status for name, status in self.status.items()
                if status == MISSING or (status == REFUSED and self.refused_in_row[name] >= limit)}

    def filled(self, r, v) -> tuple[np.ndarray, np.ndarray]:
        """The measurement with the parts of its lost sources (:attr:`lost`) taken from the estimate."""
        z = np.concatenate([np.asarray(r, dtype=float), np.asarray(v, dtype=float)])
        if self.x is not None:
            for name in self.lost:
                parts = list(SOURCES[name])
                z[parts] = self.x[parts]
        return z[:3], z[3:]

    # ------------------------------------------------------------------ prediction
    def predict(self, t: float, thrust) -> None:
        """Advance the filter to time ``t``; ``thrust(t0, t1)`` is the mean thrust delivered over a piece."""
        assert self.x is not None, "start() the filter first"
        self.x, self.P = self._propagate(self.x, self.P, self.t, t, thrust, with_covariance=True)
        self.t = max(self.t, t)

    def predicted(self, t: float, thrust) -> tuple[np.ndarray, np.ndarray]:
        """``(r, v)`` predicted to time ``t`` without changing the filter."""
        assert self.x is not None, "start() the filter first"
        x, _ = self._propagate(self.x, self.P, self.t, t, thrust, with_covariance=False)
        return x[:3], x[3:6]

    def _propagate(self, x, P, t0, t1, thrust, with_covariance: bool):
        x = x.copy()
        if t1 <= t0:
            return x, P
        n = max(1, math.ceil((t1 - t0) / self.settings.max_step - 1e-9))
        h = (t1 - t0) / n
        walk = self.settings.fault_scale_walk if self.scale_open else self.settings.scale_walk
        Q = walk_noise(h, self.settings.disturbance_walk**2, walk**2)
        gusts = self.env.gusts
        for i in range(n):
            start = t0 + i * h
            a = np.asarray(thrust(start, start + h), dtype=float)
            w0, w1 = gusts.w[gusts.row(start)], gusts.w[gusts.row(start + h)]  # the gust at the piece's two ends
            if with_covariance:
                self._last_thrust = a
                P = filter_steps.covariance_step(x, P, h, a, w0, Q, self.env.params)
            x = filter_steps.mean_step(x, h, a, w0, w1, self.env.params)
        return x, P

    # ------------------------------------------------------------------ update
    def update(self, r, v) -> bool:
        """Take a measurement of the state at the filter's time, source by source (NaN parts
        missing); False if no source was taken."""
        assert self.x is not None, "start() the filter first"
        z = np.concatenate([np.asarray(r, dtype=float), np.asarray(v, dtype=float)])
        for name, parts in PARTS.items():
            self.status[name] = self._update_source(name, parts, z)
        present = [name for name, status in self.status.items() if status != MISSING]
        taken = any(self.status[name] == OK for name in present)
        sensors = {SENSORS[name] for name in present if self.status[name] == REFUSED}
        model_wrong = bool(present) and (not taken or len(sensors) > 1)
        self._all_refused_in_row = self._all_refused_in_row + 1 if model_wrong else 0
        if self._all_refused_in_row >= self.settings.max_refused and np.all(np.isfinite(z)):
            self.restarts += 1
            self._open_scale()
            self.start(self.t, z[:3], z[3:])
        self._bound()
        return taken

    def _update_source(self, name: str, parts: np.ndarray, z: np.ndarray) -> str:
        assert self.x is not None
        zs = z[parts]
        if not all(map(math.isfinite, zs.tolist())):
            self.missing[name] += 1
            return MISSING
        noise = self.settings.sigma_r**2 if parts[0] < 3 else self.settings.sigma_v**2
        nis, x, P = filter_steps.update_step(self.x, self.P, parts, zs, noise)
        if not math.isfinite(nis) or nis > self.gates[name]:
            self.refused[name] += 1
            self.refused_in_row[name] += 1
            return REFUSED
        self.refused_in_row[name] = 0
        self.x, self.P = x, P
        return OK

    def _open_scale(self) -> bool:
        """Open the scale state (thrust shortfall) unless the settings keep it shut or run it themselves."""
        s = self.settings
        self.scale_open = self.scale_open or (s.fault_sigma_scale > 0.0 and s.initial_sigma_scale == 0.0
                                              and s.scale_walk == 0.0)
        return self.scale_open

    def _scale_from_disturbance(self) -> None:
        """Open the scale state from the disturbance held at its bound: its part along the thrust
        last delivered becomes ``s`` (the predicted acceleration unchanged), the prior is added."""
        assert self.x is not None
        a = self._last_thrust
        if not self._open_scale() or a is None or float(a @ a) == 0.0:
            return
        scale = float(self.x[6:9] @ a) / float(a @ a)
        self.x[9] += scale
        self.x[6:9] -= scale * a
        self.P[9, 9] += self.settings.fault_sigma_scale**2

    def _bound(self) -> None:
        assert self.x is not None
        s = self.settings
        size = float(np.linalg.norm(self.x[6:9]))
        if not size > s.max_disturbance:
            self._at_bound_since = None
        else:
            self.x[6:9] *= s.max_disturbance / size  # beyond this the model is wrong, not the wind
            self._at_bound_since = self.t if self._at_bound_since is None else self._at_bound_since
            if self.t - self._at_bound_since >= HELD_AT_BOUND and s.max_disturbance > 0.0 and not self.scale_open:
                self._scale_from_disturbance()
        self.x[9] = min(max(self.x[9], -MAX_SCALE_ERROR), MAX_SCALE_ERROR)


def chi2_survival(x: float, df: int) -> float:
    """P(X > x) for a chi-square variable of ``df`` (1, 2 or 3) degrees of freedom, in closed form."""
    if df == 1:
        return math.erfc(math.sqrt(x / 2.0))
    if df == 2:
        return math.exp(-x / 2.0)
    if df == 3:
        return math.erfc(math.sqrt(x / 2.0)) + math.sqrt(2.0 * x / math.pi) * math.exp(-x / 2.0)
    raise ValueError(f"chi-square survival: df must be 1, 2 or 3 (got {df})")


def chi2_isf(tail: float, df: int) -> float:
    """The gate ``x`` with ``P(X > x) = tail`` (bisection on :func:`chi2_survival`, which falls with
    ``x``; no scipy on the node's flight path)."""
    lo, hi = 0.0, 1.0
    while chi2_survival(hi, df) > tail:
        lo, hi = hi, 2.0 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if chi2_survival(mid, df) > tail else (lo, mid)
        if hi - lo <= 1e-12 * hi:
            break
    return 0.5 * (lo + hi)
