"""The project's one MAVLink dialect: ``common`` over MAVLink 2.

Why ``common``: it is what PX4 speaks (PX4's own ``development`` additions are not
used here), and it defines everything the project sends or parses: HEARTBEAT,
SET_POSITION_TARGET_LOCAL_NED, COMMAND_LONG/INT and COMMAND_ACK, the parameter,
mission, MAVFTP and TIMESYNC messages. ``ardupilotmega`` (a superset) would add
nothing the project reads, and pymavlink keeps a single current dialect per
process (``mavutil.set_dialect`` rebinds ``mavutil.mavlink``), so two dialects in
one process would switch each other's message classes. A frame of another
dialect (e.g. an ArduPilot-only message on a bridged link) still parses, as
``UNKNOWN_<id>``, and is forwarded and logged raw.

``mavlink`` is the generated module (message classes, enums, ``MAVLink`` parser);
:func:`connect` opens a pymavlink connection with this dialect and MAVLink 2.
"""
from __future__ import annotations

import os

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["NAME", "connect", "mavlink"]

NAME = "common"


def connect(url: str, source_system: int = 255, source_component: int = 0, *,
            autoreconnect: bool = True, **options):
    """Open ``url`` (any pymavlink connection string) speaking MAVLink 2, ``common``.

    ``options`` go to ``mavutil.mavlink_connection`` unchanged. Errors are
    pymavlink's (it raises plain exceptions for bad devices and addresses).
    """
    # pymavlink chooses the v1 or v2 module from the environment when the
    # dialect is set, i.e. inside mavlink_connection.
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    return mavutil.mavlink_connection(url, source_system=source_system, source_component=source_component,
                                      dialect=NAME, autoreconnect=autoreconnect, **options)
