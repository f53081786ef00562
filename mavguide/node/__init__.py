"""The guidance node: closed-loop Algorithm 1 over MAVLink (offboard).

:mod:`~mavguide.node.link` (the pinned UDP link), :mod:`~mavguide.node.view` (what is
known of the vehicle), :mod:`~mavguide.node.handshake` (finding it, entering offboard),
:mod:`~mavguide.node.flight` (the flight loop), :mod:`~mavguide.node.verdict` (the
landing's verdict), :mod:`~mavguide.node.node` (the process that ties them).
"""
from mavguide.node.config import EXIT_CODES, LandingBounds, NodeConfig, NodeError
from mavguide.node.node import GuidanceNode
from mavguide.node.run import run_node

__all__ = ["EXIT_CODES", "GuidanceNode", "LandingBounds", "NodeConfig", "NodeError", "run_node"]
