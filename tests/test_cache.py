"""The content-addressed SQLite cache: WAL, persistence, namespaces, threads, pickling."""

from __future__ import annotations

import pickle
import sqlite3
import threading

import pytest

from logscan.cache import CACHE_SCHEMA_VERSION, Cache, make_key
from logscan.errors import CacheError


def test_make_key_depends_on_every_part_and_the_schema_version() -> None:
    k = make_key("llm", "model", {"t": 0.0, "n": 1})
    assert k == make_key("llm", "model", {"n": 1, "t": 0.0})  # dict order does not matter
    assert k != make_key("llm", "model", {"t": 0.1, "n": 1})
    assert k != make_key("llm", "other", {"t": 0.0, "n": 1})
    assert len(k) == 64 and isinstance(CACHE_SCHEMA_VERSION, int)


def test_sqlite_cache_persists_in_wal_mode(tmp_path) -> None:
    path = tmp_path / "sub" / "cache.sqlite"
    with Cache(path) as c:
        c.put("a", "k1", b"v1")
        c.put_json("b", "k2", {"x": [1, 2]})
        c.put_many("a", [("k3", b"v3"), ("k4", b"v4")])
    assert sqlite3.connect(path).execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    with Cache(path) as c:
        assert c.get("a", "k1") == b"v1" and c.get_json("b", "k2") == {"x": [1, 2]}
        assert c.get("a", "missing") is None and c.get("b", "k1") is None
        assert c.hits["a"] == 1 and c.misses["a"] == 1 and c.misses["b"] == 1
        assert [(s.namespace, s.entries) for s in c.stats()] == [("a", 3), ("b", 1)]
        assert c.clear("a") == 3
        assert [(s.namespace, s.entries) for s in c.stats()] == [("b", 1)]
        assert c.clear() == 1 and c.stats() == []


def test_memory_cache_has_the_same_behaviour() -> None:
    c = Cache(None)
    c.put_json("n", "k", {"v": 1})
    assert c.get_json("n", "k") == {"v": 1}
    assert [(s.namespace, s.entries, s.bytes) for s in c.stats()] == [("n", 1, 7)]
    assert c.clear("other") == 0 and c.clear() == 1


def test_threads_share_one_file(tmp_path) -> None:
    c = Cache(tmp_path / "c.sqlite")

    def work(i: int) -> None:
        for j in range(20):
            c.put("t", f"{i}-{j}", str(j).encode())

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert c.stats()[0].entries == 80


def test_cache_pickles_and_reconnects(tmp_path) -> None:
    c = Cache(tmp_path / "c.sqlite")
    c.put("n", "k", b"v")
    clone = pickle.loads(pickle.dumps(c))
    assert clone.get("n", "k") == b"v" and clone.path == c.path


def test_corrupt_file_raises_cache_error_naming_it(tmp_path) -> None:
    bad = tmp_path / "bad.sqlite"
    bad.write_bytes(b"this is not a database" * 100)
    with pytest.raises(CacheError, match=r"bad\.sqlite"):
        Cache(bad).get("n", "k")
