"""The telemetry of one landing, on a Zenoh network of its own, logged by a ``mavguide log`` of its own.

The node publishes as vehicle ``name``, a Zenoh peer with every kind of scouting
off: it connects only to ``tcp/127.0.0.1:PORT``, where the landing's
logger listens, on a port free a moment before. Nothing else is on that network,
so concurrent landings never see each other's samples, and nothing of it reaches
the project's default loopback rendezvous. The node waits for the logger before it
flies (``--expect-loggers 1``) and, before it closes, for the logger to have
everything (the publisher's barrier), so the log holds the whole flight.

The log is written on the machine that flies the landing, into the landing's
temporary folder; :meth:`Recording.files` returns it as data, and the collector
writes it into the run's own folder (a worker needs no shared file system).
"""
from __future__ import annotations

import json
import signal
import socket
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

from mavguide import launcher
from mavguide.launcher import free_port, mavguide_command
from mavguide.telemetry.network.config import isolated_config_dict
from mavguide.telemetry.record.logger import LOCK_NAME, RAW_NAME

__all__ = ["Recording"]

#: Seconds the node waits for its logger.
LOGGER_WAIT = 20.0
#: Seconds the logger may take to drain, export its files and exit (the exports: a few seconds of CPU
#: for a landing, much longer on a loaded machine).
LOGGER_STOP = 300.0
LOG_DIR = "telemetry"
#: What the logger writes that is not kept: its lock and the recording the others are exported from.
NOT_KEPT = (LOCK_NAME, RAW_NAME)


@dataclass
class Recording:
    """One landing's logger: where it listens, where it writes, its process."""

    name: str  # the vehicle name: keys mavguide/<name>/...
    folder: Path  # the landing's temporary folder
    port: int
    proc: subprocess.Popen | None = field(default=None, repr=False)

    @classmethod
    def prepare(cls, workdir: Path, name: str) -> Recording:
        """Zenoh configurations of the logger (listens) and the node (connects) on a fresh port."""
        recording = cls(name, workdir, free_port(socket.SOCK_STREAM))
        for who, listen in (("logger", True), ("node", False)):
            config = isolated_config_dict(recording.port, listen=listen, connect=not listen)
            (workdir / f"zenoh_{who}.json5").write_text(json.dumps(config) + "\n")
        return recording

    @property
    def out(self) -> Path:
        return self.folder / LOG_DIR

    def node_args(self) -> list[str]:
        return ["--zenoh-config", str(self.folder / "zenoh_node.json5"), "--vehicle", self.name,
                "--expect-loggers", "1", "--logger-timeout", f"{LOGGER_WAIT:g}"]

    def start(self) -> None:
        command = mavguide_command("log", "--out", str(self.out), "--key", f"mavguide/{self.name}/**",
                                   "--name", self.name, "--zenoh-config", str(self.folder / "zenoh_logger.json5"),
                                   "--tlog-clock", "vehicle")
        self.proc = launcher.start(command, stdout=self.folder / "log.out", stderr=self.folder / "log.err")

    def stop(self) -> int | None:
        """Stop the logger (it drains what is in flight first); its exit code, None if it had to be killed."""
        if self.proc is None:
            return None
        return self.proc.returncode if launcher.stop(self.proc, signum=signal.SIGINT, timeout=LOGGER_STOP) else None

    def files(self) -> dict[str, bytes]:
        """The log's files by their path in its folder, and the logger's own messages."""
        found = {str(p.relative_to(self.out)): p.read_bytes() for p in sorted(self.out.rglob("*"))
                 if p.is_file() and p.name not in NOT_KEPT}
        for name in ("log.out", "log.err"):
            path = self.folder / name
            if path.exists() and path.stat().st_size:
                found[name] = path.read_bytes()
        return found
