"""Output sinks: recordings named by a hashed slug, a failed log leaves none, tables atomic."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import rerun as rr

from logscan.outputs.sinks import (
    RecordingSink,
    TablesSink,
    ThumbnailSink,
    recording_relpath,
)
from logscan.records import Frame, FrameResult, SceneDescription


def _frame(t: int, topic: str = "/cam/image") -> Frame:
    img = np.full((24, 32, 3), t % 255, dtype=np.uint8)
    return Frame(log="", topic=topic, t_ns=t, image=img, digest=f"d{t}")


def _result(log: str, t: int, topic: str = "/cam/image") -> FrameResult:
    return FrameResult(log, topic, t, f"d{t}", SceneDescription(objects=(), source="test"))


def test_recording_names_never_collide() -> None:
    a, b = recording_relpath("drive/a.mcap"), recording_relpath("drive_a.mcap")
    assert a != b and a.startswith("recordings/") and a.endswith(".rrd")
    assert recording_relpath("drive/a.mcap") == a  # deterministic


def test_recording_sink_writes_one_file_per_log_and_none_for_a_failed_log(tmp_path: Path) -> None:
    sink = RecordingSink(tmp_path)
    for log in ("drive/a.mcap", "drive_a.mcap", "bad.mcap"):
        for t in (1_000, 2_000):
            sink.on_frame(log, _frame(t), SceneDescription(objects=(), source="test"))
    sink.on_log_done("drive/a.mcap", [_result("drive/a.mcap", t) for t in (1_000, 2_000)], [])
    sink.on_log_done("bad.mcap", None, [])
    sink.on_log_done("drive_a.mcap", [_result("drive_a.mcap", t) for t in (1_000, 2_000)], [])
    rec = dict(sink.recordings)
    assert list(rec) == ["drive/a.mcap", "drive_a.mcap"] and len(set(rec.values())) == 2
    files = sorted(p.name for p in (tmp_path / "recordings").iterdir())
    assert files == sorted(Path(v).name for v in rec.values())  # no leftover of bad.mcap
    for log, rel in rec.items():
        (store,) = rr.chunk.RrdReader(tmp_path / rel).recordings()
        assert store.application_id == "logscan"
        images = sum(
            c.num_rows
            for c in rr.chunk.RrdReader(tmp_path / rel).stream()
            if c.entity_path.endswith("/image")
        )
        assert images == 2, log


def test_recording_sink_records_a_log_without_frames(tmp_path: Path) -> None:
    sink = RecordingSink(tmp_path)
    sink.on_log_done("empty.mcap", [], [])
    assert (tmp_path / sink.recordings["empty.mcap"]).is_file()


def test_thumbnail_sink_names_each_row(tmp_path: Path) -> None:
    sink = ThumbnailSink(tmp_path)
    sink.on_frame("a.mcap", _frame(5), SceneDescription(objects=(), source="test"))
    sink.on_log_done("a.mcap", [_result("a.mcap", 5)], [])  # its files have landed by now
    col = sink.column([_result("a.mcap", 5), _result("a.mcap", 6)])
    assert col[1] == "" and (tmp_path / col[0]).is_file() and col[0].endswith(".jpg")


def test_tables_sink_writes_results_intervals_and_run_json(tmp_path: Path) -> None:
    frames = pd.DataFrame({"log": ["a"], "t_ns": [1]})
    TablesSink().on_run_done(tmp_path, frames, pd.DataFrame(), {"summary": {"logs": 1}})
    assert pd.read_parquet(tmp_path / "results.parquet").equals(frames)
    assert json.loads((tmp_path / "run.json").read_text()) == {"summary": {"logs": 1}}
    assert (tmp_path / "intervals.parquet").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp file left


def test_thumbnail_sink_files_have_landed_when_the_log_is_done_and_a_failure_is_raised(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import threading

    from logscan import _io
    from logscan.errors import OutputError

    threads: set[str] = set()
    real = _io._Staged.add

    def recorded(self: _io._Staged, path: Path | str, data: bytes) -> None:
        threads.add(threading.current_thread().name)
        if "999" in Path(path).name:
            raise OutputError(f"{str(path)!r}: cannot write here: No space left on device")
        real(self, path, data)

    monkeypatch.setattr(_io._Staged, "add", recorded)
    sink = ThumbnailSink(tmp_path)
    times = list(range(1_000, 41_000, 1_000))  # more frames than the writer lets wait
    for t in times:
        sink.on_frame("a.mcap", _frame(t), SceneDescription(objects=(), source="test"))
    sink.on_log_done("a.mcap", [_result("a.mcap", t) for t in times], [])
    paths = sink.column([_result("a.mcap", t) for t in times])
    assert all((tmp_path / p).is_file() for p in paths) and len(set(paths)) == 40
    assert threads and all(n.startswith("logscan-write") for n in threads)
    assert sink._writer._pool is None  # the writer's thread stopped with the log
    sink.on_frame("b.mcap", _frame(999), SceneDescription(objects=(), source="test"))
    with pytest.raises(OutputError, match="No space left"):
        sink.on_log_done("b.mcap", [_result("b.mcap", 999)], [])
