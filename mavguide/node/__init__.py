"""The guidance node: closed-loop Algorithm 1 over MAVLink (offboard).

:mod:`~mavguide.node.link` (the pinned UDP link), :mod:`~mavguide.node.view` (what is
known of the vehicle), :mod:`~mavguide.node.handshake` (finding it, entering offboard),
:mod:`~mavguide.node.flight` (the flight loop), :mod:`~mavguide.node.verdict` (the
landing's verdict), :mod:`~mavguide.node.node` (the process that ties them).
"""

#: The modules (import them: this package imports none of them).
__all__ = [
    "config", "exits", "flight", "handshake", "link", "node", "px4_rules", "run", "standard", "timesync", "verdict",
    "view",
]
