"""Guidance in two rooms: :mod:`~mavguide.guidance.planning` (the closed forms, Algorithm 1 and its
compiled kernels) and :mod:`~mavguide.guidance.closed_loop` (the law that replans from measured states,
its estimator, engine model, bounded plans and terminal descent), which stands on the planning.

Nothing is imported here, so loading one room never loads the other.
"""

__all__ = ["closed_loop", "planning"]
