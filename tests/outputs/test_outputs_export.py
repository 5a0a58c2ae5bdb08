"""export_tables: csv / json / parquet copies of a run's tables."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from outputs_data import Scan, make_scan

from logscan.errors import OutputError
from logscan.outputs.export import export_tables
from logscan.outputs.tables import intervals_frame, results_frame, write_parquet


@pytest.fixture
def scan() -> Scan:
    return make_scan()


@pytest.fixture
def run_dir(scan: Scan, tmp_path: Path) -> Path:
    run = tmp_path / "run"
    write_parquet(results_frame(scan.results), run / "results.parquet")
    write_parquet(intervals_frame(scan.intervals), run / "intervals.parquet")
    return run


def test_export_csv_keeps_rows_and_columns(run_dir: Path, scan: Scan) -> None:
    paths = export_tables(run_dir, "csv")
    assert paths == [run_dir / "results.csv", run_dir / "intervals.csv"]
    df = pd.read_csv(paths[0])
    assert len(df) == len(scan.results)
    assert list(df.columns) == list(pd.read_parquet(run_dir / "results.parquet").columns)
    assert df["t_ns"].tolist() == [r.t_ns for r in scan.results]
    iv = pd.read_csv(paths[1])
    assert json.loads(iv.loc[0, "detectors"]) == ["knn", "llm", "mahalanobis"]


def test_export_json_decodes_nested_columns(run_dir: Path, scan: Scan, tmp_path: Path) -> None:
    out = tmp_path / "elsewhere"
    results_path, intervals_path = export_tables(run_dir, "json", out)
    rows = json.loads(results_path.read_text())
    assert len(rows) == len(scan.results)
    first = rows[6]
    assert first["objects"][1]["label"] == "stop sign"
    assert first["context"] == {"speed": "8.0"}
    assert first["llm_reasoning"][1]["anomaly"] is True
    assert first["interval_id"] == 0 and rows[0]["interval_id"] is None
    assert first["t_ns"] == scan.results[6].t_ns
    ivs = json.loads(intervals_path.read_text())
    assert ivs[0]["reasons"] == [r.to_json() for r in scan.intervals[0].reasons]


def test_export_parquet_copies_or_reuses(run_dir: Path, tmp_path: Path) -> None:
    same = export_tables(run_dir, "parquet")
    assert same == [run_dir / "results.parquet", run_dir / "intervals.parquet"]
    copies = export_tables(run_dir, "parquet", tmp_path / "copy")
    pd.testing.assert_frame_equal(pd.read_parquet(copies[0]), pd.read_parquet(same[0]))


def test_export_rejects_missing_run_and_format(tmp_path: Path, run_dir: Path) -> None:
    with pytest.raises(OutputError, match="no such table"):
        export_tables(tmp_path / "nothing", "csv")
    with pytest.raises(OutputError, match="'xlsx' is not one of"):
        export_tables(run_dir, "xlsx")  # type: ignore[arg-type]
