"""A Dask client: on an embedded :class:`~distributed.LocalCluster`, or on a running scheduler."""
from __future__ import annotations

import contextlib
import logging
import os
import re
import signal
import socket
from collections.abc import Iterator

__all__ = ["CONNECT_TIMEOUT", "ExecutorError", "check_address", "open_client", "probe", "worker_count"]

#: Seconds to wait for a scheduler (and, on an embedded cluster, for its workers to start).
CONNECT_TIMEOUT = 10.0

#: The schemes of Dask's communication layer a scheduler address may carry.
SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
_ADDRESS = re.compile(r"^(?:(?P<scheme>[a-z]+)://)?(?P<host>\[[0-9a-fA-F:.]+\]|[A-Za-z0-9_.-]+):(?P<port>\d{1,5})$")


class ExecutorError(Exception):
    """A scheduler that cannot be used (bad address, unreachable): a one-line message."""


def check_address(text: str) -> str:
    """``SCHEME://HOST:PORT`` (``tcp://`` when no scheme is given); :class:`ExecutorError` if malformed."""
    match = _ADDRESS.match(text.strip())
    if match is None or not 1 <= int(match["port"]) <= 65535:
        raise ExecutorError(f"expected a scheduler address tcp://HOST:PORT, got {text!r}")
    scheme = match["scheme"] or "tcp"
    if scheme not in SCHEMES:
        raise ExecutorError(f"unknown scheme {scheme!r} in {text!r} (choose from {', '.join(SCHEMES)})")
    return f"{scheme}://{match['host']}:{int(match['port'])}"


def probe(scheduler: str, timeout: float = CONNECT_TIMEOUT) -> str:
    """The checked address of ``scheduler``, after a TCP connection to it succeeded (before anything is
    written: an unreachable scheduler is an error of the command line); :class:`ExecutorError` if not."""
    address = check_address(scheduler)
    scheme, _, rest = address.partition("://")
    if scheme in ("tcp", "tls", "ws", "wss"):
        host, _, port = rest.rpartition(":")
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
        except OSError as exc:
            reason = exc.strerror or str(exc) or type(exc).__name__
            raise ExecutorError(f"cannot reach the Dask scheduler at {address}: {reason}") from None
    return address


@contextlib.contextmanager
def open_client(scheduler: str | None = None, workers: int | None = None,
                timeout: float = CONNECT_TIMEOUT) -> Iterator:
    """A :class:`distributed.Client`, closed (with its embedded cluster) on exit.

    ``scheduler`` None starts a :class:`~distributed.LocalCluster` of ``workers``
    single-threaded worker processes (default: one per core) on loopback, without
    a dashboard; otherwise the client connects to that scheduler (``workers`` is
    then the cluster's business). Raises :class:`ExecutorError` when the scheduler
    cannot be reached within ``timeout`` seconds.
    """
    from distributed import Client, LocalCluster

    if scheduler is not None:
        address = check_address(scheduler)
        try:
            client = Client(address, timeout=timeout)
        except (OSError, TimeoutError) as exc:
            raise ExecutorError(f"cannot reach the Dask scheduler at {address}: "
                                f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
        with client:
            yield client
        return
    # One numeric thread per worker: the workers already fill the cores, and oversubscription
    # would distort the measured compute times.
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None, silence_logs=logging.CRITICAL)
    try:
        with Client(cluster, timeout=timeout) as client:
            client.run(_ignore_interrupt)
            yield client
    finally:
        cluster.close()


def _ignore_interrupt() -> None:
    # Ctrl-C reaches the whole process group: the embedded workers leave it to this
    # process, which cancels the runs and closes them, instead of printing tracebacks.
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the worker's main thread: it keeps the default
        pass


def worker_count(client) -> int:
    """Tasks the cluster runs at once now (its worker threads; at least 1)."""
    return max(1, sum(client.nthreads().values()))
