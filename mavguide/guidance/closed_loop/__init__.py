"""The closed loop around Algorithm 1 (pure numerics): replanning from measured states.

:mod:`.law` (the guidance law and the reference closed-loop flight :func:`~.law.fly`),
:mod:`.estimator` (the extended Kalman filter), :mod:`.engine` (the known engine: bounds,
delay, lag), :mod:`.bounded` (plans inside the thrust bounds), :mod:`.terminal` (the last metres).
"""

__all__ = ["bounded", "engine", "estimator", "law", "terminal"]
