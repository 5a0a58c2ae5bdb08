"""Per-log part tables: joined they equal one table of all frames; intervals as JSON."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pandas as pd
import pytest
from outputs_data import Scan, make_scan

from logscan.outputs.part_tables import concat_results
from logscan.outputs.tables import detector_names, read_parquet, results_frame, write_parquet
from logscan.records import DetectorScore, FrameResult


@pytest.fixture
def scan() -> Scan:
    return make_scan()


def _other_detectors(results: list[FrameResult], keep: str, add: str) -> list[FrameResult]:
    """The same frames scored by ``keep`` and a detector ``add`` the other log lacks."""
    out = []
    for r in results:
        mine = [s for s in r.scores if s.detector == keep]
        extra = DetectorScore(add, 0.5, 0.4, True)
        out.append(dataclasses.replace(r, scores=(*mine, extra), verdict=None))
    return out


def test_concat_of_per_log_tables_is_the_table_of_all_frames(tmp_path: Path) -> None:
    """A rescan joins stored per-log tables; it must give what one table of every frame gives,
    also when the logs were scored by different detectors (driving and manipulation)."""
    a = make_scan()
    b = make_scan(log="manip/ep_1.mcap", n=6, first_id=len(a.intervals))
    b_results = _other_detectors(b.results, keep="mahalanobis", add="embedding")
    whole = results_frame(a.results + b_results)
    parts = []
    for results in (a.results, b_results):  # each through a parquet file, as the parts are
        write_parquet(results_frame(results), tmp_path / "p.parquet")
        parts.append(read_parquet(tmp_path / "p.parquet"))
    joined = concat_results(parts)
    pd.testing.assert_frame_equal(joined, whole)
    assert joined["flag_knn"].isna().sum() == len(b_results)  # b has no knn: NA, not False
    assert joined["flag_embedding"].isna().sum() == len(a.results)
    assert detector_names(joined) == ["embedding", "knn", "mahalanobis", "llm"]


def test_concat_keeps_extra_columns_after_the_results_columns() -> None:
    a, b = make_scan(n=3), make_scan(log="b.mcap", n=2)
    ta, tb = results_frame(a.results), results_frame(b.results)
    ta["thumb"], tb["thumb"] = ["a0", "a1", "a2"], ["b0", "b1"]
    joined = concat_results([ta, tb])
    assert list(joined.columns)[-1] == "thumb"
    assert list(joined["thumb"]) == ["a0", "a1", "a2", "b0", "b1"]
    assert list(concat_results([]).columns) == list(results_frame([]).columns)
