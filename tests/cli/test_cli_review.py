"""``logscan review``: listing open intervals, verdicts, one-line errors, the report re-rendered."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "outputs"))

from outputs_data import make_scan

from logscan.cli import app
from logscan.outputs.html import write_report
from logscan.outputs.tables import intervals_frame, results_frame, write_parquet

runner = CliRunner()


@pytest.fixture
def run(tmp_path: Path) -> Path:
    """A run directory as ``logscan scan`` leaves it: tables, run.json and the report."""
    run_dir = tmp_path / "run"
    scan = make_scan(log="yard/<b>cart</b>.bag", reason="a cone <i>inside</i> the aisle")
    frames, intervals = results_frame(scan.results), intervals_frame(scan.intervals)
    write_parquet(frames, run_dir / "results.parquet")
    write_parquet(intervals, run_dir / "intervals.parquet")
    (run_dir / "run.json").write_text(json.dumps({"created": "2026-12-16T00:00:00Z"}))
    write_report(run_dir, frames, intervals, {})
    return run_dir


def test_review_lists_open_intervals_most_anomalous_first(run: Path) -> None:
    res = runner.invoke(app, ["review", str(run), "--json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.output)
    assert [r["state"] for r in rows] == ["open", "open"]
    assert rows[0]["peak"] >= rows[1]["peak"]
    assert all(r["key"].startswith("iv-") and r["reasons"] for r in rows)
    text = runner.invoke(app, ["review", str(run)]).output
    assert "2 open intervals" in text and "--accept N" in text


def test_review_accept_stores_verdict_and_rerenders_report(
    run: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("USER", "ann")
    res = runner.invoke(
        app, ["review", str(run), "--accept", "1", "--note", "cone <b>is</b> staged"]
    )
    assert res.exit_code == 0, res.output
    assert "interval 1" in res.output and "accepted by ann" in res.output
    assert "report:" in res.output
    (review,) = json.loads((run / "reviews.json").read_text())["reviews"].values()
    assert review["verdict"] == "accepted" and review["by"] == "ann" and review["interval_id"] == 1
    index = (run / "index.html").read_text("utf-8")
    assert 'data-state="accepted"' in index and "cone &lt;b&gt;is&lt;/b&gt; staged" in index
    left = json.loads(runner.invoke(app, ["review", str(run), "--json"]).output)
    assert [r["id"] for r in left] == [0]
    every = json.loads(runner.invoke(app, ["review", str(run), "--all", "--json"]).output)
    assert {r["id"]: r["state"] for r in every} == {0: "open", 1: "accepted"}


def test_review_confirm_and_reopen(run: Path) -> None:
    assert runner.invoke(app, ["review", str(run), "--confirm", "0"]).exit_code == 0
    assert 'data-state="confirmed"' in (run / "index.html").read_text("utf-8")
    assert runner.invoke(app, ["review", str(run), "--reopen", "0"]).exit_code == 0
    assert json.loads((run / "reviews.json").read_text())["reviews"] == {}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--accept", "7"], "no interval '7'"),
        (["--confirm", "iv-ffffffffffff"], "no interval 'iv-ffffffffffff'"),
        (["--accept", "0", "--confirm", "1"], "give one of --accept, --confirm, --reopen"),
        (["--note", "why"], "--note goes with --accept or --confirm"),
    ],
)
def test_review_errors_are_one_line_exit_1(run: Path, args: list[str], message: str) -> None:
    res = runner.invoke(app, ["review", str(run), *args])
    assert res.exit_code == 1
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0], res.output
    assert not (run / "reviews.json").exists()


def test_review_without_report_only_stores(tmp_path: Path) -> None:
    scan = make_scan()
    write_parquet(intervals_frame(scan.intervals), tmp_path / "intervals.parquet")
    res = runner.invoke(app, ["review", str(tmp_path), "--confirm", "0"])
    assert res.exit_code == 0, res.output
    assert "report:" not in res.output and not (tmp_path / "index.html").exists()
    assert (tmp_path / "reviews.json").is_file()


def test_review_of_a_folder_that_is_not_a_run(tmp_path: Path) -> None:
    res = runner.invoke(app, ["review", str(tmp_path)])
    assert res.exit_code == 1 and "not a logscan run directory" in res.output
