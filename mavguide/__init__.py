"""mavguide: a SITL rocket-landing stack (guidance, simulated PX4-like vehicle, Zenoh telemetry).

Packages by layer, each importing only the layers below it:
``defaults`` -> ``model`` -> ``truth`` -> ``guidance``, ``mavlink`` -> ``reference``,
``telemetry`` -> ``node`` (and ``plant_sim`` beside it) -> ``experiment``, ``demo`` -> ``cli``.

A package's ``__init__`` imports none of its modules: a process (and every ``--help``) loads only
the modules it uses, and numba, scipy, Zenoh and Dask only where they are needed.
"""
__all__: list[str] = []
