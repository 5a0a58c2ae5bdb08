"""A rescan of an unchanged tree keeps the run's tables and report (``logscan.pipeline.uptodate``)."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

import logscan.outputs.page_keys as page_keys
import logscan.outputs.sinks as sinks
from logscan.config import load_config
from logscan.outputs._names import report_pages
from logscan.outputs.page_keys import RUN_ACTIVITY, SUMMARY_ACTIVITY, stamp_created, steady_meta
from logscan.outputs.part_tables import PARTS_ATTR
from logscan.pipeline import scan
from logscan.pipeline.incremental import PARTS_DIR, reused_stats
from logscan.pipeline.records import LogStats
from logscan.pipeline.run import Run
from logscan.pipeline.uptodate import KEY_FILE, TABLES
from logscan.review import REVIEWS_FILE

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs" / "manip"
LOGS = ("baseline_03.mcap", "neutral_distractor_09.bag")
BASE: dict[str, Any] = {"llm.backend": "none", "scan.rate_hz": 1.0}


def _config(tmp: Path, **extra: Any) -> Any:
    return load_config(None, {**BASE, "scan.cache": str(tmp / "cache.sqlite"), **extra})


def _outputs(run: Path) -> dict[str, int]:
    """mtime of every table and report page of the run."""
    return {rel: (run / rel).stat().st_mtime_ns for rel in (*TABLES, *report_pages(LOGS))}


@pytest.fixture(scope="module")
def cold(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("uptodate")
    tree = base / "tree"
    tree.mkdir()
    for name in LOGS:
        shutil.copy2(SAMPLES / name, tree / name)
    run = base / "run"
    scan(tree, _config(base), out=run)
    return tree, run


@pytest.fixture
def work(cold: tuple[Path, Path], tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the cold scan in its own folder, rescanned once there (the copy's run
    folder is another one, which its report names: that first rescan renders it)."""
    tree, run = cold
    t, r = tmp_path / "tree", tmp_path / "run"
    shutil.copytree(tree, t)
    shutil.copytree(run, r)
    shutil.copy2(run.parent / "cache.sqlite", tmp_path / "cache.sqlite")
    scan(t, _config(tmp_path), out=r)
    return t, r


def test_first_rescan_after_a_cold_scan_keeps_every_table_and_page(
    cold: tuple[Path, Path], tmp_path: Path
) -> None:
    tree, cold_run = cold
    run = tmp_path / "run"
    scan(tree, _config(cold_run.parent), out=run)  # cold, into a fresh folder
    before = _outputs(run)
    table = pd.read_parquet(run / "results.parquet")
    index = (run / "index.html").read_text()
    meta = json.loads((run / "run.json").read_text())
    again = scan(tree, _config(cold_run.parent), out=run)
    assert _outputs(run) == {**before, "index.html": _outputs(run)["index.html"]}
    after = json.loads((run / "run.json").read_text())
    assert after["summary"]["logs_reused"] == 2 and after["summary"]["logs_rescanned"] == 0
    assert after["incremental"]["outputs_kept"] and not meta["incremental"]["outputs_kept"]
    assert after["created"] >= meta["created"] and steady_meta(after) == steady_meta(meta)
    # the index only got this scan's time; its key line (the rendered page's) is unchanged
    assert (run / "index.html").read_text() == stamp_created(index, after["created"])
    pd.testing.assert_frame_equal(again.frames, table)  # read from the run when asked
    assert again.summary == after["summary"]
    # the file keeps the parts it was joined from (for the next scan); a Run's table does
    # not carry them (pandas would deep-copy them into every column it hands out)
    assert table.attrs[PARTS_ATTR] and again.frames.attrs == {}
    assert Run.load(run).frames.attrs == {}


def test_a_kept_run_loads_neither_pandas_nor_numpy(work: tuple[Path, Path]) -> None:
    tree, run = work
    code = (
        "import sys, json\n"
        "from logscan.pipeline import scan\n"
        f"r = scan({str(tree)!r}, {{'llm.backend': 'none', 'scan.rate_hz': 1.0, "
        f"'scan.cache': {str(run.parent / 'cache.sqlite')!r}}}, out={str(run)!r})\n"
        "print(json.dumps([r.summary['logs_reused'], 'pandas' in sys.modules, "
        "'numpy' in sys.modules, 'cv2' in sys.modules]))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == [2, False, False, False]


def test_changed_verdicts_render_the_report_again(work: tuple[Path, Path]) -> None:
    tree, run = work
    before = _outputs(run)
    (run / REVIEWS_FILE).write_text(json.dumps({"version": 1, "reviews": {}}))
    again = scan(tree, _config(run.parent), out=run)
    assert _outputs(run)["results.parquet"] != before["results.parquet"]  # not kept: rewritten
    assert again.meta["incremental"]["outputs_kept"] is False


def test_an_output_deleted_or_edited_is_written_again(work: tuple[Path, Path]) -> None:
    tree, run = work
    page = report_pages(LOGS)[-1]
    (run / page).unlink()
    scan(tree, _config(run.parent), out=run)
    assert (run / page).is_file()
    table = pd.read_parquet(run / "results.parquet")
    pd.DataFrame({"log": ["x"]}).to_parquet(run / "results.parquet")  # someone else's table
    scan(tree, _config(run.parent), out=run)
    pd.testing.assert_frame_equal(pd.read_parquet(run / "results.parquet"), table)


def test_report_code_change_renders_again(
    work: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    tree, run = work
    before = _outputs(run)
    monkeypatch.setattr(page_keys, "code_digest", lambda: "another renderer")
    scan(tree, _config(run.parent), out=run)
    assert _outputs(run)["intervals.parquet"] != before["intervals.parquet"]


def test_an_interrupted_write_leaves_no_key(
    work: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    tree, run = work
    (run / REVIEWS_FILE).write_text(json.dumps({"version": 1, "reviews": {}}))  # inputs change

    def crash(*_: Any) -> None:
        raise KeyboardInterrupt  # the process dies while the report is written

    monkeypatch.setattr(sinks.ReportSink, "on_run_done", crash)
    with pytest.raises(KeyboardInterrupt):
        scan(tree, _config(run.parent), out=run)
    assert not (run / PARTS_DIR / KEY_FILE).exists()  # the tables are new, the report is not
    monkeypatch.undo()
    index = (run / "index.html").stat().st_mtime_ns
    scan(tree, _config(run.parent), out=run)  # same inputs as the interrupted scan
    assert (run / "index.html").stat().st_mtime_ns != index
    assert (run / PARTS_DIR / KEY_FILE).is_file()


def test_touched_log_is_scanned_and_the_outputs_rewritten(work: tuple[Path, Path]) -> None:
    tree, run = work
    before = _outputs(run)
    st = (tree / LOGS[0]).stat()
    os.utime(tree / LOGS[0], ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    result = scan(tree, _config(run.parent), out=run)
    assert result.summary["logs_rescanned"] == 1
    assert _outputs(run)["results.parquet"] != before["results.parquet"]


def test_activity_is_what_a_reused_log_does_not_redo() -> None:
    """The report's keys leave out the counters a reused log zeroes (and the incremental
    counters and the time): a rescan that reuses every log keeps the report."""
    ones = LogStats(**{f.name: 1 for f in dataclasses.fields(LogStats) if f.type in ("int", int)})
    zeroed = {k for k, v in reused_stats(ones).counters().items() if v == 0}
    assert zeroed and zeroed <= SUMMARY_ACTIVITY
    assert {"wall_s", "logs_reused", "logs_rescanned", "logs_removed"} <= SUMMARY_ACTIVITY
    meta = {"created": "t", "incremental": {}, "root": "r", "summary": {"frames": 3, "wall_s": 1}}
    assert steady_meta(meta) == {"root": "r", "summary": {"frames": 3}}
    assert {"created", "incremental"} == RUN_ACTIVITY
