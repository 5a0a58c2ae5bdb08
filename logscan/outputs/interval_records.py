"""Intervals and reasons as JSON: the records a run's per-log part stores, the cells of the tables.

Kept apart from :mod:`logscan.outputs.tables` so that reading a part back (a rescan
that reuses it) needs no pandas.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from typing import Any

from logscan.errors import OutputError
from logscan.records import Interval, Reason


def dumps(value: Any) -> str:
    """Compact JSON, non-ASCII kept (the tables' JSON cells)."""
    return json.dumps(value, ensure_ascii=False, separators=(",", ":"))


def is_na(value: Any) -> bool:
    """A missing cell: ``None``, NaN, or ``pandas.NA`` (where pandas is loaded at all)."""
    pd = sys.modules.get("pandas")
    if value is None or (pd is not None and value is pd.NA):
        return True
    return isinstance(value, float) and math.isnan(value)


def reasons_json(reasons: Sequence[Reason | str]) -> str:
    """Reasons as the ``reasons`` column holds them (a plain string stays a string)."""
    return dumps([r if isinstance(r, str) else r.to_json() for r in reasons])


def reasons_from_json(value: Any) -> tuple[Reason, ...]:
    """The reasons of a ``reasons`` cell (``()`` for null: a run from before reasons)."""
    if is_na(value):
        return ()
    return tuple(Reason.from_json(r) for r in json.loads(str(value)))


def interval_of(row: Any, detectors: Sequence[str]) -> Interval:
    """One interval from a row of the intervals table (or a part's JSON record), with its
    ``detectors`` already parsed (the table keeps them as JSON text, a record as a list)."""
    return Interval(
        id=int(row["id"]),
        log=str(row["log"]),
        topic=str(row["topic"]),
        start_ns=int(row["start_ns"]),
        end_ns=int(row["end_ns"]),
        n_frames=int(row["n_frames"]),
        detectors=tuple(str(d) for d in detectors),
        peak_t_ns=int(row["peak_t_ns"]),
        peak_score=float(row["peak_score"]),
        reasons=reasons_from_json(row["reasons"]),
    )


def intervals_json(intervals: Sequence[Interval]) -> list[dict[str, Any]]:
    """The intervals as JSON records (what a run's per-log part stores)."""
    return [
        {
            "id": int(i.id),
            "log": i.log,
            "topic": i.topic,
            "start_ns": int(i.start_ns),
            "end_ns": int(i.end_ns),
            "n_frames": int(i.n_frames),
            "detectors": list(i.detectors),
            "peak_t_ns": int(i.peak_t_ns),
            "peak_score": float(i.peak_score),
            "reasons": reasons_json(i.reasons),
        }
        for i in intervals
    ]


def intervals_from_json(records: Sequence[Any]) -> list[Interval]:
    """The inverse of :func:`intervals_json`; raises :class:`OutputError` on a malformed record."""
    try:
        return [interval_of(r, r["detectors"]) for r in records]
    except (KeyError, TypeError, ValueError) as err:
        raise OutputError(f"malformed interval record: {type(err).__name__}: {err}") from err


__all__ = [
    "dumps",
    "interval_of",
    "intervals_from_json",
    "intervals_json",
    "is_na",
    "reasons_from_json",
    "reasons_json",
]
