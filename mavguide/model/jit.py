"""The one place for the numba settings of every compiled function in the project.

``jit`` is ``numba.njit`` with:

- ``cache=True``: compiled machine code is kept, so a new process loads it instead
  of compiling, in a folder named by a hash of every kernel's source file
  (:func:`cache_dir`): numba itself only checks the decorated function's own file,
  so a caller would keep a callee compiled from sources since edited. An edit of any
  kernel file starts a new folder (every kernel compiled again) and removes the
  others. ``NUMBA_CACHE_DIR``, when set, is used as it is;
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

import hashlib
import os
import shutil
import time
from pathlib import Path
from typing import Any

__all__ = ["FASTMATH", "OPTIONS", "Kernel", "jit", "perf_counter", "cache_dir", "kernel_sources"]

PACKAGE = Path(__file__).resolve().parents[1]  # mavguide/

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


def kernel_sources(package: Path = PACKAGE) -> list[Path]:
    """The package's files that define kernels (they import this module), this one among them."""
    own = Path(__file__).resolve()
    found = [path for path in package.rglob("*.py") if path == own or b"mavguide.model.jit import" in path.read_bytes()]
    return sorted(found)


def cache_dir(package: Path = PACKAGE) -> Path:
    """numba's cache folder for these kernel sources: ``__pycache__/kernels-<hash>`` in the package
    (in the user's cache folder when the package is read-only); older ``kernels-*`` folders removed."""
    digest = hashlib.sha256()
    for path in kernel_sources(package):
        digest.update(path.relative_to(package).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    if os.access(package, os.W_OK):
        parent = package / "__pycache__"
    else:
        parent = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "mavguide"
    folder = parent / f"kernels-{digest.hexdigest()[:16]}"
    if not folder.is_dir():
        for old in parent.glob("kernels-*"):
            shutil.rmtree(old, ignore_errors=True)
        folder.mkdir(parents=True, exist_ok=True)
    return folder


def _numba():
    """numba, with :class:`Kernel` registered to its type inference (once per process), caching in
    :func:`cache_dir` unless ``NUMBA_CACHE_DIR`` says where."""
    import numba
    from numba.core.typing.typeof import typeof_impl

    if not os.environ.get("NUMBA_CACHE_DIR") and not numba.config.CACHE_DIR:
        numba.config.CACHE_DIR = str(cache_dir())  # read when a kernel's cache is first looked up
    if Kernel not in typeof_impl.registry:
        typeof_impl.register(Kernel)(lambda value, context: typeof_impl(value.dispatcher, context))
        globals()["numba"] = numba  # the name perf_counter's body uses (numba.objmode)
    return numba


def _perf_counter() -> float:
    with numba.objmode(now="float64"):  # type: ignore[name-defined]  # noqa: F821 (bound by _numba)
        now = time.perf_counter()
    return now


perf_counter = jit(_perf_counter)
