"""Clean shutdown of the telemetry processes on SIGINT and SIGTERM."""
from __future__ import annotations

import signal
import threading


def install_stop_handlers(stop: threading.Event) -> None:
    """Make SIGINT and SIGTERM set ``stop``; the process then closes its session and exits.

    The handlers run in the main thread, which must therefore wait with a
    timeout (``stop.wait(0.2)``) rather than in a blocking Zenoh call.
    """
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
