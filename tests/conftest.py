"""Shared fixtures and markers of the test suite (the port and environment helpers are
:mod:`plant_sim.harness`'s, which the tools use too).

Markers (declared in pyproject.toml): ``slow`` for tests that fly whole landings or
install the package, ``integration`` for tests that start real processes. Every
socket is a real one on loopback, on a port the kernel just handed out.
"""
from __future__ import annotations

import socket
import sys
from pathlib import Path

import pytest

from plant_sim.harness import child_env, free_port

ROOT = Path(__file__).resolve().parents[1]


MAVGUIDE = [sys.executable, "-m", "mavguide"]


@pytest.fixture
def udp_port() -> int:
    return free_port(socket.SOCK_DGRAM)


@pytest.fixture
def tcp_port() -> int:
    return free_port(socket.SOCK_STREAM)


@pytest.fixture
def env() -> dict[str, str]:
    return child_env()
