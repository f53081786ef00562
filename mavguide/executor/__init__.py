"""The one executor of the project's Monte Carlo work: Dask distributed.

An embedded cluster (one single-threaded worker process per core, mutual TLS with
a credential of its own, :mod:`~mavguide.executor.embedded`) by default, or any
running Dask scheduler (``dask scheduler`` / ``dask worker``, dask-jobqueue,
dask-kubernetes) by its address and TLS files; the same tasks run unchanged on
either. ``mavguide experiment`` and ``mavguide campaign`` both run on it.

- :mod:`~mavguide.executor.cluster`: :func:`open_client`, :func:`remote` (a scheduler's address and credential
  checked), :func:`probe`;
- :mod:`~mavguide.executor.embedded`: the embedded cluster;
- :mod:`~mavguide.executor.stream`: :func:`run_stream`, tasks in flight and their results as they end;
- :mod:`~mavguide.executor.progress`: the progress bar with the time left.
"""
from mavguide.executor.cluster import (
    CONNECT_TIMEOUT,
    ExecutorError,
    Remote,
    TlsFiles,
    check_address,
    open_client,
    probe,
    remote,
    worker_count,
)
from mavguide.executor.progress import Progress, clock
from mavguide.executor.stream import Lost, run_stream

__all__ = ["CONNECT_TIMEOUT", "ExecutorError", "Lost", "Progress", "Remote", "TlsFiles", "check_address", "clock",
           "open_client", "probe", "remote", "run_stream", "worker_count"]
