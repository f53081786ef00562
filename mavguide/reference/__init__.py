"""The reference solver: the full nonlinear free-final-time TPBVP by collocation (solve_bvp)."""
from mavguide.reference.bvp import ReferenceSolution, solve_reference, solve_reference_split

__all__ = ["ReferenceSolution", "solve_reference", "solve_reference_split"]
