"""Content-addressed result store shared by every stage (SQLite in WAL mode).

Every value is stored under ``(namespace, key)`` where ``key`` is a hash of
everything the value was computed from (see :func:`make_key`). A changed input
or setting therefore gives a new key and never a stale answer; an unchanged one
is never recomputed. Writes are single SQLite transactions, so a process killed
mid-scan leaves every entry either fully written or absent, and the next scan
resumes from what is there. Several processes may share one file (WAL + busy
timeout). Only successful results are ever stored: callers must not ``put``
errors.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
import threading
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from logscan.errors import CacheError

#: Bump when the layout or meaning of any cached value changes.
CACHE_SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS entries (
    namespace TEXT NOT NULL,
    key TEXT NOT NULL,
    value BLOB NOT NULL,
    created REAL NOT NULL,
    PRIMARY KEY (namespace, key)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS meta (name TEXT PRIMARY KEY, value TEXT NOT NULL);
"""


def make_key(*parts: Any) -> str:
    """Hash ``parts`` (JSON-serialisable) together with the cache schema version."""
    blob = json.dumps(
        [CACHE_SCHEMA_VERSION, *parts], sort_keys=True, separators=(",", ":"), default=str
    )
    return hashlib.sha256(blob.encode()).hexdigest()


@dataclass(frozen=True, slots=True)
class NamespaceStats:
    namespace: str
    entries: int
    bytes: int


class Cache:
    """A SQLite-backed key/value store; one connection per thread.

    ``Cache(None)`` keeps everything in memory (tests, ``--no-cache``).
    ``hits`` / ``misses`` count lookups per namespace for the scan summary.
    """

    def __init__(self, path: Path | str | None) -> None:
        self.path = Path(path) if path is not None else None
        self._local = threading.local()
        self._lock = threading.Lock()
        self._memory: dict[tuple[str, str], bytes] | None = {} if self.path is None else None
        self.hits: Counter[str] = Counter()
        self.misses: Counter[str] = Counter()
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._connect()

    # -- connection ---------------------------------------------------------
    def _connect(self) -> sqlite3.Connection:
        conn: sqlite3.Connection | None = getattr(self._local, "conn", None)
        if conn is not None:
            return conn
        assert self.path is not None
        try:
            conn = sqlite3.connect(self.path, timeout=60.0, isolation_level=None)
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=NORMAL")
            conn.executescript(_SCHEMA)
        except sqlite3.DatabaseError as err:
            raise CacheError(f"{str(self.path)!r}: cannot open cache: {err}") from err
        self._local.conn = conn
        return conn

    def close(self) -> None:
        conn = getattr(self._local, "conn", None)
        if conn is not None:
            conn.close()
            self._local.conn = None

    def __enter__(self) -> Cache:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __getstate__(self) -> dict[str, Any]:
        # Picklable for process pools / Ray workers: each process reconnects.
        return {"path": self.path, "memory": self._memory}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.path = state["path"]
        self._local = threading.local()
        self._lock = threading.Lock()
        self._memory = state["memory"]
        self.hits = Counter()
        self.misses = Counter()

    # -- bytes --------------------------------------------------------------
    def get(self, namespace: str, key: str) -> bytes | None:
        if self._memory is not None:
            value = self._memory.get((namespace, key))
        else:
            row = self._execute(
                "SELECT value FROM entries WHERE namespace=? AND key=?", (namespace, key)
            ).fetchone()
            value = bytes(row[0]) if row else None
        (self.hits if value is not None else self.misses)[namespace] += 1
        return value

    def put(self, namespace: str, key: str, value: bytes) -> None:
        if self._memory is not None:
            with self._lock:
                self._memory[(namespace, key)] = value
            return
        self._execute(
            "INSERT OR REPLACE INTO entries (namespace, key, value, created) VALUES (?,?,?,?)",
            (namespace, key, value, time.time()),
        )

    def put_many(
        self, namespace: str, items: Iterator[tuple[str, bytes]] | list[tuple[str, bytes]]
    ) -> None:
        """Store several entries in one transaction."""
        rows = list(items)
        if self._memory is not None:
            with self._lock:
                for key, value in rows:
                    self._memory[(namespace, key)] = value
            return
        now = time.time()
        with self._transaction() as conn:
            conn.executemany(
                "INSERT OR REPLACE INTO entries (namespace, key, value, created) VALUES (?,?,?,?)",
                [(namespace, k, v, now) for k, v in rows],
            )

    # -- JSON ---------------------------------------------------------------
    def get_json(self, namespace: str, key: str) -> Any | None:
        raw = self.get(namespace, key)
        return None if raw is None else json.loads(raw)

    def put_json(self, namespace: str, key: str, value: Any) -> None:
        self.put(namespace, key, json.dumps(value, separators=(",", ":")).encode())

    # -- maintenance --------------------------------------------------------
    def stats(self) -> list[NamespaceStats]:
        if self._memory is not None:
            agg: dict[str, list[int]] = {}
            for (ns, _), v in self._memory.items():
                a = agg.setdefault(ns, [0, 0])
                a[0] += 1
                a[1] += len(v)
            return [NamespaceStats(ns, n, b) for ns, (n, b) in sorted(agg.items())]
        rows = self._execute(
            "SELECT namespace, COUNT(*), SUM(LENGTH(value)) FROM entries GROUP BY namespace ORDER BY namespace"
        ).fetchall()
        return [NamespaceStats(ns, int(n), int(b or 0)) for ns, n, b in rows]

    def clear(self, namespace: str | None = None) -> int:
        """Delete every entry (of ``namespace`` if given); return how many."""
        if self._memory is not None:
            with self._lock:
                keys = [k for k in self._memory if namespace is None or k[0] == namespace]
                for k in keys:
                    del self._memory[k]
            return len(keys)
        if namespace is None:
            cur = self._execute("DELETE FROM entries")
        else:
            cur = self._execute("DELETE FROM entries WHERE namespace=?", (namespace,))
        self._execute("PRAGMA wal_checkpoint(TRUNCATE)")
        return int(cur.rowcount)

    # -- internals ----------------------------------------------------------
    def _execute(self, sql: str, params: tuple[Any, ...] = ()) -> sqlite3.Cursor:
        try:
            return self._connect().execute(sql, params)
        except sqlite3.DatabaseError as err:
            raise CacheError(f"{str(self.path)!r}: cache query failed: {err}") from err

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        conn = self._connect()
        try:
            conn.execute("BEGIN IMMEDIATE")
            yield conn
            conn.execute("COMMIT")
        except sqlite3.DatabaseError as err:
            conn.execute("ROLLBACK")
            raise CacheError(f"{str(self.path)!r}: cache write failed: {err}") from err
        except BaseException:
            conn.execute("ROLLBACK")
            raise


__all__ = ["CACHE_SCHEMA_VERSION", "Cache", "NamespaceStats", "make_key"]
