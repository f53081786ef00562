"""The guidance node: closed-loop Algorithm 1 over MAVLink (offboard)."""
from mavguide.node.node import GuidanceNode, NodeConfig, NodeError

__all__ = ["GuidanceNode", "NodeConfig", "NodeError"]
