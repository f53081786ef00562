"""The project's one MAVLink vocabulary.

- :mod:`~mavguide.mavlink.dialect`: the dialect (``common``, MAVLink 2): the generated
  module ``mavlink`` and :func:`connect`;
- :mod:`~mavguide.mavlink.vocabulary`: the shared constants, built from the dialect's names;
- :mod:`~mavguide.mavlink.px4_modes`: PX4's custom_mode codec and mode tables;
- :mod:`~mavguide.mavlink.monitor`: :class:`LinkMonitor`, vehicle state and events from a link;
- :mod:`~mavguide.mavlink.datagram`: one datagram, one parse (and one frame, one decode);
  :mod:`~mavguide.mavlink.udp`: the UDP sockets (endpoints, a bind without SO_REUSEADDR, bounded
  reads); :mod:`~mavguide.mavlink.tap`: a link read without sending (``mavguide bridge``'s);
- :mod:`~mavguide.mavlink.protocol_version`: PROTOCOL_VERSION (300), which pymavlink's ``common``
  lacks; importing this package registers it with the dialect.
"""
from mavguide.mavlink.protocol_version import register

#: The modules (import them: this package imports only protocol_version, to register its message).
__all__ = ["datagram", "dialect", "monitor", "protocol_version", "px4_modes", "signing", "tap", "udp", "vocabulary"]

register()
