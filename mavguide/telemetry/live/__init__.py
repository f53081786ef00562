"""The Foxglove view: samples (decoded by :func:`~mavguide.telemetry.network.keys.decode_sample`) turned
into channels (:mod:`.view`), for the MCAP export and the live WebSocket server of ``mavguide foxglove``
(:mod:`.server`, behind the Origin gate of :mod:`.origin`); ``foxglove_layout.json``, a layout for a
landing."""
