"""The configuration of ``mavguide router``, a router-mode Zenoh session.

For telemetry across processes on several machines where zenohd is not
installed: run it on one host, and start the other processes with
``--zenoh-mode client --zenoh-connect tcp/<that host>:7447``.  ``--zenoh-connect
tcp/127.0.0.1:7449`` also joins the local loopback peers of the embedded
default (their rendezvous port) to the router's network.
"""
from __future__ import annotations

from mavguide.defaults import ZENOH_ROUTER_PORT
from mavguide.telemetry.network.config import ZenohSettings, build_config, config_from_dict

DEFAULT_LISTEN = f"tcp/0.0.0.0:{ZENOH_ROUTER_PORT}"


def router_config(settings: ZenohSettings):
    """The router's zenoh.Config: the file's, or router mode without multicast."""
    if settings.config_file:
        return build_config(settings)
    return config_from_dict({
        "mode": "router",
        "scouting": {"multicast": {"enabled": False}},
        "listen": {"endpoints": settings.listen or [DEFAULT_LISTEN], "exit_on_failure": True},
        "connect": {"endpoints": settings.connect, "exit_on_failure": False},
    })
