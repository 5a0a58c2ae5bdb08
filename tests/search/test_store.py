"""``FrameIndex``: per-log writes, filters before the search, the IVF index's recall."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from logscan.search.rows import unit_rows, vector_array
from logscan.search.schema import (
    COLUMNS,
    IMAGE_COLUMN,
    TEXT_COLUMN,
    SearchError,
    schema,
    write_manifest,
)
from logscan.search.store import FrameIndex, build_ann, quote


def _table(log: str, n: int, seed: int, *, centres: np.ndarray | None = None) -> object:
    import pyarrow as pa

    rng = np.random.default_rng(seed)
    base = centres[rng.integers(0, len(centres), n)] if centres is not None else 0.0
    text = unit_rows(
        base[:, :384] + 0.5 * rng.standard_normal((n, 384))
        if centres is not None
        else rng.standard_normal((n, 384))
    )
    image = unit_rows(rng.standard_normal((n, 1280)))
    cols = {name: [] for name, _ in COLUMNS}
    for i in range(n):
        for name, kind in COLUMNS:
            cols[name].append({"log": log, "topic": "/cam", "t_ns": i, "t_s": i / 2, "interval": -1}.get(
                name, {"string": "", "bool": True, "int64": 0, "float64": 0.0}[kind]))  # fmt: skip
    sch = schema()
    arrays = [pa.array(cols[n], type=sch.field(n).type) for n, _ in COLUMNS]
    return pa.Table.from_arrays(
        [*arrays, vector_array(text, 384), vector_array(image, 1280)], schema=sch
    )


def test_replace_log_keep_only_and_quoted_names(tmp_path: Path) -> None:
    idx = FrameIndex.create_or_open(tmp_path)
    odd = "drive/it's a log.mcap"
    idx.replace_log("a.mcap", _table("a.mcap", 5, 0))
    idx.replace_log(odd, _table(odd, 3, 1))
    assert idx.logs() == sorted(["a.mcap", odd]) and idx.count() == 8
    idx.replace_log(odd, _table(odd, 2, 2))  # a rescan of the log: its rows replaced, not added
    assert idx.count(f"log = {quote(odd)}") == 2 and idx.count() == 7
    assert idx.keep_only(["a.mcap"]) == [odd]
    assert idx.logs() == ["a.mcap"]
    idx.optimize()  # compacts; under ANN_MIN_ROWS no vector index
    assert idx.count() == 5 and not idx.table.list_indices()


def test_nearest_filters_before_it_searches(tmp_path: Path) -> None:
    idx = FrameIndex.create_or_open(tmp_path)
    idx.replace_log("a", _table("a", 50, 0))
    idx.replace_log("b", _table("b", 50, 1))
    q = np.asarray(
        idx.rows("log = 'b' AND t_ns = 7", [TEXT_COLUMN])[TEXT_COLUMN][0].as_py(), np.float32
    )
    cols = ["log", "t_ns", TEXT_COLUMN]
    best = idx.nearest(TEXT_COLUMN, q, where=None, limit=1, columns=cols)
    assert (best["log"][0].as_py(), best["t_ns"][0].as_py()) == ("b", 7)
    only_a = idx.nearest(TEXT_COLUMN, q, where="log = 'a'", limit=10, columns=cols)
    assert only_a.num_rows == 10 and set(only_a["log"].to_pylist()) == {"a"}


def test_the_ivf_index_finds_the_exact_neighbours(tmp_path: Path) -> None:
    centres = np.random.default_rng(9).standard_normal((40, 1664)).astype(np.float32)
    idx = FrameIndex.create_or_open(tmp_path)
    idx.replace_log("a", _table("a", 4000, 0, centres=centres))
    build_ann(idx.table, TEXT_COLUMN, 40_000)  # as for a 40k-row table: 20 partitions
    assert any(TEXT_COLUMN in i.columns for i in idx.table.list_indices())
    rows = idx.rows("log = 'a'", ["t_ns", TEXT_COLUMN])
    bank = np.asarray(rows[TEXT_COLUMN].to_pylist(), np.float32)
    ids = np.asarray(rows["t_ns"].to_pylist())
    recall = []
    for q in unit_rows(centres[:20, :384]):
        exact = set(ids[np.argsort(-(bank @ q))[:10]])
        got = idx.nearest(TEXT_COLUMN, q, where=None, limit=10, columns=["t_ns"])
        recall.append(len(exact & set(got["t_ns"].to_pylist())) / 10)
    assert np.mean(recall) >= 0.95


def test_open_needs_an_index_and_names_how_to_build_it(tmp_path: Path) -> None:
    (tmp_path / "run.json").write_text('{"root": "/data/logs"}')
    with pytest.raises(
        SearchError, match=r"no frame index: build it .*logscan scan /data/logs --out "
    ):
        FrameIndex.open(tmp_path)
    write_manifest(tmp_path, {"format": 1, "logs": {}})  # a manifest without its table
    with pytest.raises(SearchError, match="no frame index"):
        FrameIndex.open(tmp_path)
    assert IMAGE_COLUMN == "image_vec"
