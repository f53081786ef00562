"""The one place for the numba settings of every compiled function in the project.

``jit`` is ``numba.njit`` with:

- ``cache=True``: compiled machine code is kept next to the sources, so a new
  process loads it instead of compiling (numba only tracks the decorated
  function's own file: after editing a compiled function that others call,
  delete the ``__pycache__/*.nbi`` / ``*.nbc`` files of the callers);
- :data:`FASTMATH`: reassociation and contraction let the loops vectorise;
  without ``nnan`` / ``ninf``, so the checks for non-finite values still work;
- ``error_model="numpy"``: a division by zero or a bad state (e.g. above the ISA
  model's range, where the density is NaN) gives inf / NaN instead of raising
  inside the kernel; callers check for non-finite results.
"""
from __future__ import annotations

import numba

__all__ = ["FASTMATH", "OPTIONS", "jit"]

FASTMATH = frozenset({"reassoc", "contract", "arcp", "nsz", "afn"})

OPTIONS = {"cache": True, "fastmath": set(FASTMATH), "error_model": "numpy"}


def jit(func=None, **overrides):
    """``numba.njit`` with :data:`OPTIONS` (``overrides`` win); usable with or without arguments."""
    options = {**OPTIONS, **overrides}
    if func is None:
        return numba.njit(**options)
    return numba.njit(**options)(func)
