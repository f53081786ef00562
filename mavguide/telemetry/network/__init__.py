"""The Zenoh network of the telemetry: its configuration, ``mavguide router``'s included (:mod:`.config`),
and the key layout (:mod:`.keys`); TLS certificates for its transports: :mod:`mavguide.certificates`."""
