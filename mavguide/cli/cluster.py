"""``--scheduler``, its TLS files and ``--workers``: where the Monte Carlo commands run (the Dask executor).

Shared by ``mavguide experiment`` and ``mavguide campaign``: by default an embedded
cluster of ``--workers`` processes (one per core, mutual TLS with a throw-away
credential); with ``--scheduler tls://HOST:PORT`` and the TLS files the running
Dask cluster of that scheduler. A plain ``tcp://`` scheduler off loopback needs
``--insecure``.
"""
from __future__ import annotations

import argparse
import os
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from mavguide.executor import Remote

__all__ = ["add_scheduler_arguments", "check_scheduler_arguments"]

TLS_FLAGS = ("--tls-ca-file", "--tls-cert", "--tls-key")


def _address(text: str) -> str:
    from mavguide.executor import ExecutorError, check_address

    try:
        return check_address(text)
    except ExecutorError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_scheduler_arguments(parser: argparse.ArgumentParser, workers_type: Callable[[str], int],
                            max_workers: int) -> None:
    group = parser.add_argument_group("where it runs (Dask distributed)")
    group.add_argument("--scheduler", type=_address, default=None, metavar="ADDRESS",
                       help="a running Dask scheduler, tls://HOST:PORT with the TLS files below, or tcp://HOST:PORT "
                            "on loopback (started with `dask scheduler`, workers with `dask worker ADDRESS`); "
                            "default: an embedded cluster on this machine (mutual TLS, a credential of its own)")
    group.add_argument("--tls-ca-file", default=None, metavar="FILE",
                       help="the CA certificate the scheduler's certificate is signed by (as `dask scheduler "
                            "--tls-ca-file`; default: Dask's distributed.comm.tls.ca-file)")
    group.add_argument("--tls-cert", default=None, metavar="FILE",
                       help="this client's certificate, signed by that CA (default: Dask's "
                            "distributed.comm.tls.client.cert)")
    group.add_argument("--tls-key", default=None, metavar="FILE",
                       help="this client's private key (default: Dask's distributed.comm.tls.client.key, "
                            "or the key in --tls-cert)")
    group.add_argument("--insecure", action="store_true",
                       help="allow a plain tcp:// scheduler off loopback (its traffic is readable and whoever "
                            "reaches it runs code on its workers)")
    group.add_argument("--workers", type=workers_type, default=None,
                       help=f"worker processes of the embedded cluster, at most {max_workers} "
                            f"(default: every core, here {os.cpu_count()})")


def check_scheduler_arguments(parser: argparse.ArgumentParser, args: argparse.Namespace) -> Remote | None:
    """The scheduler of the command line (None: the embedded cluster), checked before anything is sent to it.

    ``--workers`` sizes the embedded cluster only; the TLS files and ``--insecure`` go with ``--scheduler``.
    """
    from mavguide.executor import ExecutorError, TlsFiles, remote

    files = (args.tls_ca_file, args.tls_cert, args.tls_key)
    if args.scheduler is None:
        if any(f is not None for f in files) or args.insecure:
            parser.error(f"{', '.join(TLS_FLAGS)} and --insecure go with --scheduler")
        return None
    if args.workers is not None:
        parser.error("--workers sizes the embedded cluster; with --scheduler the cluster has its own workers")
    tls = TlsFiles(*files) if any(f is not None for f in files) else None
    try:
        return remote(args.scheduler, tls, args.insecure)
    except ExecutorError as exc:
        parser.error(str(exc))
