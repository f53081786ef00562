"""Taking the vehicle back after it left offboard in flight (no I/O of its own).

Only with ``--take-back`` (``NodeConfig.take_back``): without it, leaving offboard ends the flight
(a pilot's or ground station's mode change is theirs to make). A vehicle whose offboard link went
quiet for ``COM_OF_LOSS_T`` leaves offboard on its own
(PX4's setpoint-loss failsafe: Hold, the velocity held). When its frames come again and it is
still armed in the air, :class:`Resume` takes it back: an ``offboard_lost`` event, setpoints
streamed for :data:`STREAM` s of vehicle time (the offboard entry check wants a live stream),
the switch to offboard confirmed (:func:`~mavguide.node.handshake.reenter_offboard`), and the
guidance restarted (:meth:`~mavguide.guidance.closed_loop.law.ClosedLoopGuidance.restart`: the
vehicle flew on its own law meanwhile, so the filter starts again from the measured state and
the landing is replanned from it); then an ``offboard_resumed`` event. A vehicle that disarmed,
is not heard, refuses the switch, or has left offboard :data:`MAX_RESUMES` times already is
not taken back: the flight ends with exit 5.
"""
from __future__ import annotations

from dataclasses import dataclass

from mavguide.node import handshake
from mavguide.node.exits import NodeError
from mavguide.node.node import GuidanceNode

__all__ = ["Resume", "MAX_RESUMES", "STREAM"]

MAX_RESUMES = 3  # times a flight is taken back into offboard
STREAM = 0.6  # s of vehicle time of setpoints before the switch (PX4: > 2 Hz over 0.5 s)


@dataclass
class Resume:
    """``count``: the times the vehicle was taken back into offboard."""

    count: int = 0

    def take_back(self, node: GuidanceNode, problem: str) -> bool:
        """Whether the vehicle is back in offboard, flown from its measured state."""
        view = node.view
        if not view.armed or self.count >= MAX_RESUMES or node.silent_for() > node.cfg.blind_timeout:
            return False
        if node.scenario_time(latch=False) is None:
            return False
        node.event("offboard_lost", reason=problem)
        node.log(f"{problem}: taking it back into offboard")
        try:
            handshake.reenter_offboard(node, STREAM)
        except NodeError as exc:
            node.log(f"not taken back: {exc}")
            return False
        self.count += 1
        node.guidance.restart()
        node.event("offboard_resumed", resumes=self.count)
        node.log("back in offboard: the landing replanned from the measured state")
        return True
