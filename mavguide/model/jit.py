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

and loaded when first needed: ``jit`` returns a :class:`Kernel`, which imports numba
and makes the dispatcher on its first call (or when a kernel that calls it is
compiled), so importing a module of kernels costs no numba import (about 0.6 s) and
a process sends its first datagram, or prints its ``--help``, before any of it.
:func:`perf_counter` is the wall clock inside a kernel.
"""
from __future__ import annotations

import time
from typing import Any

__all__ = ["FASTMATH", "OPTIONS", "Kernel", "jit", "perf_counter"]

FASTMATH = frozenset({"reassoc", "contract", "arcp", "nsz", "afn"})

OPTIONS = {"cache": True, "fastmath": set(FASTMATH), "error_model": "numpy"}


class Kernel:
    """A compiled function whose numba dispatcher is made on first use.

    numba types a kernel met inside another kernel (a global or an argument) as its
    dispatcher, so kernels call kernels as with ``numba.njit``.
    """

    def __init__(self, func, options: dict[str, Any]):
        self.py_func = func
        self.options = options
        self.__name__, self.__qualname__, self.__doc__ = func.__name__, func.__qualname__, func.__doc__
        self.__module__ = func.__module__
        self._dispatcher = None

    @property
    def dispatcher(self):
        """The ``numba.njit`` dispatcher (numba imported, and this class taught to it, on the first call)."""
        if self._dispatcher is None:
            self._dispatcher = _numba().njit(**self.options)(self.py_func)
        return self._dispatcher

    @property
    def loaded(self) -> bool:
        return self._dispatcher is not None

    def compiled(self) -> int:
        """Specialisations this process compiled rather than loaded from numba's cache."""
        return sum(self._dispatcher.stats.cache_misses.values()) if self._dispatcher is not None else 0

    def __call__(self, *args):
        return self.dispatcher(*args)

    def __repr__(self) -> str:
        return f"<Kernel {self.__module__}.{self.__qualname__}>"


def jit(func=None, **overrides):
    """``numba.njit`` with :data:`OPTIONS` (``overrides`` win), made on first use; with or without arguments."""
    options = {**OPTIONS, **overrides}
    if func is None:
        return lambda f: Kernel(f, options)
    return Kernel(func, options)


def _numba():
    """numba, with :class:`Kernel` registered to its type inference (once per process)."""
    import numba
    from numba.core.typing.typeof import typeof_impl

    if Kernel not in typeof_impl.registry:
        typeof_impl.register(Kernel)(lambda value, context: typeof_impl(value.dispatcher, context))
        globals()["numba"] = numba  # the name perf_counter's body uses (numba.objmode)
    return numba


def _perf_counter() -> float:
    with numba.objmode(now="float64"):  # type: ignore[name-defined]  # noqa: F821 (bound by _numba)
        now = time.perf_counter()
    return now


perf_counter = jit(_perf_counter)
