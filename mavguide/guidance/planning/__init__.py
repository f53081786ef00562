"""Planning: the closed forms of the linear problem, Algorithm 1 and its compiled kernels (pure numerics).

Public modules: :mod:`.algorithm1` (one landing), :mod:`.batch` (many at once), :mod:`.linear`
(the closed forms). The ``_``-prefixed modules are the numba kernels behind them.
"""

__all__ = ["algorithm1", "batch", "linear"]
