"""Tasks on a Dask cluster, a bounded number in flight, their results as they end."""
from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any, TypeVar

__all__ = ["Lost", "run_stream"]

T = TypeVar("T")


@dataclass(frozen=True)
class Lost:
    """A task the cluster gave up on: every worker that ran it died (Dask's ``KilledWorker``)."""

    message: str


def run_stream(client, fn: Callable[[T], Any], items: Iterable[T], in_flight: int) -> Iterator[tuple[T, Any]]:
    """Run ``fn(item)`` for every item; yield ``(item, result)`` in the order they finish.

    At most ``in_flight`` tasks are queued at once, so a campaign of a million
    runs does not hold a million futures. A worker that dies takes only its
    task with it: the scheduler runs that task again on another worker (up to
    ``distributed.scheduler.allowed-failures`` times, then the result is a
    :class:`Lost`). Each item is yielded once. On exit (done, an exception,
    Ctrl-C) the tasks still queued are cancelled.
    """
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    queue = iter(items)
    pending: dict[str, tuple[Any, T]] = {}  # future key -> (future, item)
    finished = as_completed()

    def top_up() -> None:
        while len(pending) < in_flight:
            item = next(queue, _END)
            if item is _END:
                return
            future = client.submit(fn, item, pure=False)
            pending[future.key] = (future, item)
            finished.add(future)

    try:
        top_up()
        for future in finished:
            _, item = pending.pop(future.key)
            try:
                result = future.result()
            except KilledWorker as exc:
                result = Lost(f"the workers running it died ({exc})")
            yield item, result
            top_up()
    finally:
        futures = [future for future, _ in pending.values()]
        if futures:
            client.cancel(futures)


_END: Any = object()
