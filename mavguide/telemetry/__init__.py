"""Zenoh telemetry: the publisher the guidance node uses, the loggers, the bridge, the router.

See ``docs/telemetry.md`` for the key layout, the schemas and deployment.

- :mod:`~mavguide.telemetry.config`: zenoh.Config (embedded loopback default,
  ``--zenoh-config`` / ``--zenoh-mode`` / ``--zenoh-connect`` / ``--zenoh-listen``);
- :mod:`~mavguide.telemetry.publisher`: :class:`TelemetryPublisher`;
- :mod:`~mavguide.telemetry.logger`: the engine of ``mavguide log`` (its files:
  :mod:`~mavguide.telemetry.writer`; its MCAP: :mod:`~mavguide.telemetry.mcap_log`, written
  by :mod:`~mavguide.telemetry.mcap_follow`, channels from :mod:`~mavguide.telemetry.view`);
- :mod:`~mavguide.telemetry.live`: the engine of ``mavguide foxglove`` (the same channels, live),
  behind the Origin check of :mod:`~mavguide.telemetry.origin`;
- :mod:`~mavguide.telemetry.bridge`: the engine of ``mavguide bridge``;
- :mod:`~mavguide.telemetry.router`: the configuration of ``mavguide router``.
"""

#: The modules (import them: this package imports none of them).
__all__ = [
    "bridge", "config", "csvrow", "decode", "derive", "files", "keys", "live", "logger", "mcap_follow",
    "mcap_log", "origin", "publisher", "raw", "rebuild", "recovery", "router", "tls", "view", "writer"
]
