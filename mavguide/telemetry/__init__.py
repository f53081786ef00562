"""Zenoh telemetry: the publisher the guidance node uses, the loggers, the bridge, the router.

See ``docs/telemetry.md`` for the key layout, the schemas and deployment.

- :mod:`~mavguide.telemetry.config`: zenoh.Config (embedded loopback default,
  ``--zenoh-config`` / ``--zenoh-mode`` / ``--zenoh-connect`` / ``--zenoh-listen``);
- :mod:`~mavguide.telemetry.publisher`: :class:`TelemetryPublisher`;
- :mod:`~mavguide.telemetry.logger`: the engine of ``mavguide log`` (its recording:
  :mod:`~mavguide.telemetry.raw`; its exports: :mod:`~mavguide.telemetry.export`, files from
  :mod:`~mavguide.telemetry.writer` and :mod:`~mavguide.telemetry.mcap_log`, channels from
  :mod:`~mavguide.telemetry.view`);
- :mod:`~mavguide.telemetry.live`: the engine of ``mavguide foxglove`` (the same channels, live),
  behind the Origin check of :mod:`~mavguide.telemetry.origin`;
- :mod:`~mavguide.telemetry.bridge`: the engine of ``mavguide bridge``;
- :mod:`~mavguide.telemetry.router`: the configuration of ``mavguide router``.
"""
from mavguide.telemetry.config import ConfigError, ZenohSettings, build_config, default_config
from mavguide.telemetry.logger import LoggerOptions, run_logger
from mavguide.telemetry.publisher import TelemetryPublisher

__all__ = ["ConfigError", "ZenohSettings", "build_config", "default_config", "LoggerOptions", "run_logger",
           "TelemetryPublisher"]
