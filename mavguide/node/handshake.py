"""Finding the vehicle and entering offboard, through a link that loses and reorders.

Every step is confirmed by what the vehicle acknowledges *or* reports: a COMMAND_ACK
may be lost, so a fresh HEARTBEAT that shows the requested state confirms the step
as well; a command without either is retried with a growing wait. A lost or
duplicated datagram therefore costs a retry, never the flight.
"""
from __future__ import annotations

import time

from mavguide.mavlink import px4_modes
from mavguide.mavlink.vocabulary import (
    MAV_AUTOPILOT_INVALID,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_TYPE_GCS,
    PX4_MAIN_MODE_OFFBOARD,
)
from mavguide.node.config import EXIT_REFUSED, EXIT_SILENT, NodeError
from mavguide.node.link import Received
from mavguide.node.node import GuidanceNode

__all__ = ["find_vehicle", "enter_offboard", "backoff"]

MAX_ACK_WAIT = 4.0  # s wall: the longest wait for one attempt


def backoff(first: float, attempt: int) -> float:
    """Wait for the ``attempt``-th try (0-based): 1.5 times longer each time, bounded."""
    return min(first * 1.5**attempt, max(first, MAX_ACK_WAIT))


def _is_autopilot(msg) -> bool:
    return msg.get_type() == "HEARTBEAT" and msg.type != MAV_TYPE_GCS and msg.autopilot != MAV_AUTOPILOT_INVALID


def find_vehicle(node: GuidanceNode) -> None:
    """Pin the first vehicle (matching ``--sysid``/``--compid``) that sends a HEARTBEAT and a state.

    Each new autopilot is greeted at once with our heartbeat (a vehicle that greets
    new peers then answers without waiting its 1 Hz); nothing else is ever answered.
    """
    cfg, link = node.cfg, node.link
    deadline = time.monotonic() + cfg.connect_timeout
    heard: dict[tuple[int, tuple[str, int]], Received] = {}  # (sysid, address) -> its autopilot's heartbeat
    while time.monotonic() < deadline:
        received = link.receive(0.2)
        for line in link.new_refusals():
            node.log(line)
        for rx in received:
            sysid, compid = rx.source
            if cfg.sysid and sysid != cfg.sysid:
                link.counters.foreign += 1
                continue
            if _is_autopilot(rx.msg) and (not cfg.compid or compid == cfg.compid):
                key = (sysid, rx.addr)
                if key not in heard:
                    if not link.greet(rx.addr):
                        continue  # beyond the few vehicles we answer before pinning one
                    node.heartbeat(to=rx.addr)
                heard[key] = rx  # its newest heartbeat
            elif rx.msg.get_type() == "LOCAL_POSITION_NED" and (sysid, rx.addr) in heard:
                beat = heard[(sysid, rx.addr)]
                link.pin(sysid, beat.source[1], rx.addr)
                node.view.compid = beat.source[1]
                node.absorb(beat)  # its status, and the telemetry's link monitor learns the vehicle
                node.absorb(rx)
                node.log(f"vehicle {sysid}/{node.view.compid} at {rx.addr[0]}:{rx.addr[1]} on {cfg.mavlink}")
                node.heard()
                return
    what = "heartbeat" if not heard else "LOCAL_POSITION_NED"
    refused = link.refusal_summary()
    raise NodeError(f"no vehicle {what} on {cfg.mavlink} within {cfg.connect_timeout:g} s"
                    + (f"; signed frames refused: {refused}" if refused else ""), EXIT_SILENT)


def enter_offboard(node: GuidanceNode) -> None:
    """Stream setpoints, then switch to offboard and arm, each confirmed."""
    node.stream_for(node.cfg.stream_before_offboard)
    _until_confirmed(node, MAV_CMD_DO_SET_MODE, [MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_MODE_OFFBOARD],
                     "offboard mode", lambda view: view.offboard,
                     lambda view, seq: view.confirm(seq, offboard_mode=px4_modes.OFFBOARD))
    _until_confirmed(node, MAV_CMD_COMPONENT_ARM_DISARM, [1], "arm", lambda view: view.armed and view.offboard,
                     lambda view, seq: view.confirm(seq, armed=True))


def _until_confirmed(node: GuidanceNode, command: int, params: list, what: str, reached, accepted) -> None:
    """COMMAND_LONG with retries until an ACCEPTED ack or a fresh heartbeat shows ``reached``."""
    cfg = node.cfg
    params = [*params, *[0.0] * (7 - len(params))]
    for attempt in range(cfg.command_attempts):
        sent_seq = node.view.status_seq
        node.send(node.link.mav.command_long_encode(*node.target, command, attempt, *params))
        deadline = time.monotonic() + backoff(cfg.ack_timeout, attempt)
        while time.monotonic() < deadline:
            for rx in node.step(0.05):
                msg = rx.msg
                if msg.get_type() == "COMMAND_ACK" and msg.command == command:
                    if msg.result == MAV_RESULT_ACCEPTED:
                        accepted(node.view, rx.seq)
                        node.log(f"{what}: accepted")
                        return
                    if msg.result == MAV_RESULT_IN_PROGRESS:
                        deadline = time.monotonic() + backoff(cfg.ack_timeout, attempt)  # the final ACK follows
                    elif msg.result == MAV_RESULT_TEMPORARILY_REJECTED:
                        node.log(f"{what}: temporarily rejected, retrying")
                        deadline = 0.0
                    else:
                        raise NodeError(f"the vehicle refused {what} (MAV_RESULT {msg.result})", EXIT_REFUSED)
            if node.view.status_seq > sent_seq and reached(node.view):
                node.log(f"{what}: confirmed by the vehicle's heartbeat (its ACK was lost)")
                return
    raise NodeError(f"no COMMAND_ACK for {what} after {cfg.command_attempts} attempts", EXIT_SILENT)
