"""``logscan cache stats|clear`` through typer's CliRunner."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from logscan.cache import Cache
from logscan.cli import app

runner = CliRunner()


def test_cache_stats_and_clear_on_default_path(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["cache", "stats"])
    assert result.exit_code == 0 and "no cache" in result.output
    with Cache(tmp_path / ".logscan-cache" / "cache.sqlite") as c:
        c.put_many("llm", [("a", b"12345"), ("b", b"678")])
        c.put("describe", "c", b"x")
    result = runner.invoke(app, ["cache", "stats", "--json"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    assert doc["namespaces"] == {
        "describe": {"entries": 1, "bytes": 1},
        "llm": {"entries": 2, "bytes": 8},
    }
    assert doc["entries"] == 3 and doc["disk_bytes"] > 0
    table = runner.invoke(app, ["cache", "stats"])
    assert "llm" in table.output and "total" in table.output
    cleared = runner.invoke(app, ["cache", "clear", "--namespace", "llm"])
    assert cleared.exit_code == 0 and "cleared 2 entries" in cleared.output
    left = json.loads(runner.invoke(app, ["cache", "stats", "--json"]).output)
    assert left["namespaces"] == {"describe": {"entries": 1, "bytes": 1}}


def test_cache_clear_with_explicit_path(tmp_path) -> None:
    path = tmp_path / "elsewhere.sqlite"
    missing = runner.invoke(app, ["cache", "clear", "--cache", str(path)])
    assert missing.exit_code == 0 and "nothing to clear" in missing.output and not path.exists()
    with Cache(path) as c:
        c.put("llm", "a", b"1")
    out = runner.invoke(app, ["cache", "clear", "--cache", str(path)])
    assert "cleared 1 entries (all namespaces)" in out.output
    with Cache(path) as c:
        assert c.stats() == []


def test_cache_stats_on_corrupt_file_is_one_error_line(tmp_path) -> None:
    bad = tmp_path / "bad.sqlite"
    bad.write_bytes(b"garbage" * 500)
    result = runner.invoke(app, ["cache", "stats", "--cache", str(bad)])
    assert result.exit_code == 1 and "bad.sqlite" in result.output
