"""The embedded cluster: a scheduler and single-threaded worker processes on loopback, for this process only.

Every connection (client, scheduler, nannies, workers) is mutual TLS with a
credential made for the cluster and held in memory (:meth:`distributed.Security.temporary`):
a process without it, of this user or another, cannot complete a handshake, so it
can neither submit work nor read results. The scheduler and the workers start no
HTTP server (Dask starts one even without a dashboard, on port 8787 for the
scheduler): the only listening sockets are the TLS ones.
"""
from __future__ import annotations

import logging

from distributed import Nanny, Scheduler, Security, SpecCluster, Worker

__all__ = ["QuietScheduler", "QuietWorker", "embedded_cluster"]

HOST = "127.0.0.1"


class _NoHttp:
    """A Dask server without its HTTP routes (dashboard, /info, /json, /metrics, /health)."""

    def start_http_server(self, routes, dashboard_address, default_port=0, ssl_options=None) -> None:
        pass


class QuietScheduler(_NoHttp, Scheduler):
    """A scheduler that listens on its TLS comm port only."""


class QuietWorker(_NoHttp, Worker):
    """A worker that listens on its TLS comm port only."""


def embedded_cluster(workers: int) -> SpecCluster:
    """A started cluster of ``workers`` nanny-supervised worker processes of one thread each.

    Each worker gets an equal share of the machine's memory (as ``LocalCluster`` gives).
    """
    security = Security.temporary()
    common = {"host": HOST, "protocol": "tls://", "security": security}
    scheduler = {"cls": QuietScheduler, "options": {**common, "port": 0, "dashboard": False,
                                                    "dashboard_address": None}}
    worker = {"cls": Nanny, "options": {**common, "worker_class": QuietWorker, "nthreads": 1,
                                        "memory_limit": 1.0 / workers, "dashboard": False,
                                        "silence_logs": logging.CRITICAL}}
    return SpecCluster(workers={i: worker for i in range(workers)}, scheduler=scheduler, worker=worker,
                       security=security, silence_logs=logging.CRITICAL)
