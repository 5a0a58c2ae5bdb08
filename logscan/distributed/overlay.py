"""Copy-on-write cache for workers: read the run's cache, write into a shard.

A worker never writes the run's SQLite file. It reads through an
:class:`OverlayCache` whose misses fall through to a read-only *base* (the
file itself opened with ``mode=ro`` when the worker shares the driver's disk,
or a cache-server actor elsewhere), and whose writes land in memory. The task
returns :meth:`OverlayCache.shard` and the driver merges it with
:func:`merge_shards`. Keys are content addresses and the merge is ``INSERT OR
REPLACE``, so merging the shard of a retried task twice, or merging two shards
that computed the same value, changes nothing: no duplicates, nothing lost.
"""

from __future__ import annotations

import sqlite3
import threading
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Protocol

from logscan.cache import Cache
from logscan.errors import CacheError

#: One cache entry as it travels from a worker to the driver.
Entry = tuple[str, str, bytes]


class CacheReader(Protocol):
    """A read-only view of a cache: ``get`` returns the value or ``None``."""

    def get(self, namespace: str, key: str) -> bytes | None: ...


class SqliteReader:
    """Reads a logscan cache file read-only (``file:...?mode=ro``), one connection per thread.

    Safe beside a driver that writes the same file on the *same machine* (WAL
    readers see every committed transaction); SQLite WAL does not work over a
    network filesystem, which is why remote workers use the cache-server actor.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise CacheError(
                f"{str(self.path)!r}: cache file not found for a read-only worker view"
            )
        self._local = threading.local()

    def _conn(self) -> sqlite3.Connection:
        conn: sqlite3.Connection | None = getattr(self._local, "conn", None)
        if conn is None:
            uri = f"{self.path.resolve().as_uri()}?mode=ro"
            try:
                conn = sqlite3.connect(uri, uri=True, timeout=60.0, isolation_level=None)
            except sqlite3.DatabaseError as err:
                raise CacheError(f"{str(self.path)!r}: cannot open cache read-only: {err}") from err
            self._local.conn = conn
        return conn

    def get(self, namespace: str, key: str) -> bytes | None:
        try:
            row = (
                self._conn()
                .execute("SELECT value FROM entries WHERE namespace=? AND key=?", (namespace, key))
                .fetchone()
            )
        except sqlite3.DatabaseError as err:
            raise CacheError(f"{str(self.path)!r}: read-only cache query failed: {err}") from err
        return bytes(row[0]) if row else None

    def close(self) -> None:
        conn = getattr(self._local, "conn", None)
        if conn is not None:
            conn.close()
            self._local.conn = None

    def __getstate__(self) -> dict[str, Any]:
        return {"path": self.path}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.path = state["path"]
        self._local = threading.local()


class CacheViewReader:
    """A :class:`CacheReader` over a live :class:`Cache` (what the cache-server actor serves)."""

    def __init__(self, cache: Cache) -> None:
        self.cache = cache

    def get(self, namespace: str, key: str) -> bytes | None:
        return self.cache.get(namespace, key)


class OverlayCache(Cache):
    """An in-memory cache layered over a read-only base; new entries form the shard.

    Hits and misses are counted like :class:`Cache` counts them (a hit in the
    base is a hit), so a worker's summary reads like a local scan's.
    """

    def __init__(self, base: CacheReader | None) -> None:
        super().__init__(None)
        self.base = base
        self.base_hits = 0

    def get(self, namespace: str, key: str) -> bytes | None:
        assert self._memory is not None
        with self._lock:
            value = self._memory.get((namespace, key))
        if value is None and self.base is not None:
            value = self.base.get(namespace, key)
            if value is not None:
                self.base_hits += 1
        (self.hits if value is not None else self.misses)[namespace] += 1
        return value

    def shard(self) -> list[Entry]:
        """Every entry written through this overlay, sorted (deterministic transfer)."""
        assert self._memory is not None
        with self._lock:
            return sorted((ns, key, value) for (ns, key), value in self._memory.items())

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        state["base"] = self.base
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__(state)
        self.base = state.get("base")
        self.base_hits = 0


def merge_shards(cache: Cache, shards: Iterable[Iterable[Entry]]) -> int:
    """Store every entry of ``shards`` in ``cache`` (one transaction per namespace).

    Returns the number of entries written. Idempotent: entries are content
    addressed, so re-merging a shard (a retried task) adds nothing new.
    """
    by_ns: dict[str, dict[str, bytes]] = defaultdict(dict)
    for shard in shards:
        for ns, key, value in shard:
            by_ns[ns][key] = value
    for ns in sorted(by_ns):
        cache.put_many(ns, sorted(by_ns[ns].items()))
    return sum(len(v) for v in by_ns.values())


__all__ = [
    "CacheReader",
    "CacheViewReader",
    "Entry",
    "OverlayCache",
    "SqliteReader",
    "merge_shards",
]
