"""Guidance: the closed forms, Algorithm 1, the closed-loop law and the terminal descent."""

#: The modules (import them: this package imports none of them).
__all__ = ["algorithm1", "batch", "bounded", "closed_loop", "engine", "estimator", "linear", "terminal"]
