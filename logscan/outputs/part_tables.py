"""The tables of a run's per-log parts: joined into the run's tables, intervals as JSON.

A freshly scanned log's rows are :func:`log_table` (what its part stores, and
what the run joins: built once). A rescan keeps a reused log's rows as the table
its part stores and joins the tables of all logs with :func:`concat_results`, which gives the table
:func:`~logscan.outputs.tables.results_frame` makes of all their frames at once.
A part keeps its intervals as JSON records in ``part.json``
(:func:`intervals_json`), read back without a parquet file per log.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from logscan.outputs.interval_records import intervals_from_json, intervals_json
from logscan.outputs.tables import (
    BASE_COLUMNS,
    LLM_COLUMNS,
    TAIL_COLUMNS,
    detector_names,
    detector_order,
    read_parquet,
    results_frame,
)
from logscan.records import FrameResult

if TYPE_CHECKING:
    from logscan.outputs.sinks import ThumbnailSink


def log_table(results: Sequence[FrameResult], thumbs: ThumbnailSink | None) -> pd.DataFrame:
    """A freshly scanned log's rows of the results table, with its thumbnail per frame
    where thumbnails are on (what its part stores)."""
    frames = results_frame(results)
    if thumbs is not None and len(frames):
        frames["thumb"] = thumbs.column(results)
    return frames


def thumbs_of(frames: pd.DataFrame) -> list[str] | None:
    """A part table's thumbnail per frame; ``None`` when it was stored without them."""
    if "thumb" in frames.columns:
        return [str(t) for t in frames["thumb"]]
    return [] if not len(frames) else None


def concat_results(tables: Sequence[pd.DataFrame]) -> pd.DataFrame:
    """One results table from per-log ones (each made by :func:`results_frame`).

    The same table :func:`results_frame` makes of all their frames at once: the
    detector columns of every table, in its order, with NaN scores and NA flags
    in the rows of a log that lacks a detector. Columns beyond the results
    table's own (``thumb``) follow, in the order first seen.
    """
    if not tables:
        return results_frame([])
    extra: dict[str, None] = {}
    names = detector_order(d for t in tables for d in detector_names(t))
    per_det = [f"{k}_{d}" for d in names for k in ("score", "threshold", "flag")]
    own = {*BASE_COLUMNS, *LLM_COLUMNS, *TAIL_COLUMNS, *per_det}
    for t in tables:
        for c in t.columns:
            if c not in own:
                extra.setdefault(c, None)
    columns = [*BASE_COLUMNS, *per_det, *LLM_COLUMNS, *TAIL_COLUMNS, *extra]
    aligned = []
    for t in tables:
        add: dict[str, Any] = {}
        for d in names:
            if f"score_{d}" not in t.columns:
                add[f"score_{d}"] = np.full(len(t), np.nan)
                add[f"threshold_{d}"] = np.full(len(t), np.nan)
                add[f"flag_{d}"] = pd.array([pd.NA] * len(t), dtype="boolean")
        aligned.append((t.assign(**add) if add else t).reindex(columns=columns))
    if len(aligned) == 1:
        return aligned[0].reset_index(drop=True)
    return pd.concat(aligned, ignore_index=True)


#: ``results.parquet`` attribute (``DataFrame.attrs``, kept in the file) listing the
#: ``[log, part digest]`` the table was joined from, in order.
PARTS_ATTR = "logscan_parts"


def reusable_run_table(run_dir: Path, parts: Sequence[tuple[str, str]]) -> pd.DataFrame | None:
    """The run's ``results.parquet`` when it was joined from exactly ``parts`` (an unchanged
    tree: one read instead of one per log), else ``None``."""
    path = Path(run_dir) / "results.parquet"
    if not parts or not path.is_file():
        return None
    try:
        table = read_parquet(path)
    except Exception:  # an unreadable run table is rebuilt from the parts
        return None
    if table.attrs.get(PARTS_ATTR) != [list(p) for p in parts]:
        return None
    return table


__all__ = [
    "PARTS_ATTR",
    "concat_results",
    "intervals_from_json",
    "intervals_json",
    "log_table",
    "reusable_run_table",
    "thumbs_of",
]
