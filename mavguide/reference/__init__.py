"""The reference solver: the full nonlinear free-final-time TPBVP by collocation (solve_bvp)."""

#: The modules (import them: this package imports none of them).
__all__ = ["bvp"]
