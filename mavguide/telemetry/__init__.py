"""Zenoh telemetry, in four rooms (``docs/telemetry.md``: key layout, schemas, deployment):

- :mod:`~mavguide.telemetry.network`: the Zenoh network: configuration (embedded loopback default,
  ``--zenoh-config`` / ``--zenoh-mode`` / ``--zenoh-connect`` / ``--zenoh-listen``, ``mavguide
  router``'s), the key layout (TLS certificates for its transports: :mod:`mavguide.certificates`);
- :mod:`~mavguide.telemetry.publish`: :class:`TelemetryPublisher` (the guidance node's) and the engine
  of ``mavguide bridge``;
- :mod:`~mavguide.telemetry.record`: ``mavguide log``: the recording and its exports (JSONL, CSV,
  tlog, MCAP);
- :mod:`~mavguide.telemetry.live`: the Foxglove view (decoding, channels) for the MCAP and for
  ``mavguide foxglove``, the live WebSocket server behind its Origin gate.
"""

#: The modules (import them: this package imports none of them).
__all__ = ["live", "network", "publish", "record"]
