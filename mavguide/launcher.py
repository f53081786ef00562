"""The one launcher of child processes: their environment, free ports, start with log capture, stop.

Every process this code starts (the demo's logger, plant and node; a campaign landing's plant,
node and logger; the warm pairs; the tests' plants) goes through :func:`start`, which runs it in
:func:`child_env` (this code's import root first on ``PYTHONPATH``, so the child runs the very code
of this process, installed or a checkout, from any folder; unbuffered output) and sends its
output to files, so a chatty child can never block on a full pipe. :func:`stop` ends processes:
a signal, a shared deadline, then SIGKILL.
"""
from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO

__all__ = ["IMPORT_ROOT", "Output", "child_env", "free_port", "free_udp_port", "mavguide_command", "start", "stop"]

#: Where mavguide and plant_sim are importable from (site-packages when installed, else the checkout).
IMPORT_ROOT = Path(__file__).resolve().parent.parent

PR_SET_PDEATHSIG = 1  # linux/prctl.h

#: Where a child's stdout or stderr goes: a file (written anew), a subprocess constant
#: (``subprocess.PIPE``, ``subprocess.DEVNULL``, ``subprocess.STDOUT``) or None (this process's own).
Output = Path | int | None


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port (UDP by default) that was free a moment ago on 127.0.0.1."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_udp_port() -> int:
    return free_port(socket.SOCK_DGRAM)


def child_env() -> dict[str, str]:
    """The caller's environment for a child process: :data:`IMPORT_ROOT` first on the path, unbuffered output."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(IMPORT_ROOT), env.get("PYTHONPATH")]))
    env["PYTHONUNBUFFERED"] = "1"
    return env


def mavguide_command(*args: str) -> list[str]:
    """``python -m mavguide ARGS`` on this interpreter."""
    return [sys.executable, "-m", "mavguide", *args]


def _die_with(parent: int) -> Callable[[], None]:
    """The child's first act: be killed when the thread that started it ends (Linux's
    ``PR_SET_PDEATHSIG``), and exit now if that parent has already gone."""
    prctl = ctypes.CDLL(None, use_errno=True).prctl

    def arm() -> None:
        prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() != parent:
            os._exit(1)
    return arm


def start(argv: Sequence[str], *, stdout: Output = subprocess.DEVNULL, stderr: Output = subprocess.DEVNULL,
          stdin: int | None = None, cwd: Path | None = None, new_session: bool = False,
          text: bool = False, die_with_parent: bool = False) -> subprocess.Popen:
    """Start ``argv`` in :func:`child_env`; a :class:`~pathlib.Path` output is a log file written anew.

    ``new_session``: the child does not get the terminal's Ctrl-C (the caller stops it in its own order).
    ``die_with_parent``: the child is killed (SIGKILL) when the thread that started it ends, however this
    process ends (a SIGKILL, a crash): a child in a session of its own is otherwise left running.
    """
    files: list[IO[bytes]] = []

    def target(output: Output) -> IO[bytes] | int | None:
        if isinstance(output, Path):
            files.append(output.open("wb"))
            return files[-1]
        return output

    try:
        return subprocess.Popen(list(argv), stdin=stdin, stdout=target(stdout), stderr=target(stderr),
                                env=child_env(), cwd=cwd, start_new_session=new_session, text=text,
                                preexec_fn=_die_with(os.getpid()) if die_with_parent else None)
    finally:
        for file in files:  # the child holds its own copies
            file.close()


def stop(*procs: subprocess.Popen, signum: int = signal.SIGTERM, timeout: float = 5.0) -> bool:
    """Send ``signum`` to the running ``procs``, wait for all until ``timeout``, kill the rest.

    True if every process ended by itself, False if one had to be killed.
    """
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signum)
    deadline = time.monotonic() + timeout
    ended = True
    for proc in procs:
        try:
            proc.wait(timeout=max(deadline - time.monotonic(), 0.0))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            ended = False
    return ended
