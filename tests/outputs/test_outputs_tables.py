"""Results/intervals tables: columns, dtypes and exact round trips through parquet."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest
from outputs_data import Scan, make_scan

from logscan.errors import OutputError
from logscan.outputs.tables import (
    detector_names,
    intervals_frame,
    intervals_from_frame,
    read_parquet,
    results_frame,
    results_from_frame,
    write_parquet,
)
from logscan.records import DetectorScore, FrameResult, SceneDescription, SceneObject, Verdict


@pytest.fixture
def scan() -> Scan:
    return make_scan()


def _edge_results() -> list[FrameResult]:
    """Frames without description, with an empty one, without verdict, undetermined, own llm score."""
    empty = SceneDescription((), "owlvit", {}, None)
    attr = SceneDescription(
        (SceneObject("cube", "", None, None, {"color": "purple"}),), "scene", {"task": "stack"}, 5
    )
    return [
        FrameResult("x.bag", "/c", 1, "d1", None, (DetectorScore("knn", 0.1, 1.0, False),)),
        FrameResult("x.bag", "/c", 2, "d2", empty, (), Verdict("undetermined", None, error="parse failed")),
        FrameResult("x.bag", "/c", 3, "d3", attr, (DetectorScore("llm", 0.7, 0.6, True),),
                    Verdict("anomaly", 0.7, cached=True), fused_flag=True, interval_id=4),
        FrameResult("x.bag", "/c", 4, "d4", attr, (DetectorScore("knn", float("nan"), 1.0, False),)),
    ]  # fmt: skip


def test_results_frame_columns_and_dtypes(scan: Scan) -> None:
    df = results_frame(scan.results)
    assert len(df) == len(scan.results)
    assert list(df.columns[:3]) == ["log", "topic", "t_ns"]
    assert df["t_ns"].dtype == "int64"
    assert str(df["interval_id"].dtype) == "Int64"
    assert detector_names(df) == ["knn", "mahalanobis", "llm"]
    assert str(df["flag_knn"].dtype) == "boolean"
    row = df.iloc[6]
    assert row["description"] == "- car driving ahead\n- stop sign on a billboard"
    objects = json.loads(row["objects"])
    assert objects[1] == {
        "label": "stop sign",
        "predicate": "on a billboard",
        "box": [30.0, 20.0, 60.0, 60.0],
        "score": 0.8,
    }
    assert json.loads(row["context"]) == {"speed": "8.0"}
    assert row["score_llm"] == 0.9 and row["threshold_llm"] == 0.5 and bool(row["flag_llm"])
    assert row["llm_label"] == "anomaly" and row["llm_model"] == "smollm2-135m"
    assert json.loads(row["llm_reasoning"])[1]["anomaly"] is True
    assert bool(row["flag_fused"]) and row["interval_id"] == 0
    assert pd.isna(df.iloc[0]["interval_id"])


def test_results_round_trip_through_parquet(scan: Scan, tmp_path: Path) -> None:
    path = tmp_path / "run" / "results.parquet"
    write_parquet(results_frame(scan.results), path)
    assert results_from_frame(read_parquet(path)) == scan.results


def test_results_round_trip_edge_cases(tmp_path: Path) -> None:
    rows = _edge_results()
    df = results_frame(rows)
    # frame 1 had no verdict and no llm score: its llm columns are missing values
    assert pd.isna(df.iloc[0]["flag_llm"]) and pd.isna(df.iloc[0]["llm_label"])
    assert pd.isna(df.iloc[0]["description"]) and df.iloc[1]["description"] == ""
    assert df.iloc[2]["threshold_llm"] == 0.6  # the frame's own llm score wins
    write_parquet(df, tmp_path / "r.parquet")
    back = results_from_frame(read_parquet(tmp_path / "r.parquet"))
    assert back[:3] == rows[:3]
    # NaN != NaN: compare the last row field by field
    assert back[3].description == rows[3].description
    assert math.isnan(back[3].scores[0].score) and back[3].scores[0].threshold == 1.0


def test_results_frame_empty_has_base_columns() -> None:
    df = results_frame([])
    assert len(df) == 0 and "flag_fused" in df.columns and detector_names(df) == []
    assert results_from_frame(df) == []


def test_results_from_frame_rejects_foreign_table() -> None:
    with pytest.raises(OutputError, match="lacks columns"):
        results_from_frame(pd.DataFrame({"log": ["a"]}))


def test_intervals_round_trip(scan: Scan, tmp_path: Path) -> None:
    df = intervals_frame(scan.intervals)
    assert list(df["id"]) == [0, 1]
    assert df["duration_s"].tolist() == [2.0, 0.0]
    assert json.loads(df.iloc[0]["detectors"]) == ["knn", "llm", "mahalanobis"]
    write_parquet(df, tmp_path / "i.parquet")
    assert intervals_from_frame(read_parquet(tmp_path / "i.parquet")) == scan.intervals
    assert intervals_from_frame(intervals_frame([])) == []


def test_write_parquet_is_atomic_on_failure(tmp_path: Path) -> None:
    path = tmp_path / "results.parquet"
    write_parquet(pd.DataFrame({"a": [1]}), path)
    bad = pd.DataFrame({"a": [object()]})
    with pytest.raises(OutputError, match="cannot write parquet"):
        write_parquet(bad, path)
    assert read_parquet(path)["a"].tolist() == [1]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.parquet"]


def test_results_keep_description_state_topic_track_ids_and_unobserved_fused(
    tmp_path: Path,
) -> None:
    seen = SceneDescription(
        (SceneObject("car", "ahead", track_id="trk-17"),), "annotations",
        state="described", topic="/perception/front/scene",
    )  # fmt: skip
    unmatched = SceneDescription(
        (), "annotations", state="unmatched", topic="/perception/front/scene"
    )
    nosrc = SceneDescription((), "annotations", state="no_source")
    rows = [
        FrameResult("y.db3", "/c", 1, "a", seen, (DetectorScore("emb", 0.2, 1.0, False),),
                    fused_flag=False),
        FrameResult("y.db3", "/c", 2, "b", unmatched, (), fused_flag=None),
        FrameResult("y.db3", "/c", 3, "c", nosrc, (DetectorScore("maha", 3.0, 1.0, True),),
                    fused_flag=True),
    ]  # fmt: skip
    df = results_frame(rows)
    assert list(df["description_state"]) == ["described", "unmatched", "no_source"]
    assert df["perception_topic"].iloc[0] == "/perception/front/scene"
    assert pd.isna(df["perception_topic"].iloc[2])
    assert str(df["flag_fused"].dtype) == "boolean" and pd.isna(df["flag_fused"].iloc[1])
    assert json.loads(df["objects"].iloc[0])[0]["track_id"] == "trk-17"
    assert "trk-17" not in df["description"].iloc[0]
    write_parquet(df, tmp_path / "r.parquet")
    assert results_from_frame(read_parquet(tmp_path / "r.parquet")) == rows


def test_results_from_an_older_table_without_state_columns_read_as_described() -> None:
    df = results_frame(_edge_results()).drop(columns=["description_state", "perception_topic"])
    back = results_from_frame(df)
    assert back[1].description is not None and back[1].description.state == "described"
