"""The landing error (the paper's Eq. 33): distance of an end state from the target."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Evaluation", "errors_at_end"]


@dataclass(frozen=True)
class Evaluation:
    """End state of the true dynamics and its errors (Eq. 33).

    Attributes
    ----------
    r_T, v_T : ndarray, shape (3,)
    eps_r, eps_v : float
        ``|r(T) - r_f|`` and ``|v(T) - v_f|``.
    eps_r_xyz, eps_v_xyz : ndarray, shape (3,)
        Absolute per-component errors.
    """

    r_T: np.ndarray
    v_T: np.ndarray
    eps_r: float
    eps_v: float
    eps_r_xyz: np.ndarray
    eps_v_xyz: np.ndarray


def errors_at_end(y_T, rf, vf) -> Evaluation:
    """Errors of an end state ``y_T = (r, v)`` (6,) against the target ``(rf, vf)``."""
    y_T = np.asarray(y_T, dtype=float)
    dr = y_T[:3] - np.asarray(rf, dtype=float)
    dv = y_T[3:] - np.asarray(vf, dtype=float)
    return Evaluation(
        r_T=y_T[:3].copy(), v_T=y_T[3:].copy(),
        eps_r=float(np.linalg.norm(dr)), eps_v=float(np.linalg.norm(dv)),
        eps_r_xyz=np.abs(dr), eps_v_xyz=np.abs(dv),
    )
