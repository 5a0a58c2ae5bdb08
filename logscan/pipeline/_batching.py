"""Batches of a stream, and giving freed memory back to the OS after each batch."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from itertools import islice
from typing import Any, TypeVar

T = TypeVar("T")


def _libc_trim() -> Callable[[], Any] | None:
    """glibc's ``malloc_trim``, where there is one.

    torch's CPU kernels allocate and free large, differently sized buffers per
    batch; glibc keeps the freed memory in its arenas, so without a trim a scan's
    RSS grew with log length (564 -> 1954 MiB for a log 10x as long) although
    nothing was retained. Trimming after each batch keeps it flat.
    """
    try:
        import ctypes

        trim = ctypes.CDLL("libc.so.6").malloc_trim
    except (OSError, AttributeError):
        return None
    return lambda: trim(0)


TRIM = _libc_trim()


def batched(items: Iterable[T], n: int) -> Iterator[list[T]]:
    it = iter(items)
    while batch := list(islice(it, n)):
        yield batch


__all__ = ["TRIM", "batched"]
