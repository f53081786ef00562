"""Zenoh telemetry: the publisher the guidance node uses, the loggers, the bridge, the router.

See ``docs/telemetry.md`` for the key layout, the schemas and deployment.

- :mod:`~mavguide.telemetry.config`: zenoh.Config (embedded loopback default,
  ``--zenoh-config`` / ``--mode`` / ``--connect`` / ``--listen``);
- :mod:`~mavguide.telemetry.publisher`: :class:`TelemetryPublisher`;
- :mod:`~mavguide.telemetry.logger`: ``mavguide log``;
- :mod:`~mavguide.telemetry.bridge`: ``mavguide bridge``;
- :mod:`~mavguide.telemetry.router`: ``mavguide router``.
"""
