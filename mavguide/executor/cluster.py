"""A Dask client: on an embedded cluster (:mod:`~mavguide.executor.embedded`), or on a running scheduler."""
from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import os
import re
import signal
import socket
import ssl
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from distributed import Security

__all__ = ["CONNECT_TIMEOUT", "ExecutorError", "Remote", "TlsFiles", "check_address", "open_client", "probe",
           "remote", "worker_count"]

#: Seconds to wait for a scheduler's answer (and, on an embedded cluster, for its workers to start).
CONNECT_TIMEOUT = 10.0

#: The schemes of Dask's communication layer a scheduler address may carry; the encrypted ones.
SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
ENCRYPTED = ("tls", "wss")
_ADDRESS = re.compile(r"^(?:(?P<scheme>[a-z]+)://)?(?P<host>\[[0-9a-fA-F:.]+\]|[A-Za-z0-9_.-]+):(?P<port>\d{1,5})$")


class ExecutorError(Exception):
    """A scheduler that cannot be used (bad address, unreachable, not Dask): a one-line message."""


@dataclass(frozen=True)
class TlsFiles:
    """The client's credential for a ``tls://`` scheduler, as ``dask scheduler --tls-*`` names them.

    A file left None is taken from Dask's configuration (``distributed.comm.tls.ca-file``,
    ``distributed.comm.tls.client.cert``, ``distributed.comm.tls.client.key``).
    """

    ca_file: str | None = None
    cert: str | None = None
    key: str | None = None  # None: the key is in the certificate file


@dataclass(frozen=True)
class Remote:
    """A running scheduler: its checked address and, for ``tls://`` and ``wss://``, the client's credential."""

    address: str
    tls: TlsFiles | None = None

    def security(self) -> Security:
        from distributed import Security

        if self.tls is None:
            return Security(require_encryption=False)
        return Security(require_encryption=True, tls_ca_file=self.tls.ca_file, tls_client_cert=self.tls.cert,
                        tls_client_key=self.tls.key)


def check_address(text: str) -> str:
    """``SCHEME://HOST:PORT`` (``tcp://`` when no scheme is given); :class:`ExecutorError` if malformed."""
    match = _ADDRESS.match(text.strip())
    if match is None or not 1 <= int(match["port"]) <= 65535:
        raise ExecutorError(f"expected a scheduler address tcp://HOST:PORT or tls://HOST:PORT, got {text!r}")
    scheme = match["scheme"] or "tcp"
    if scheme not in SCHEMES:
        raise ExecutorError(f"unknown scheme {scheme!r} in {text!r} (choose from {', '.join(SCHEMES)})")
    return f"{scheme}://{match['host']}:{int(match['port'])}"


def _on_loopback(host: str) -> bool:
    """Whether ``host`` names this machine's loopback without a name lookup (an address, or ``localhost``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def remote(text: str, tls: TlsFiles | None = None, insecure: bool = False) -> Remote:
    """The scheduler at ``text``, checked before anything is sent to it; :class:`ExecutorError` if refused.

    An encrypted scheme needs a credential (``tls`` or Dask's configuration), which
    is loaded here. A plain scheme off loopback is refused unless ``insecure``: its
    traffic is readable and anyone who reaches the port runs code on the workers.
    """
    address = check_address(text)
    scheme, _, rest = address.partition("://")
    if scheme not in ENCRYPTED:
        if tls is not None:
            raise ExecutorError(f"--tls-ca-file, --tls-cert and --tls-key are for a tls:// scheduler, not {address}")
        if not insecure and not _on_loopback(rest.rpartition(":")[0]):
            raise ExecutorError(f"{address} is plain TCP off loopback: anyone who reaches it can run code on its "
                                "workers; use tls:// with --tls-ca-file/--tls-cert/--tls-key, or --insecure")
        return Remote(address)
    files = _with_config(tls or TlsFiles())
    if not files.ca_file or not files.cert:
        raise ExecutorError(f"{address} needs --tls-ca-file and --tls-cert (or distributed.comm.tls.ca-file "
                            "and distributed.comm.tls.client.cert in Dask's configuration)")
    target = Remote(address, files)
    try:
        target.security().get_connection_args("client")  # reads and checks the files
    except (OSError, ssl.SSLError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        raise ExecutorError(f"the TLS files for {address} cannot be used: {reason}") from None
    return target


def _with_config(tls: TlsFiles) -> TlsFiles:
    """``tls`` with each file it leaves None taken from Dask's configuration."""
    import dask.config

    def pick(given: str | None, key: str) -> str | None:
        return given if given is not None else dask.config.get(f"distributed.comm.tls.{key}", None)

    return TlsFiles(pick(tls.ca_file, "ca-file"), pick(tls.cert, "client.cert"), pick(tls.key, "client.key"))


def probe(scheduler: Remote, timeout: float = CONNECT_TIMEOUT) -> Remote:
    """``scheduler``, after it answered as a Dask scheduler within ``timeout`` seconds; :class:`ExecutorError`
    if not (refused, silent, not Dask, a TLS handshake that fails), before anything is written."""
    address = scheduler.address
    security = scheduler.security()  # imports Dask: before the clock starts
    deadline = time.monotonic() + timeout
    scheme, _, rest = address.partition("://")
    if scheme in ("tcp", "tls", "ws", "wss"):
        host, _, port = rest.rpartition(":")
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
        except OSError as exc:
            reason = exc.strerror or str(exc) or type(exc).__name__
            raise ExecutorError(f"cannot reach the Dask scheduler at {address}: {reason}") from None
    left = max(0.1, deadline - time.monotonic())
    try:
        reply = asyncio.run(asyncio.wait_for(_identity(address, security, left), left))
    except TimeoutError:
        raise ExecutorError(f"no answer from a Dask scheduler at {address} within {timeout:g} s "
                            "(is that port a Dask scheduler's?)") from None
    except Exception as exc:  # whatever the peer sent broke Dask's protocol, or the TLS handshake failed
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ExecutorError(f"{address} is not a Dask scheduler this client can use: {reason}") from None
    if not isinstance(reply, dict) or "workers" not in reply:  # a scheduler's identity lists its workers
        what = reply.get("type") if isinstance(reply, dict) else None
        raise ExecutorError(f"{address} is not a Dask scheduler" + (f" (a Dask {what})" if what else ""))
    return scheduler


async def _identity(address: str, security: Security, timeout: float) -> object:
    """The answer of the server at ``address`` to Dask's ``identity`` request."""
    from distributed.comm import connect

    comm = await connect(address, timeout=timeout, **security.get_connection_args("client"))
    try:
        await comm.write({"op": "identity", "reply": True})
        return await comm.read()
    finally:
        comm.abort()


@contextlib.contextmanager
def open_client(scheduler: Remote | None = None, workers: int | None = None,
                timeout: float = CONNECT_TIMEOUT) -> Iterator:
    """A :class:`distributed.Client`, closed (with its embedded cluster) on exit.

    ``scheduler`` None starts the embedded cluster (:func:`~mavguide.executor.embedded.embedded_cluster`)
    of ``workers`` single-threaded worker processes (default: one per core) on
    loopback, mutual TLS with a credential of its own, no HTTP server; otherwise the
    client connects to that scheduler (``workers`` is then the cluster's business).
    Raises :class:`ExecutorError` when the scheduler cannot be reached within ``timeout`` seconds, or the
    embedded cluster does not start or answer within it.
    """
    from distributed import Client

    if scheduler is not None:
        try:
            client = Client(scheduler.address, timeout=timeout, security=scheduler.security())
        except (OSError, TimeoutError) as exc:
            raise ExecutorError(f"cannot reach the Dask scheduler at {scheduler.address}: {_first_line(exc)}") from None
        with client:
            yield client
        return
    from mavguide.executor.embedded import embedded_cluster

    # One numeric thread per worker: the workers already fill the cores, and oversubscription
    # would distort the measured compute times.
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    n = workers or os.cpu_count() or 1
    try:
        cluster = embedded_cluster(n)
    except (OSError, TimeoutError) as exc:  # a worker that did not start (a loaded machine)
        raise ExecutorError(f"the embedded cluster of {n} worker(s) did not start: {_first_line(exc)}") from None
    try:
        try:
            client = Client(cluster, timeout=timeout)
            client.run(_ignore_interrupt)
        except (OSError, TimeoutError) as exc:
            raise ExecutorError(f"the embedded cluster of {n} worker(s) did not answer within {timeout:g} s "
                                f"(a loaded machine?): {_first_line(exc)}") from None
        with client:
            yield client
    finally:
        cluster.close()


def _first_line(exc: BaseException) -> str:
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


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
