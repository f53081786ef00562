"""The Earth-landing models of the paper, pure numerics: physics, gusts, frames, thrust bounds.

Layer 1: imports nothing of the project but :mod:`mavguide.defaults`. The perturbation
itself is :func:`mavguide.model.physics.perturbation` (numpy) over the compiled
:mod:`mavguide.model.perturbation`.
"""

#: The modules (import them: this package imports none of them).
__all__ = ["frames", "gusts", "jit", "perturbation", "physics", "thrust", "vehicle"]
