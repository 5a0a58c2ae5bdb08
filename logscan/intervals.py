"""Grouping of fused flagged frames into intervals.

The pipeline fuses each frame's detector scores into ``FrameResult.fused_flag``
(:mod:`logscan.fuse`, re-exported here for older callers) and then calls
:func:`build_intervals`, which turns runs of flagged frames of one camera of one
log into :class:`~logscan.records.Interval` records.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

from logscan.errors import ConfigError
from logscan.fuse import (
    LLM_DETECTOR,
    LLM_THRESHOLD,
    FuseMode,
    effective_scores,
    fuse,
    fuse_frames,
    fuse_observed,
    ratio,
)
from logscan.records import FrameResult, Interval

#: At most this many distinct LLM reasons are kept per interval.
MAX_REASONS = 10


def _make_interval(iid: int, frames: Sequence[FrameResult]) -> Interval:
    flagged = [r for r in frames if r.fused_flag is True]
    fired: set[str] = set()
    peak_t, peak = flagged[0].t_ns, -math.inf
    for r in flagged:
        scores = effective_scores(r)
        fired.update(s.detector for s in scores if s.flag)
        pool = [s for s in scores if s.flag] or list(scores)
        vals = [ratio(s.score, s.threshold) for s in pool if not math.isnan(s.score)]
        if vals and max(vals) > peak:
            peak, peak_t = max(vals), r.t_ns
    reasons: list[str] = []
    for r in frames:
        if r.verdict is None:
            continue
        for reason in r.verdict.reasons:
            if reason not in reasons and len(reasons) < MAX_REASONS:
                reasons.append(reason)
    return Interval(
        id=iid,
        log=frames[0].log,
        topic=frames[0].topic,
        start_ns=flagged[0].t_ns,
        end_ns=flagged[-1].t_ns,
        n_frames=len(frames),
        detectors=tuple(sorted(fired)),
        peak_t_ns=peak_t,
        peak_score=peak if peak > -math.inf else float("nan"),
        reasons=tuple(reasons),
    )


def build_intervals(
    results: Sequence[FrameResult],
    *,
    max_gap_frames: int = 1,
    min_frames: int = 1,
    first_id: int = 0,
) -> tuple[list[FrameResult], list[Interval]]:
    """Group runs of ``fused_flag`` frames into intervals, per ``(log, topic)`` in time order.

    Only ``fused_flag is True`` flags; unobserved frames (``None``) bridge a gap like
    unflagged ones but never start or end an interval.

    Two flagged frames with at most ``max_gap_frames`` unflagged frames between
    them belong to one interval; the bridged frames belong to it too. An
    interval spans its first to its last flagged frame; ``n_frames`` counts every
    frame in that span, and intervals with fewer than ``min_frames`` are
    dropped. Ids run from ``first_id`` in ``(log, topic, start)`` order. Returns
    the results in their input order with ``interval_id`` set (``None`` outside
    intervals) and the intervals.
    """
    if max_gap_frames < 0:
        raise ConfigError(f"build_intervals: max_gap_frames must be >= 0, got {max_gap_frames!r}")
    if min_frames < 1:
        raise ConfigError(f"build_intervals: min_frames must be >= 1, got {min_frames!r}")
    groups: dict[tuple[str, str], list[int]] = {}
    for i, r in enumerate(results):
        groups.setdefault((r.log, r.topic), []).append(i)
    assigned: dict[int, int] = {}
    intervals: list[Interval] = []
    next_id = first_id
    for key in sorted(groups):
        order = sorted(groups[key], key=lambda i: results[i].t_ns)
        flagged_pos = [p for p, i in enumerate(order) if results[i].fused_flag is True]
        runs: list[list[int]] = []
        for p in flagged_pos:
            if runs and p - runs[-1][-1] - 1 <= max_gap_frames:
                runs[-1].append(p)
            else:
                runs.append([p])
        for run in runs:
            span = order[run[0] : run[-1] + 1]
            if len(span) < min_frames:
                continue
            intervals.append(_make_interval(next_id, [results[i] for i in span]))
            for i in span:
                assigned[i] = next_id
            next_id += 1
    out = [
        r
        if r.interval_id == assigned.get(i)
        else dataclasses.replace(r, interval_id=assigned.get(i))
        for i, r in enumerate(results)
    ]
    return out, intervals


__all__ = [
    "LLM_DETECTOR",
    "LLM_THRESHOLD",
    "MAX_REASONS",
    "FuseMode",
    "build_intervals",
    "effective_scores",
    "fuse",
    "fuse_frames",
    "fuse_observed",
    "ratio",
]
