"""``logscan scan`` never succeeds silently: unreadable logs and an empty tree exit 1."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from logscan.cli import app


def _scan(root: Path, out: Path) -> tuple[int, str]:
    res = CliRunner().invoke(
        app, ["scan", str(root), "--out", str(out), "--cache", str(out / "c.sqlite"), "--json"]
    )
    return res.exit_code, res.output


def test_every_log_unreadable_exits_1_naming_each(tmp_path: Path) -> None:
    root = tmp_path / "logs"
    root.mkdir()
    (root / "x.mcap").write_bytes(b"\x89MCAP0\r\n junk")
    (root / "y.bag").write_text("not a bag")
    code, out = _scan(root, tmp_path / "run")
    assert code == 1, out
    summary = json.loads(out[out.index("{") :])
    assert summary["logs"] == summary["logs_failed"] == 2
    assert [e.split(":")[0] for e in summary["errors"]] == ["x.mcap", "y.bag"]
    # the run directory still holds (empty) tables and a run.json saying so
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["summary"]["logs_failed"] == 2 and meta["rrd"] == {}


def test_a_tree_without_logs_exits_1_in_one_line(tmp_path: Path) -> None:
    root = tmp_path / "empty"
    root.mkdir()
    (root / "notes.txt").write_text("no logs here")
    code, out = _scan(root, tmp_path / "run")
    assert code == 1
    assert "no log found to scan" in out and ".mcap" in out
