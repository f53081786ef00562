"""Run PX4 SITL with its SIH quadrotor (PX4's own physics inside the px4 binary) as a real vehicle.

The px4 build (``bin/px4`` and the ROMFS ``etc/``, docs/px4.md says how to get one) is
found through the environment variable :data:`PX4_ENV`; :func:`skip_reason` says in one
line why it cannot be used. :class:`Px4Sih` starts one instance in a temporary working
folder: its own ``bin/`` of ``px4-<module>`` links to the binary (PX4's start-up script
runs each module through them, so a copy of the build whose links were flattened to
files still runs), no flight logs (``SDLOG_MODE`` -1: a full log grows by hundreds of
MB per hour), and parameters from ``params`` (PX4's ``PX4_PARAM_<NAME>`` environment).

Ports of instance ``i`` (all UDP on loopback): the offboard link sends to 14540 + i, the
SIH ground truth (HIL_STATE_QUATERNION) to 19410 + i; the system id is 1 + i.
"""
from __future__ import annotations

import os
import signal
import socket
import struct
import subprocess
import tempfile
import time
from pathlib import Path

__all__ = ["PX4_ENV", "Px4Sih", "GroundTruth", "px4_dir", "skip_reason", "free_instance", "read_params"]

PX4_ENV = "PX4_SIH_DIR"
#: Every UDP port instance i binds or sends to, less i (start-up script px4-rc.mavlink).
PORTS = (14540, 14580, 18570, 19410, 19450, 14280, 14030, 13030, 13280)
START_TIMEOUT = 60.0  # s wall for the start-up script and the estimator to be ready for take-off


def px4_dir() -> Path | None:
    value = os.environ.get(PX4_ENV)
    return Path(value).resolve() if value else None


def skip_reason() -> str | None:
    """Why PX4 SIH cannot be run here (one line), or None."""
    folder = px4_dir()
    if folder is None:
        return f"PX4 SIH not available: set {PX4_ENV} to a folder with bin/px4 and etc/ (docs/px4.md)"
    if not os.access(folder / "bin" / "px4", os.X_OK) or not (folder / "etc" / "init.d-posix").is_dir():
        return f"PX4 SIH not available: {PX4_ENV}={folder} has no executable bin/px4 and etc/init.d-posix"
    return None


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _server_running(instance: int) -> bool:
    """Whether a px4 of this instance answers on its server socket (a stale socket file does not)."""
    path = Path(f"/tmp/px4-sock-{instance}")
    if not path.exists():
        return False
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        try:
            s.connect(str(path))
        except OSError:
            return False
    return True


def free_instance(first: int = 3, last: int = 9, avoid: tuple[int, ...] = ()) -> int:
    """A PX4 instance number whose ports and server socket are all free."""
    for i in range(first, last + 1):
        if i in avoid or _server_running(i):
            continue
        if all(_udp_free(base + i) for base in PORTS):
            return i
    raise RuntimeError(f"no free PX4 instance in {first}..{last}")


def read_params(port: int, names, timeout: float = 20.0) -> dict[str, float]:
    """Parameters read by name (PARAM_REQUEST_READ, repeated until each PARAM_VALUE came) from the px4
    whose offboard link sends to ``port``."""
    from mavguide.mavlink.dialect import mavlink

    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=191)
    mav.robust_parsing = True
    values: dict[str, float] = {}
    deadline = time.monotonic() + timeout
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", port))
        sock.settimeout(0.2)
        peer, sysid, asked = None, 0, 0.0
        while len(values) < len(names):
            if time.monotonic() > deadline:
                raise RuntimeError(f"px4 on port {port} did not answer for {sorted(set(names) - set(values))}")
            try:
                data, addr = sock.recvfrom(65535)
            except OSError:
                data, addr = b"", None
            for msg in mav.parse_buffer(data) or []:
                if msg.get_type() == "HEARTBEAT" and peer is None:
                    peer, sysid = addr, msg.get_srcSystem()
                elif msg.get_type() == "PARAM_VALUE" and msg.param_id in names:
                    values[msg.param_id] = _param_value(msg.param_value, msg.param_type)
            if peer is not None and time.monotonic() - asked > 1.0:
                asked = time.monotonic()
                for name in names:
                    if name not in values:
                        sock.sendto(mav.param_request_read_encode(sysid, 1, name.encode(), -1).pack(mav), peer)
    return values


def _param_value(wire: float, param_type: int) -> float:
    """A PARAM_VALUE's value: PX4 sends integers bytewise in the float's four bytes."""
    if param_type == 9:  # MAV_PARAM_TYPE_REAL32
        return float(wire)
    return float(struct.unpack("<i", struct.pack("<f", wire))[0])


class Px4Sih:
    """One px4 process (SIH quadrotor); a context manager that always stops it."""

    def __init__(self, instance: int, speed: float = 1.0, params: dict[str, float] | None = None,
                 folder: Path | None = None):
        self.folder = folder or px4_dir()
        if self.folder is None:
            raise RuntimeError(skip_reason() or "no PX4")
        self.instance, self.speed, self.params = instance, speed, dict(params or {})
        self._tmp = tempfile.TemporaryDirectory(prefix=f"px4sih{instance}_")
        self.work = Path(self._tmp.name)
        self.log_path = self.work / "px4.log"
        self.proc: subprocess.Popen | None = None

    @property
    def offboard_port(self) -> int:
        return 14540 + self.instance

    @property
    def truth_port(self) -> int:
        return 19410 + self.instance

    @property
    def sysid(self) -> int:
        return 1 + self.instance

    def _bin(self) -> Path:
        assert self.folder is not None
        bindir = self.work / "bin"
        bindir.mkdir()
        (bindir / "px4").symlink_to(self.folder / "bin" / "px4")
        for entry in (self.folder / "bin").iterdir():
            if entry.name.startswith("px4-") and entry.name != "px4-alias.sh":
                (bindir / entry.name).symlink_to("px4")
        alias = self.folder / "bin" / "px4-alias.sh"
        if alias.exists():
            (bindir / "px4-alias.sh").write_bytes(alias.read_bytes())
        return bindir

    def start(self) -> Px4Sih:
        assert self.folder is not None
        bindir = self._bin()
        env = dict(os.environ, PX4_SYS_AUTOSTART="10040", PX4_SIM_MODEL="sihsim_quadx", PX4_SIMULATOR="sihsim",
                   HEADLESS="1", PX4_PARAM_SDLOG_MODE="-1")
        env["PATH"] = f"{bindir}{os.pathsep}{env.get('PATH', '')}"
        if self.speed != 1.0:
            env["PX4_SIM_SPEED_FACTOR"] = f"{self.speed:g}"
        for name, value in self.params.items():
            env[f"PX4_PARAM_{name}"] = f"{value:g}"
        rootfs = self.work / "rootfs"
        rootfs.mkdir()
        with open(self.log_path, "wb") as log:
            self.proc = subprocess.Popen(
                [str(bindir / "px4"), "-d", "-i", str(self.instance), "-w", str(rootfs), str(self.folder / "etc")],
                cwd=rootfs, env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True)
        self._wait_ready()
        return self

    def _wait_ready(self) -> None:
        deadline = time.monotonic() + START_TIMEOUT
        while time.monotonic() < deadline:
            text = self.log_text()
            if "Ready for takeoff" in text:
                return
            if "Startup script returned with return value" in text or (self.proc and self.proc.poll() is not None):
                break
            time.sleep(0.2)
        tail = " | ".join(self.log_text().splitlines()[-5:])
        self.stop()
        raise RuntimeError(f"px4 instance {self.instance} not ready for take-off: {tail}")

    def log_text(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            for sig, wait in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
                try:
                    os.killpg(self.proc.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    self.proc.wait(wait)
                    break
                except subprocess.TimeoutExpired:
                    continue
        sock = Path(f"/tmp/px4-sock-{self.instance}")
        if self.proc is not None and sock.is_socket():
            sock.unlink(missing_ok=True)

    def __enter__(self) -> Px4Sih:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
        self._tmp.cleanup()


class GroundTruth:
    """SIH's ground truth (HIL_STATE_QUATERNION on :attr:`Px4Sih.truth_port`), recorded by a thread.

    The pad is where the vehicle stood at the first sample (PX4's local origin is there too).
    :meth:`touchdowns` finds each descent's contact with the ground: the last sample above
    :data:`CONTACT_HEIGHT` before the vehicle stands on it.
    """

    AIRBORNE = 1.0  # m above the pad: the vehicle flies
    CONTACT_HEIGHT = 0.02  # m: at or below, it stands on the ground

    def __init__(self, port: int):
        import threading

        from mavguide.mavlink.dialect import mavlink

        self._mav = mavlink.MAVLink(None)
        self._mav.robust_parsing = True
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        #: (received, monotonic s; n, e, h m from the pad; vn, ve, vd m/s): SIH leaves time_usec 0
        self.samples: list[tuple[float, float, float, float, float, float, float]] = []
        self._origin: tuple[int, int, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import math

        while not self._stop.is_set():
            try:
                data = self.sock.recv(65535)
            except OSError:
                continue
            for msg in self._mav.parse_buffer(data) or []:
                if msg.get_type() != "HIL_STATE_QUATERNION":
                    continue
                if self._origin is None:
                    self._origin = (msg.lat, msg.lon, msg.alt)
                lat0, lon0, alt0 = self._origin
                k = math.radians(1e-7) * 6_371_000.0
                self.samples.append((time.monotonic(), (msg.lat - lat0) * k,
                                     (msg.lon - lon0) * k * math.cos(math.radians(lat0 * 1e-7)),
                                     (msg.alt - alt0) / 1000.0, msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0))

    def touchdowns(self) -> list[dict]:
        """Each landing: distance from the pad and its north and east parts (m), vertical and
        horizontal speed (m/s) at contact, and when (monotonic s)."""
        import math

        out, airborne, last_above = [], False, None
        for sample in list(self.samples):
            h = sample[3]
            if h > self.AIRBORNE:
                airborne = True
            if h > self.CONTACT_HEIGHT:
                last_above = sample
            elif airborne and last_above is not None:
                _, n, e, _, vn, ve, vd = last_above
                out.append({"t": last_above[0], "distance": math.hypot(n, e), "vertical_speed": vd,
                            "horizontal_speed": math.hypot(vn, ve), "north": n, "east": e})
                airborne = False
        return out

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()
