"""What the node knows of the vehicle, from its messages (no I/O).

Every fact carries the extended sequence number of the message it came from, so a
reordered, older message never overwrites a newer fact (a heartbeat sent before
the ARM was accepted, delivered after it, must not read as "disarmed"). States are
also ordered by ``time_boot_ms``; duplicates and older states are dropped, and
measurements that are not physical are rejected before they reach the estimator.
A state with some numbers NaN (a sensor off) is kept as it is when the view is
``partial`` (the node's guidance has an estimator, which coasts the missing part)
and rejected otherwise; the first state must be whole.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from mavguide.mavlink import px4_modes
from mavguide.mavlink.vocabulary import (
    MAV_LANDED_STATE_ON_GROUND,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_SENSOR_ROTATION_PITCH_270,
    MAV_STATE_CRITICAL,
    MAV_STATE_EMERGENCY,
)

__all__ = ["VehicleView", "State", "Repeat", "Status", "Change", "MAX_POSITION", "MAX_SPEED", "TOUCHDOWN_NAMES"]

#: Bounds of a believable measurement: beyond them the value is corrupt or forged.
MAX_POSITION = 1.0e6  # m from the pad
MAX_SPEED = 1.0e4  # m/s
MAX_SCENARIO_TIME = 1.0e6  # s
SCEN_T_KEPT = 64  # frames of scenario-time stamps remembered
RANGES_KEPT = 16  # distance sensor readings remembered (1.6 s at PX4's 10 Hz)
#: A state this much later than the last one (ms of vehicle time) is a clock jump: refused, unless
#: :data:`JUMPS_BELIEVED` come in a row (the clock really moved on).
MAX_STATE_GAP_MS = 2000
JUMPS_BELIEVED = 3

#: The vehicle's touchdown report (NAMED_VALUE_FLOAT): time, errors, speeds, distance.
TOUCHDOWN_NAMES = ("td_t", "td_eps_r", "td_eps_v", "td_vz", "td_vh", "td_rh")


def _name(msg) -> str:
    name = msg.name
    if isinstance(name, bytes):
        name = name.decode("ascii", "replace")
    return name.rstrip("\x00")


def _failsafe(system_status: int) -> bool:
    return system_status in (MAV_STATE_CRITICAL, MAV_STATE_EMERGENCY)


@dataclass(frozen=True)
class State:
    """A new state of the vehicle as measured: its frame's ``time_boot_ms``, position and velocity (ENU)."""

    time_boot_ms: int
    r_enu: np.ndarray
    v_enu: np.ndarray


@dataclass(frozen=True)
class Repeat:
    """The vehicle re-sent the frame of ``state``, the newest: it waits on the answer (lockstep), which was lost."""

    state: State


@dataclass(frozen=True)
class Status:
    """A newer HEARTBEAT of the autopilot."""

    armed: bool
    custom_mode: int
    system_status: int

    @property
    def failsafe(self) -> bool:
        return _failsafe(self.system_status)


#: What a message changed that the node answers or reports.
Change = State | Repeat | Status


@dataclass
class VehicleView:
    """The vehicle's state and status as last reported, newest facts only."""

    compid: int = 1  # the autopilot component: only its HEARTBEAT is the vehicle's status
    armed: bool = False
    custom_mode: int = 0
    system_status: int = 0
    status_seq: int = -(2**62)  # extended seq of the fact behind armed / custom_mode
    landed_state: int = 0
    time_boot_ms: int | None = None
    r_enu: np.ndarray | None = None
    v_enu: np.ndarray | None = None
    scen_t: dict = field(default_factory=dict)  # time_boot_ms -> scenario time
    clock: tuple | None = None  # (time_boot_ms, scenario time) of the newest stamp
    setpoint_ms: dict = field(default_factory=dict)  # time_boot_ms -> stamp echoed by the setpoint in force
    touchdown: dict = field(default_factory=dict)
    rejected: int = 0  # measurements refused as non-finite or absurd
    partial: bool = False  # whether a state with NaN parts is taken (see the module docstring)
    partial_states: int = 0  # states taken with NaN parts
    landed_confirmations: int = 1  # ON_GROUND reports in a row before the vehicle counts as on the ground
    landed_reports: int = 0  # ON_GROUND reports in a row so far
    landed_flickers: int = 0  # ON_GROUND reports withdrawn by the next report
    ground_since_ms: int | None = None  # time_boot_ms of the state current at the first of these ON_GROUND reports
    clock_jumps: int = 0  # states refused for a jump of the clock
    #: the newest valid readings of a downward distance sensor: (time_boot_ms, m above the ground, the
    #: state's height then, m ENU)
    ground_ranges: deque = field(default_factory=lambda: deque(maxlen=RANGES_KEPT))
    _jumps_in_row: int = 0

    @property
    def offboard(self) -> bool:
        return px4_modes.is_offboard(self.custom_mode)

    @property
    def failsafe(self) -> bool:
        return _failsafe(self.system_status)

    @property
    def on_ground(self) -> bool:
        return self.landed_state == MAV_LANDED_STATE_ON_GROUND and self.landed_reports >= self.landed_confirmations

    def confirm(self, seq: int, armed: bool | None = None, offboard_mode: int | None = None) -> None:
        """What an accepted COMMAND_ACK (at ``seq``) establishes, until a newer heartbeat says otherwise."""
        if armed is not None:
            self.armed = armed
        if offboard_mode is not None:
            self.custom_mode = offboard_mode
        self.status_seq = max(self.status_seq, seq)

    def absorb(self, msg, seq: int) -> Change | None:
        """Take one message; returns a new state, a repeat of the newest or a new status, else None."""
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            return self._heartbeat(msg, seq)
        if kind == "LOCAL_POSITION_NED":
            return self._state(msg)
        if kind == "NAMED_VALUE_FLOAT":
            self._named_float(msg)
            return None
        if kind == "NAMED_VALUE_INT" and _name(msg) == "sp_ms":
            self.setpoint_ms[msg.time_boot_ms] = int(msg.value)
            _trim(self.setpoint_ms)
            return None
        if kind == "EXTENDED_SYS_STATE":
            self._landed(msg.landed_state)
        elif kind == "DISTANCE_SENSOR":
            self._range(msg)
        return None

    def _range(self, msg) -> None:
        """A downward distance sensor's reading (cm) inside its own range, not flagged invalid
        (signal_quality 1), newer than the last one kept, with the state's height at the time."""
        if msg.orientation != MAV_SENSOR_ROTATION_PITCH_270 or msg.signal_quality == 1:
            return
        if not msg.min_distance <= msg.current_distance <= msg.max_distance:
            return
        if self.ground_ranges and msg.time_boot_ms <= self.ground_ranges[-1][0]:
            return
        height = math.nan if self.r_enu is None else float(self.r_enu[2])
        self.ground_ranges.append((msg.time_boot_ms, msg.current_distance / 100.0, height))

    def _landed(self, state: int) -> None:
        if state == MAV_LANDED_STATE_ON_GROUND:
            self.landed_reports += 1
            if self.landed_reports == 1:
                self.ground_since_ms = self.time_boot_ms
        else:
            if 0 < self.landed_reports < self.landed_confirmations:
                self.landed_flickers += 1
            self.landed_reports = 0
        self.landed_state = state

    def _heartbeat(self, msg, seq: int) -> Status | None:
        if msg.get_srcComponent() != self.compid or seq <= self.status_seq:
            return None  # another component's, or older than what we know
        self.status_seq = seq
        self.armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        self.custom_mode, self.system_status = msg.custom_mode, msg.system_status
        return Status(self.armed, self.custom_mode, self.system_status)

    def _state(self, msg) -> State | Repeat | None:
        # Plain floats: the checks run on every state, and six numbers cost less than two arrays.
        n, e, d, vn, ve, vd = msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz
        numbers = (n, e, d, vn, ve, vd)
        whole = all(map(math.isfinite, numbers))
        partial = not whole and self.partial and self.r_enu is not None and not any(map(math.isinf, numbers))
        if not (whole or partial) or _size(n, e, d) > MAX_POSITION or _size(vn, ve, vd) > MAX_SPEED:
            self.rejected += 1
            return None
        if self.time_boot_ms is not None and msg.time_boot_ms == self.time_boot_ms:
            assert self.r_enu is not None and self.v_enu is not None
            return Repeat(State(self.time_boot_ms, self.r_enu, self.v_enu))
        if self.time_boot_ms is not None and msg.time_boot_ms < self.time_boot_ms:
            return None  # a reordered older frame
        if self.time_boot_ms is not None and msg.time_boot_ms - self.time_boot_ms > MAX_STATE_GAP_MS:
            self._jumps_in_row += 1
            if self._jumps_in_row < JUMPS_BELIEVED:
                self.clock_jumps += 1
                self.rejected += 1
                return None
        self._jumps_in_row = 0
        self.partial_states += int(partial)
        self.time_boot_ms = msg.time_boot_ms
        self.r_enu, self.v_enu = np.array([e, n, -d], dtype=float), np.array([ve, vn, -vd], dtype=float)  # NED -> ENU
        return State(self.time_boot_ms, self.r_enu, self.v_enu)

    def _named_float(self, msg) -> None:
        name, value = _name(msg), float(msg.value)
        if not math.isfinite(value) or abs(value) > MAX_SCENARIO_TIME:
            self.rejected += 1
            return
        if name == "scen_t":
            self.scen_t[msg.time_boot_ms] = value
            if value >= 0.0 and (self.clock is None or msg.time_boot_ms >= self.clock[0]):
                self.clock = (msg.time_boot_ms, value)
            _trim(self.scen_t)
        elif name in TOUCHDOWN_NAMES:
            self.touchdown[name] = value

    def scenario_time(self, time_boot_ms: int) -> float | None:
        """Scenario time of a frame: its own stamp, else the newest stamp advanced by the
        ``time_boot_ms`` difference; None before the scenario (stamp < 0) or without stamps."""
        if time_boot_ms in self.scen_t:
            t = self.scen_t[time_boot_ms]
            return t if t >= 0.0 else None
        if self.clock is not None:
            ms, t = self.clock
            return t + (time_boot_ms - ms) / 1000.0
        return None


def _size(x: float, y: float, z: float) -> float:
    """Length of a vector whose unknown (NaN) parts count as zero."""
    return math.hypot(*(0.0 if math.isnan(c) else c for c in (x, y, z)))


def _trim(table: dict) -> None:
    while len(table) > SCEN_T_KEPT:
        table.pop(next(iter(table)))
