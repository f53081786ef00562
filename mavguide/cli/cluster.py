"""``--scheduler`` and ``--workers``: where the Monte Carlo commands run (the Dask executor).

Shared by ``mavguide experiment`` and ``mavguide campaign``: by default an embedded
``LocalCluster`` of ``--workers`` processes (one per core); with ``--scheduler
tcp://HOST:PORT`` the running Dask cluster of that scheduler.
"""
from __future__ import annotations

import argparse
import os
from collections.abc import Callable

__all__ = ["add_scheduler_arguments", "check_scheduler_arguments"]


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
                       help="a running Dask scheduler, tcp://HOST:PORT (started with `dask scheduler`, workers "
                            "with `dask worker ADDRESS`); default: an embedded LocalCluster on this machine")
    group.add_argument("--workers", type=workers_type, default=None,
                       help=f"worker processes of the embedded cluster, at most {max_workers} "
                            f"(default: every core, here {os.cpu_count()})")


def check_scheduler_arguments(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``--workers`` sizes the embedded cluster only: refused beside ``--scheduler``."""
    if args.scheduler is not None and args.workers is not None:
        parser.error("--workers sizes the embedded cluster; with --scheduler the cluster has its own workers")
