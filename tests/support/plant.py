"""Start a plant process and talk to it, for the tests and the benchmarks.

:class:`PlantProcess` runs ``python -m mavguide plant-sim`` through :mod:`mavguide.launcher` on
free ports (stdout and stderr go to temporary files); :class:`PlantClient` is a pymavlink
connection bound to the address the plant sends to, with the few helpers a client needs;
:func:`fly_lockstep` flies a scenario open loop through it.
"""
from __future__ import annotations

import subprocess
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink import mavutil

from mavguide.launcher import free_udp_port, mavguide_command, start, stop
from mavguide.mavlink.dialect import mavlink
from mavguide.mavlink.vocabulary import FRAME_LOCAL_NED, TYPE_MASK_ACCEL

REPO_ROOT = Path(__file__).resolve().parents[2]


class PlantProcess:
    """``python -m mavguide plant-sim ARGS --offboard 127.0.0.1:P1 --gcs 127.0.0.1:P2``.

    Use as a context manager: the process is always terminated (then killed) on exit.
    """

    def __init__(self, args: Sequence[str] = (), offboard_port: int | None = None, gcs_port: int | None = None,
                 loaded: bool = True):
        self.offboard_port = offboard_port or free_udp_port()
        self.gcs_port = gcs_port or free_udp_port()
        self._dir = tempfile.TemporaryDirectory(prefix="plant_")
        self.stdout_path = Path(self._dir.name) / "stdout"
        self.stderr_path = Path(self._dir.name) / "stderr"
        self.args = mavguide_command("plant-sim", *args, "-v", "--offboard", f"127.0.0.1:{self.offboard_port}",
                                     "--gcs", f"127.0.0.1:{self.gcs_port}")
        self.loaded = loaded
        self.proc: subprocess.Popen | None = None

    def start(self) -> PlantProcess:
        """Start the plant and, with ``loaded``, wait until its dynamics are loaded (it rejects arming
        before, as PX4 does until its estimator has settled): the clients of most tests arm at once."""
        self.proc = start(self.args, stdout=self.stdout_path, stderr=self.stderr_path, cwd=REPO_ROOT)
        return self.wait_loaded() if self.loaded else self

    def wait_loaded(self, timeout: float = 180.0) -> PlantProcess:
        """Until the plant's dynamics are loaded (its log says so)."""
        deadline = time.monotonic() + timeout
        while "kernels loaded" not in self.stderr() and self.proc is not None and self.proc.poll() is None:
            if time.monotonic() > deadline:  # a plant that exited is for its test to judge
                raise RuntimeError(f"plant-sim did not load its dynamics in {timeout:g} s: {self.stderr()[-1000:]}")
            time.sleep(0.05)
        return self

    def stop(self, timeout: float = 5.0) -> int | None:
        if self.proc is None:
            return None
        stop(self.proc, timeout=timeout)
        return self.proc.returncode

    def stdout(self) -> str:
        return self.stdout_path.read_text()

    def stderr(self) -> str:
        return self.stderr_path.read_text()

    def __enter__(self) -> PlantProcess:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
        self._dir.cleanup()


class PlantClient:
    """A pymavlink peer of one plant link (it binds the port the plant sends to)."""

    def __init__(self, port: int, source_system: int = 255, source_component: int = 190):
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=source_system, source_component=source_component
        )
        self.mav = self.conn.mav

    def recv(self, types=None, timeout: float = 2.0, cond=None):
        """Next message of ``types`` (name or list) satisfying ``cond``, or None."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            msg = self.conn.recv_match(type=types, blocking=True, timeout=min(left, 0.1))
            if msg is not None and (cond is None or cond(msg)):
                return msg

    def drain(self) -> None:
        """Drop what the plant sent so far (a test that starts reading once the plant is loaded)."""
        while self.conn.recv_match(blocking=False) is not None:
            pass

    def collect(self, duration: float, types=None) -> list:
        """Every message (of ``types``) received during ``duration`` seconds."""
        out, deadline = [], time.monotonic() + duration
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(type=types, blocking=True, timeout=0.05)
            if msg is not None:
                out.append(msg)
        return out

    def command(self, command: int, *params: float, target=(1, 1), timeout: float = 2.0):
        """COMMAND_LONG; returns its COMMAND_ACK (or None)."""
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(target[0], target[1], command, 0, *p)
        return self.recv("COMMAND_ACK", timeout, lambda m: m.command == command)

    def setpoint(self, time_boot_ms: int, a_ned, target=(1, 1), frame: int = FRAME_LOCAL_NED,
                 type_mask: int = TYPE_MASK_ACCEL) -> None:
        """SET_POSITION_TARGET_LOCAL_NED carrying an acceleration setpoint (NED)."""
        ax, ay, az = (float(x) for x in a_ned)
        self.mav.set_position_target_local_ned_send(
            time_boot_ms, target[0], target[1], frame, type_mask, 0, 0, 0, 0, 0, 0, ax, ay, az, 0, 0
        )

    def close(self) -> None:
        self.conn.close()


@dataclass(frozen=True)
class Frame:
    """One flown or waiting frame as a lockstep client saw it (NED state as sent, float32 values)."""

    ms: int
    scen_t: float  # the plant's scen_t, or (standard_only) the time since the first frame armed in offboard
    state: tuple[float, ...]  # x, y, z, vx, vy, vz of LOCAL_POSITION_NED
    sp_ms: int | None  # the setpoint the vehicle says flew the step that ended at this frame


@dataclass
class LockstepFlight:
    frames: list[Frame] = field(default_factory=list)
    messages: list = field(default_factory=list)  # STATUSTEXT, NAMED_VALUE_FLOAT and HEARTBEAT seen
    touchdown: dict[str, float] = field(default_factory=dict)  # the td_* report, if any


def fly_lockstep(client: PlantClient, command: Callable[[int], Sequence[float]], max_frames: int | None = None,
                 pre_frames: int = 3, timeout: float = 5.0, standard_only: bool = False) -> LockstepFlight:
    """Stream, switch to offboard, arm, then answer every frame with ``command(j)`` (NED a_sp).

    ``j`` is the scenario step the frame starts (``round(scen_t * 50)`` at 50 Hz; -1 before
    the start). Stops at the touchdown report (reading 0.3 s more) or after ``max_frames``
    frames of the scenario. ``standard_only``: for ``plant-sim --standard-only``, which sends
    no ``scen_t`` and no report: the first frame after the arming is t = 0 (the plant sends it
    when the scenario starts), and the flight ends at EXTENDED_SYS_STATE ON_GROUND.
    """
    out = LockstepFlight()
    lpn = client.recv("LOCAL_POSITION_NED", 10.0)
    if lpn is None:
        raise AssertionError("no LOCAL_POSITION_NED from the plant")
    for _ in range(pre_frames):
        client.setpoint(lpn.time_boot_ms, command(-1))
        lpn = client.recv("LOCAL_POSITION_NED", 2.0, lambda m, ms=lpn.time_boot_ms: m.time_boot_ms != ms)
    if client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6).result != mavlink.MAV_RESULT_ACCEPTED:
        raise AssertionError("offboard refused")
    if client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result != mavlink.MAV_RESULT_ACCEPTED:
        raise AssertionError("arming refused")
    scen: dict[int, float] = {}
    sp_ms: dict[int, int] = {}
    t0_ms: int | None = None  # standard_only: the frame of t = 0
    types = ["LOCAL_POSITION_NED", "NAMED_VALUE_FLOAT", "NAMED_VALUE_INT", "STATUSTEXT", "HEARTBEAT",
             "EXTENDED_SYS_STATE"]
    while max_frames is None or sum(f.scen_t >= 0 for f in out.frames) < max_frames:
        m = client.recv(types, timeout)
        if m is None:
            raise AssertionError("the plant stopped answering")
        kind = m.get_type()
        if kind == "NAMED_VALUE_INT" and m.name == "sp_ms":
            sp_ms[m.time_boot_ms] = m.value
        elif kind == "NAMED_VALUE_FLOAT" and m.name == "scen_t":
            scen[m.time_boot_ms] = m.value
        elif kind == "NAMED_VALUE_FLOAT" and m.name.startswith("td_"):
            out.touchdown[m.name] = m.value
            if len(out.touchdown) == 6:
                out.messages += client.collect(0.3)  # before --exit-on-touchdown exits
                break
        elif kind == "EXTENDED_SYS_STATE" and standard_only and m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
            out.messages += [m, *client.collect(0.3)]
            break
        elif kind == "EXTENDED_SYS_STATE":
            continue
        elif kind == "LOCAL_POSITION_NED":
            if standard_only:
                t0_ms = m.time_boot_ms if t0_ms is None else t0_ms
                s = (m.time_boot_ms - t0_ms) / 1000.0
            else:
                s = scen[m.time_boot_ms]  # scen_t comes first in a frame
            out.frames.append(Frame(m.time_boot_ms, s, (m.x, m.y, m.z, m.vx, m.vy, m.vz), sp_ms.get(m.time_boot_ms)))
            client.setpoint(m.time_boot_ms, command(int(round(s * 50.0)) if s >= 0 else -1))
            continue
        out.messages.append(m)
    return out
