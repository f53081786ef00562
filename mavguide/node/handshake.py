"""Finding the vehicle and entering offboard, through a link that loses and reorders.

Every step is confirmed by what the vehicle acknowledges *or* reports: a COMMAND_ACK
may be lost, so a fresh HEARTBEAT that shows the requested state confirms the step
as well; a command without either is retried with a growing wait. A lost or
duplicated datagram therefore costs a retry, never the flight.
"""
from __future__ import annotations

import time

from mavguide.mavlink import px4_modes
from mavguide.mavlink.dialect import mavlink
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
from mavguide.node.exits import EXIT_REFUSED, EXIT_SILENT, NodeError
from mavguide.node.link import Received
from mavguide.node.node import GuidanceNode
from mavguide.node.px4_rules import MAV_CMD_SET_MESSAGE_INTERVAL, MULTICOPTERS, stream_intervals

__all__ = ["find_vehicle", "enter_offboard", "reenter_offboard", "backoff", "Stalled"]

#: plant_sim's streams on the node's link that neither the node nor its telemetry reads: ODOMETRY
#: (the state again) and ATTITUDE_QUATERNION (ATTITUDE again).
UNREAD_PLANT_STREAMS = (mavlink.MAVLINK_MSG_ID_ODOMETRY, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION)
#: ... and those only the telemetry reads (its tlog's attitude, position and GPS track).
TELEMETRY_PLANT_STREAMS = (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                           mavlink.MAVLINK_MSG_ID_GPS_RAW_INT)

MAX_ACK_WAIT = 4.0  # s wall: the longest wait for one attempt
READY_POLL = 0.25  # s wall between the tries of a command the vehicle rejected as not ready
STALL_TIMEOUT = 2.0  # s wall: a pinned system's clock must move while it is answered
MAX_STAMPED = 64  # senders remembered as stamping scenario time


class Stalled(NodeError):
    """The pinned system's clock does not run while it is answered: not a vehicle to fly."""

    def __init__(self, key: tuple[int, tuple[str, int]], stopped_ms: int | None):
        super().__init__(f"system {key[0]} at {key[1][0]}:{key[1][1]}: its clock stands at time_boot_ms "
                         f"{stopped_ms} while answered", EXIT_SILENT)
        self.key = key


def backoff(first: float, attempt: int) -> float:
    """Wait for the ``attempt``-th try (0-based): 1.5 times longer each time, bounded."""
    return min(first * 1.5**attempt, max(first, MAX_ACK_WAIT))


def _is_autopilot(msg) -> bool:
    return msg.get_type() == "HEARTBEAT" and msg.type != MAV_TYPE_GCS and msg.autopilot != MAV_AUTOPILOT_INVALID


def find_vehicle(node: GuidanceNode, passed: frozenset = frozenset()) -> None:
    """Pin the first vehicle (matching ``--sysid``/``--compid``) that sends a HEARTBEAT and a state,
    leaving out the ``passed`` ``(sysid, address)`` pairs (systems that failed the handshake:
    :func:`enter_offboard` passes over a system whose clock does not run).

    Each new autopilot is greeted at once with our heartbeat (a vehicle that greets
    new peers then answers without waiting its 1 Hz); nothing else is ever answered.
    Whether it stamps scenario time (``scen_t``) tells plant_sim from a standard vehicle.
    """
    cfg, link = node.cfg, node.link
    deadline = time.monotonic() + cfg.connect_timeout
    heard: dict[tuple[int, tuple[str, int]], Received] = {}  # (sysid, address) -> its autopilot's heartbeat
    stamps: set[tuple[int, tuple[str, int]]] = set()  # senders that stamp scen_t
    while time.monotonic() < deadline:
        received = link.receive(0.2)
        for line in link.new_refusals():
            node.log(line)
        for rx in received:
            sysid, compid = rx.source
            key = (sysid, rx.addr)
            if (cfg.sysid and sysid != cfg.sysid) or key in passed:
                link.counters.foreign += 1
                continue
            if _is_autopilot(rx.msg) and (not cfg.compid or compid == cfg.compid):
                if key not in heard:
                    if not link.greet(rx.addr):
                        continue  # beyond the few vehicles we answer before pinning one
                    node.heartbeat(to=rx.addr)
                heard[key] = rx  # its newest heartbeat
            elif rx.msg.get_type() == "NAMED_VALUE_FLOAT" and _name(rx.msg) == "scen_t" and len(stamps) < MAX_STAMPED:
                stamps.add(key)
            elif rx.msg.get_type() == "LOCAL_POSITION_NED" and key in heard:
                _pin(node, heard[key], rx, plant_sim=key in stamps)
                return
    what = "heartbeat" if not heard else "LOCAL_POSITION_NED"
    refused = link.refusal_summary()
    raise NodeError(f"no vehicle {what} on {cfg.mavlink} within {cfg.connect_timeout:g} s"
                    + (f"; signed frames refused: {refused}" if refused else ""), EXIT_SILENT)


def _name(msg) -> str:
    name = msg.name
    return (name.decode("ascii", "replace") if isinstance(name, bytes) else name).rstrip("\x00")


def _pin(node: GuidanceNode, beat: Received, state: Received, plant_sim: bool) -> None:
    sysid = beat.source[0]
    node.link.pin(sysid, beat.source[1], state.addr)
    node.view.compid = beat.source[1]
    node.absorb(beat)  # its status, and the telemetry's link monitor learns the vehicle
    node.absorb(state)
    node.log(f"vehicle {sysid}/{node.view.compid} at {state.addr[0]}:{state.addr[1]} on {node.cfg.mavlink}")
    node.heard()
    kind = node.cfg.vehicle_type
    node.use_standard(kind == "px4" or (kind == "auto" and not plant_sim), multicopter=beat.msg.type in MULTICOPTERS)
    # PX4's multicopter: the state at 50 Hz, the streams the node does not read off. plant_sim: the
    # streams nobody reads off (ODOMETRY alone would be a fifth of a frame's messages), the telemetry's too
    # when there is none; on this link only, the ground station's keeps them all.
    if node.multicopter:
        intervals = stream_intervals()
    elif node.standard:
        intervals = {}
    else:
        unread = UNREAD_PLANT_STREAMS + (TELEMETRY_PLANT_STREAMS if node.publisher is None else ())
        intervals = {msg_id: -1.0 for msg_id in unread}
    for msg_id, interval in intervals.items():
        node.send(node.link.mav.command_long_encode(sysid, beat.source[1], MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                    msg_id, interval, 0, 0, 0, 0, 0))


def enter_offboard(node: GuidanceNode, stream: float | None = None) -> None:
    """Stream setpoints (``stream`` s of vehicle time, default the configured), then switch to
    offboard and arm, each confirmed."""
    _stream(node, node.cfg.stream_before_offboard if stream is None else stream)
    _until_confirmed(node, MAV_CMD_DO_SET_MODE, [MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_MODE_OFFBOARD],
                     "offboard mode", lambda view: view.offboard,
                     lambda view, seq: view.confirm(seq, offboard_mode=px4_modes.OFFBOARD))
    _until_confirmed(node, MAV_CMD_COMPONENT_ARM_DISARM, [1], "arm", lambda view: view.armed and view.offboard,
                     lambda view, seq: view.confirm(seq, armed=True))


def reenter_offboard(node: GuidanceNode, stream: float) -> None:
    """Back into offboard in flight (the vehicle armed, out of it): stream setpoints for ``stream`` s
    of vehicle time (its entry check wants a live stream), then switch to offboard, confirmed."""
    _stream(node, stream)
    _until_confirmed(node, MAV_CMD_DO_SET_MODE, [MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_MODE_OFFBOARD],
                     "offboard mode", lambda view: view.offboard,
                     lambda view, seq: view.confirm(seq, offboard_mode=px4_modes.OFFBOARD))


def _stream(node: GuidanceNode, seconds: float) -> None:
    """Answer states for ``seconds`` of vehicle time; :class:`Stalled` if the clock stands still
    for :data:`STALL_TIMEOUT` (a system that repeats one state whatever it is answered)."""
    view = node.view
    start_ms = last_ms = view.time_boot_ms
    assert start_ms is not None
    node.answer_held()
    changed = time.monotonic()
    while (view.time_boot_ms or start_ms) - start_ms < seconds * 1000.0:
        node.step(0.05)
        if view.time_boot_ms != last_ms:
            last_ms, changed = view.time_boot_ms, time.monotonic()
        elif time.monotonic() - changed > STALL_TIMEOUT:
            assert node.link.pinned is not None
            raise Stalled((node.link.pinned[0], node.link.pinned[2]), last_ms)


def _until_confirmed(node: GuidanceNode, command: int, params: list, what: str, reached, accepted) -> None:
    """COMMAND_LONG with retries until an ACCEPTED ack or a fresh heartbeat shows ``reached``. A
    temporary rejection (a vehicle not ready yet: PX4's estimator settling, plant_sim's dynamics
    loading) is retried every :data:`READY_POLL` s, for up to ``cfg.ready_timeout`` s in all,
    without counting an attempt."""
    cfg = node.cfg
    params = [*params, *[0.0] * (7 - len(params))]
    attempt, sends, ready_by, told = 0, 0, time.monotonic() + cfg.ready_timeout, False
    while attempt < cfg.command_attempts:
        sent_seq = node.view.status_seq
        node.send(node.link.mav.command_long_encode(*node.target, command, min(sends, 255), *params))
        sends += 1
        deadline, rejected = time.monotonic() + backoff(cfg.ack_timeout, attempt), False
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
                        rejected, deadline = True, min(deadline, time.monotonic() + READY_POLL)
                    else:
                        raise NodeError(f"the vehicle refused {what} (MAV_RESULT {msg.result})", EXIT_REFUSED)
            if node.view.status_seq > sent_seq and reached(node.view):
                node.log(f"{what}: confirmed by the vehicle's heartbeat (its ACK was lost)")
                return
        if rejected:
            if time.monotonic() > ready_by:
                raise NodeError(f"the vehicle rejected {what} as not ready for {cfg.ready_timeout:g} s", EXIT_REFUSED)
            if not told:
                node.log(f"{what}: temporarily rejected (the vehicle is not ready), retrying")
                told = True
        else:
            attempt += 1
    raise NodeError(f"no COMMAND_ACK for {what} after {cfg.command_attempts} attempts", EXIT_SILENT)
