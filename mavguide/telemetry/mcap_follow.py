"""The MCAP writer process: follows the logger's JSONL as it grows and writes ``telemetry.mcap``.

Writing an MCAP in Python costs more per sample than everything else the logger
does, so the logger leaves it to this child process (run at a lower priority):
the logger's receive loop never waits for it, a burst only makes it lag, and it
catches up once the burst is over.  It reads the JSONL from its start (an MCAP
cannot be appended to: a restarted logger's follower rewrites the file whole),
closes a chunk at least every ``chunk_interval`` seconds, and finishes the file
(summary, footer) once its standard input closes (the logger stopping, or
killed) and it has read the JSONL to its end.  It prints the samples written.

Started by :class:`McapFollower` with arguments ``OUT_DIR CHUNK_INTERVAL`` (stdin: a pipe).
"""
from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
from pathlib import Path

from mavguide.telemetry.mcap_log import MCAP_NAME, McapLog
from mavguide.telemetry.rebuild import feed_line

__all__ = ["McapFollower", "follow"]

JSONL_NAME = "telemetry.jsonl"
READ_BLOCK = 1 << 20
IDLE_WAIT = 0.1  # s between looks at an idle JSONL (a chunk is closed at most this late)
NICENESS = 19  # below the deriver: the JSONL, which the MCAP follows, comes first
ENTRY = "import sys; from mavguide.telemetry.mcap_follow import main; sys.exit(main())"


def _child_setup() -> None:
    """Niced; and deaf to a Ctrl-C or SIGTERM sent to the whole process group: it finishes the file
    once its standard input closes, whoever stops the logger."""
    os.nice(NICENESS)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


class McapFollower:
    """The logger's handle on its MCAP writer process."""

    def __init__(self, out: Path, chunk_interval: float):
        import mavguide

        # The child imports this very copy of the package, wherever it came from.
        root = str(Path(mavguide.__file__).resolve().parents[1])
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)}
        self.proc = subprocess.Popen([sys.executable, "-c", ENTRY, str(out), repr(chunk_interval)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env,
                                     preexec_fn=_child_setup)

    def close(self, timeout: float = 600.0) -> int | None:
        """Tell it the JSONL is complete; wait until the MCAP is finished; the samples written."""
        try:  # communicate closes its standard input first
            out, _ = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return None
        text = out.strip().splitlines()
        return int(text[-1]) if self.proc.returncode == 0 and text and text[-1].isdigit() else None


def follow(out: Path, chunk_interval: float, stop_fd: int) -> int:
    """Write the MCAP of ``out``'s JSONL until ``stop_fd`` reaches end of file and the JSONL is read."""
    mcap = McapLog(out / MCAP_NAME, chunk_interval)
    count = 0
    stopping = False
    pending = b""
    try:
        with open(out / JSONL_NAME, "rb") as f:
            while True:
                block = f.read(READ_BLOCK)
                if block:
                    pending += block
                    *lines, pending = pending.split(b"\n")
                    for line in lines:
                        count += feed_line(line, mcap)
                    mcap.flush()
                    continue
                if stopping:
                    return count
                mcap.flush()
                ready, _, _ = select.select([stop_fd], [], [], IDLE_WAIT)
                if ready and not os.read(stop_fd, 4096):
                    stopping = True  # read to the end once more, then finish
    finally:
        mcap.close()


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out, interval = Path(args[0]), float(args[1])
    print(follow(out, interval, sys.stdin.fileno()), flush=True)
    return 0

