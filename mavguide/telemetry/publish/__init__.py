"""Publishing telemetry: :class:`~.publisher.TelemetryPublisher` (the guidance node's) and the
MAVLink bridge of ``mavguide bridge`` (:mod:`.bridge`)."""
