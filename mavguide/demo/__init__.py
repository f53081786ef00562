"""``mavguide demo``: one full SITL landing on loopback (processes, progress, plots)."""

#: The modules (import them: this package imports none of them).
__all__ = ["plots", "progress", "run"]
