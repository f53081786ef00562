"""mavguide: a SITL rocket-landing stack (guidance, simulated PX4-like vehicle, Zenoh telemetry).

Packages by layer, each importing only the layers below it:
``defaults`` -> ``model`` -> ``truth`` -> ``guidance``, ``mavlink`` -> ``reference``,
``telemetry`` -> ``node`` (and ``plant_sim`` beside it) -> ``experiment``, ``demo`` -> ``cli``.
"""
__all__: list[str] = []
