"""The Zenoh network of the telemetry: its configuration (:mod:`.config`), the key layout
(:mod:`.keys`), TLS certificates (:mod:`.tls`) and the router's configuration (:mod:`.router`)."""
