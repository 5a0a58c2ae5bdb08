"""Work one step ahead of the caller on a helper thread."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

A = TypeVar("A")
B = TypeVar("B")

#: Items :func:`ahead` works on before the caller has taken the first of them.
DEPTH = 4


def ahead(items: Iterable[A], fn: Callable[[A], B], depth: int = DEPTH) -> Iterator[B]:
    """``fn(item)`` for each item of ``items``, in order, computed on one helper thread
    while this thread takes the next items (at most ``depth`` waiting).

    Pays where ``fn`` spends its time outside the GIL (an image codec) and taking an
    item is work too (reading and decompressing a log). ``fn`` runs on the helper
    thread for one item after another, in order, so what it records (counters, lists)
    comes out as if it ran here. An exception from ``fn`` is raised here when its item
    is reached; one from ``items`` at once. Closing the iterator early drops the
    waiting work (the running item finishes).
    """
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="logscan-ahead")
    waiting: deque[Future[B]] = deque()
    try:
        for item in items:
            waiting.append(pool.submit(fn, item))
            if len(waiting) > depth:
                yield waiting.popleft().result()
        while waiting:
            yield waiting.popleft().result()
    finally:
        for fut in waiting:
            fut.cancel()
        pool.shutdown(wait=True)


__all__ = ["DEPTH", "ahead"]
