"""Ranked frames -> ranked intervals, and :func:`find`, the one call over many runs.

Hits of one camera of one log whose times are at most ``gap_s`` apart are one interval;
:func:`logscan.intervals.build_intervals` makes each (its span, frame count and peak,
from the frames' similarity as the one score), and the intervals are ranked by their
peak similarity.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from logscan.records import DetectorScore, FrameResult, Reason
from logscan.search.query import (
    FRAMES_PER_HIT,
    GAP_S,
    MIN_CANDIDATES,
    By,
    Query,
    RunIndex,
    like_query,
    open_runs,
    parse_where,
    search_frames,
    text_query,
)

#: The best moments (frames) merged into intervals, per interval asked for: a hit is the
#: span of a log's best-ranked frames, not every frame of a log that resembles the query.
MOMENTS_PER_HIT = 8
MOMENTS_MIN = 24
#: The detector name a hit's frames carry in the find result's tables.
SIMILARITY = "similarity"
#: The columns of :func:`find`'s DataFrame, in order.
HIT_COLUMNS = (
    "rank", "score", "run", "log", "topic", "start_ns", "end_ns", "peak_t_ns", "start_s",
    "end_s", "duration_s", "n_frames", "description", "flagged", "interval", "interval_key",
    "profile", "keyframe", "path", "rrd", "run_dir",
)  # fmt: skip


def _segment_ids(df: Any, gap_ns: int) -> np.ndarray:
    """A segment number per row of ``df`` (sorted by run, log, camera, time): a new segment
    where the camera changes or the time jumps by more than ``gap_ns``."""
    if not len(df):
        return np.zeros(0, dtype=np.int64)
    t = df["t_ns"].to_numpy(dtype=np.int64)
    same = np.ones(len(df), dtype=bool)
    for col in ("run", "log", "topic"):
        v = df[col].to_numpy()
        same[1:] &= v[1:] == v[:-1]
    new = np.ones(len(df), dtype=bool)
    new[1:] = ~same[1:] | (np.diff(t) > gap_ns)
    return np.cumsum(new) - 1


def merge(frames: Any, query: Query, *, top: int, gap_s: float = GAP_S) -> tuple[Any, Any]:
    """The ``top`` best intervals of ranked ``frames`` and the frames they hold (both pandas)."""
    import pandas as pd

    from logscan.intervals import build_intervals

    df = frames.sort_values(["run", "log", "topic", "t_ns"], kind="stable").reset_index(drop=True)
    seg = _segment_ids(df, int(gap_s * 1e9))
    best = df["score"].groupby(seg).max().sort_values(ascending=False, kind="stable")
    rows, kept = [], []
    for rank, (sid, score) in enumerate(best.head(top).items(), start=1):
        part = df[seg == sid]
        results = [
            FrameResult(
                log=str(r["log"]), topic=str(r["topic"]), t_ns=int(r["t_ns"]), digest=str(r["digest"]),
                description=None, fused_flag=True,
                scores=(DetectorScore(SIMILARITY, float(r["score"]), 0.0, True),),
                reasons=(Reason(SIMILARITY, f"similarity {float(r['score']):.3f} to {query.label}", float(r["score"]), 0.0),),
            )
            for r in part.to_dict("records")
        ]  # fmt: skip
        _, [iv] = build_intervals(results, max_gap_frames=len(results))
        peak = part.loc[part["score"].idxmax()]
        rows.append({"rank": rank, "score": float(score), "iv": iv, "peak": peak, "seg": part})
        kept.append(part.assign(rank=rank))
    hits = pd.DataFrame(rows)
    held = pd.concat(kept, ignore_index=True) if kept else frames.iloc[0:0].assign(rank=0)
    return hits, held


def _table(hits: Any, runs: Sequence[RunIndex]) -> Any:
    import pandas as pd

    by_name = {r.name: r for r in runs}
    out = []
    for h in hits.to_dict("records"):
        iv, peak, seg = h["iv"], h["peak"], h["seg"]
        run = by_name[str(peak["run"])]
        start = float(seg["t_s"].min())
        thumb = str(peak["thumb"])
        out.append({
            "rank": int(h["rank"]), "score": float(h["score"]), "run": run.name, "log": iv.log,
            "topic": iv.topic, "start_ns": int(iv.start_ns), "end_ns": int(iv.end_ns),
            "peak_t_ns": int(iv.peak_t_ns), "start_s": start, "end_s": float(seg["t_s"].max()),
            "duration_s": iv.duration_s, "n_frames": int(iv.n_frames),
            "description": str(peak["description"]), "flagged": bool(seg["flagged"].any()),
            "interval": int(peak["interval"]), "interval_key": str(peak["interval_key"]),
            "profile": str(peak["profile"]), "keyframe": str((run.dir / thumb).resolve()) if thumb else "",
            "path": run.log_path(iv.log), "rrd": run.rrd(iv.log), "run_dir": str(run.dir),
        })  # fmt: skip
    return pd.DataFrame(out, columns=list(HIT_COLUMNS))


def search(
    runs: Sequence[Path | str] | Path | str,
    text: str | None = None,
    *,
    like: str | None = None,
    by: By | None = None,
    weight: float = 0.5,
    where: Sequence[str] | str = (),
    top: int = 10,
    include_self: bool = False,
) -> tuple[Any, Any, Query, list[RunIndex]]:
    """:func:`find`'s hits, the frames they hold, the query and the runs searched."""
    from logscan.errors import ConfigError

    paths = [runs] if isinstance(runs, (str, Path)) else list(runs)
    if not paths:
        raise ConfigError("find: name at least one run (or a folder of runs)")
    if (text is None) == (like is None):
        raise ConfigError("find: give a text or --like (one of the two)")
    if top < 1:
        raise ConfigError(f"--top {top!r}: at least 1")
    opened = open_runs(paths)
    filters = parse_where(where)
    if text is not None:
        if by == "image":
            raise ConfigError("a text query searches descriptions: --by image needs --like")
        query = text_query(text)
    else:
        query = like_query(str(like), opened, by, weight)
    limit = max(MIN_CANDIDATES, FRAMES_PER_HIT * top)
    frames = search_frames(opened, query, filters, limit=limit, include_self=include_self)
    hits, held = merge(frames.head(max(MOMENTS_MIN, MOMENTS_PER_HIT * top)), query, top=top)
    return _table(hits, opened), held, query, opened


def find(
    runs: Sequence[Path | str] | Path | str,
    text: str | None = None,
    *,
    like: str | None = None,
    by: By | None = None,
    weight: float = 0.5,
    where: Sequence[str] | str = (),
    top: int = 10,
    include_self: bool = False,
) -> Any:
    """Find the moments of ``runs`` (run folders, or folders of runs) like ``text`` or ``like``.

    ``like`` is ``"RUN:N"`` (interval N of a run) or ``"LOG@SECONDS"``; ``by`` is
    ``"image"``, ``"text"`` or ``"both"`` (default: text for a text query, both for
    ``like``, each weighted by ``weight``, the image share); ``where`` holds filters
    (``"profile=driving"``, ``"camera=/camera/front/*"``, ``"time=10..30"``,
    ``"flagged"``, ``"unreviewed"``). Returns a pandas DataFrame of the ``top`` intervals,
    best first: rank, score, run, log, camera (``topic``), times, description, flags,
    keyframe and the log's path (:data:`HIT_COLUMNS`).
    """
    hits, _, _, _ = search(
        runs, text, like=like, by=by, weight=weight, where=where, top=top, include_self=include_self
    )
    return hits


__all__ = ["HIT_COLUMNS", "SIMILARITY", "find", "merge", "search"]
