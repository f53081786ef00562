"""Waiting on a real listener: until a TCP port on loopback accepts connections."""
from __future__ import annotations

import socket
import subprocess
import time

__all__ = ["wait_listening"]


def wait_listening(port: int, timeout: float = 30.0, process: subprocess.Popen | None = None) -> None:
    """Until something accepts TCP connections on ``127.0.0.1:port``; AssertionError after ``timeout``
    s, or at once when ``process`` (the one meant to listen) has exited."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            return
        except OSError:
            if process is not None and process.poll() is not None:
                raise AssertionError(f"the process meant to listen on {port} exited ({process.returncode})") from None
            if time.monotonic() > deadline:
                raise AssertionError(f"nothing listens on {port} after {timeout:g} s") from None
            time.sleep(0.05)
