"""Shared fixtures and markers of the test suite (the port and environment helpers are
:mod:`mavguide.launcher`'s, which the product and the tools use too).

Markers (declared in pyproject.toml): ``slow`` for tests that fly whole landings or
install the package, ``integration`` for tests that start real processes,
``needs_extensions(why)`` for node tests that cannot pass on standard MAVLink alone (see
:func:`plant_variant`). Every socket is a real one on loopback, on a port the kernel just
handed out.
"""
from __future__ import annotations

import os
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from mavguide.launcher import child_env, free_port

ROOT = Path(__file__).resolve().parents[1]


MAVGUIDE = [sys.executable, "-m", "mavguide"]


def mavlink2_sender(port: int, system: int, key: bytes | None = None):
    """A pymavlink connection sending MAVLink 2 to a plant's local ``port`` from its own socket
    (replies come back to it); signed with ``key`` if given. mavutil picks the wire version
    from the environment, so it is set around the call and restored."""
    from pymavlink import mavutil

    previous = os.environ.get("MAVLINK20")
    os.environ["MAVLINK20"] = "1"
    try:
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=system, source_component=190,
                                          dialect="common")
    finally:
        if previous is None:
            del os.environ["MAVLINK20"]
        else:
            os.environ["MAVLINK20"] = previous
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=lambda *_: True)
    return conn


@pytest.fixture
def procs(tmp_path):
    """The processes of one telemetry test (:class:`support.telemetry.Procs`), killed at its end."""
    from support.telemetry import Procs

    p = Procs(tmp_path)
    try:
        yield p
    finally:
        p.kill_all()


@pytest.fixture
def udp_port() -> int:
    return free_port(socket.SOCK_DGRAM)


@pytest.fixture
def tcp_port() -> int:
    return free_port(socket.SOCK_STREAM)


@pytest.fixture
def env() -> dict[str, str]:
    return child_env()


#: The plants a node-flying test can run against (extra ``plant-sim`` arguments): ``extended``,
#: with plant_sim's private messages (scen_t, sp_ms, the td_* report), and ``standard``
#: (``--standard-only``), where the node has only what PX4 would send it.
PLANT_VARIANTS = {"extended": (), "standard": ("--standard-only",)}


@pytest.fixture(params=sorted(PLANT_VARIANTS))
def plant_variant(request) -> tuple[str, ...]:
    """The extra plant arguments of one variant; a test marked ``needs_extensions(why)`` skips
    ``standard``."""
    marker = request.node.get_closest_marker("needs_extensions")
    if request.param == "standard" and marker is not None:
        pytest.skip(f"standard MAVLink only: {marker.args[0]}")
    return PLANT_VARIANTS[request.param]


def mounted_tmpfs(point: Path, options: str) -> Iterator[Path]:
    """A tmpfs mounted at ``point`` (made here) with ``options`` for the test's life, unmounted
    after; the test skips where mounting is not permitted."""
    point.mkdir()
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(point)], capture_output=True,
                          text=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
    try:
        yield point
    finally:
        subprocess.run(["umount", str(point)], check=True)
