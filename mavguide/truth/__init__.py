"""The true dynamics: one integrator (``METHODS`` rk4, dop853), one touchdown locator, one
landing-error function; the plan evaluator of Eq. 33 and the plant's step use them."""

#: The modules (import them: this package imports none of them).
__all__ = ["dynamics", "errors", "evaluate", "ground", "integrate", "laws"]
