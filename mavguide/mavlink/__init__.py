"""The project's one MAVLink vocabulary.

- :mod:`~mavguide.mavlink.dialect`: the dialect (``common``, MAVLink 2): the generated
  module ``mavlink`` and :func:`connect`;
- :mod:`~mavguide.mavlink.vocabulary`: the shared constants, built from the dialect's names;
- :mod:`~mavguide.mavlink.px4_modes`: PX4's custom_mode codec and mode tables;
- :mod:`~mavguide.mavlink.monitor`: :class:`LinkMonitor`, vehicle state and events from a link;
- :mod:`~mavguide.mavlink.datagram`: one datagram, one parse; :mod:`~mavguide.mavlink.udp`: the
  UDP sockets (endpoints, a bind without SO_REUSEADDR, bounded reads);
- :mod:`~mavguide.mavlink.protocol_version`: PROTOCOL_VERSION (300), which pymavlink's ``common``
  lacks; importing this package registers it with the dialect.
"""
from mavguide.mavlink import px4_modes, vocabulary
from mavguide.mavlink.datagram import DatagramParser
from mavguide.mavlink.dialect import NAME as DIALECT_NAME
from mavguide.mavlink.dialect import connect, mavlink
from mavguide.mavlink.monitor import LANDED_STATES, LinkMonitor
from mavguide.mavlink.protocol_version import ProtocolVersionMessage, register
from mavguide.mavlink.px4_modes import AutoSubMode, MainMode, mode_name
from mavguide.mavlink.vocabulary import FORCE_SET, FRAME_LOCAL_NED, TYPE_MASK_ACCEL, is_autopilot_heartbeat

__all__ = [
    "DIALECT_NAME", "mavlink", "connect",
    "px4_modes", "MainMode", "AutoSubMode", "mode_name",
    "vocabulary", "TYPE_MASK_ACCEL", "FORCE_SET", "FRAME_LOCAL_NED", "is_autopilot_heartbeat",
    "LinkMonitor", "LANDED_STATES", "DatagramParser", "ProtocolVersionMessage",
]

register()
