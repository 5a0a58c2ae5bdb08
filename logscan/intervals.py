"""Grouping of fused flagged frames into intervals.

The pipeline fuses each frame's detector scores into ``FrameResult.fused_flag``
(:mod:`logscan.fuse`, re-exported here for older callers) and then calls
:func:`build_intervals`, which turns runs of flagged frames of one camera of one
log into :class:`~logscan.records.Interval` records.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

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
from logscan.records import (
    DetectorScore,
    FrameResult,
    Interval,
    Reason,
    SceneDescription,
    Verdict,
)


def _object_box(description: SceneDescription | None, name: str) -> tuple[float, ...] | None:
    """The box of the described object the LLM named ``name`` (by phrase, then label)."""
    if description is None:
        return None
    key = " ".join(name.lower().split())
    boxed = [o for o in description.objects if o.box is not None]
    for match in (
        lambda o: o.phrase.lower() == key,
        lambda o: o.label.lower() == key,
        lambda o: bool(o.label) and (o.label.lower() in key or key in o.phrase.lower()),
    ):
        hits = [o for o in boxed if match(o)]
        if len(hits) == 1:
            return hits[0].box
    return None


def llm_reasons(verdict: Verdict | None, description: SceneDescription | None) -> list[Reason]:
    """The LLM's per-object reasoning for the objects it called anomalous, as reasons
    (with the object's box where the description has exactly one object of that name)."""
    if verdict is None or verdict.label != "anomaly":
        return []
    score = 1.0 if verdict.score is None else float(verdict.score)
    out = []
    for o in verdict.objects:
        if not o.anomaly:
            continue
        box = _object_box(description, o.object)
        out.append(
            Reason(
                LLM_DETECTOR,
                " ".join(f"{o.object}: {o.reasoning}".split()),
                score,
                LLM_THRESHOLD,
                phrase=o.object,
                box=None if box is None else (box[0], box[1], box[2], box[3]),
            )
        )
    if not out:  # an anomaly verdict that named no object still says why it flagged
        out.append(
            Reason(
                LLM_DETECTOR,
                f"the LLM called the scene anomalous (score {score:.2f})",
                score,
                LLM_THRESHOLD,
            )
        )
    return out


def strength(reason: Reason) -> float:
    """How far past its threshold a reason's score is (NaN: weakest)."""
    q = ratio(reason.score, reason.offset)
    return -math.inf if math.isnan(q) else q


def union_reasons(groups: Sequence[Sequence[Reason]]) -> tuple[Reason, ...]:
    """Every distinct reason of ``groups``, strongest first (stable).

    Reasons that read the same (one detector, one text: the same object at the same
    distance in several frames) count once, with the box of the first one seen.
    """
    seen: dict[tuple[str, str], Reason] = {}
    for group in groups:
        for r in group:
            seen.setdefault((r.detector, r.text), r)
    return tuple(sorted(seen.values(), key=lambda r: -strength(r)))


def flag_reasons(
    detector_reasons: Mapping[str, Sequence[Reason]],
    scores: Sequence[DetectorScore],
    verdict: Verdict | None,
    description: SceneDescription | None,
) -> tuple[Reason, ...]:
    """A scanned frame's reasons: those of the detectors that flagged it, and the LLM's.

    A reason that names an object phrase (a text detector's) takes its box from this
    frame's description: text detectors' reasons are cached by the description's text,
    which frames with the same objects at other places share.
    """
    fired = [
        [_anchored(r, description) for r in detector_reasons.get(s.detector, ())]
        for s in scores
        if s.flag
    ]
    return union_reasons([*fired, llm_reasons(verdict, description)])


def _anchored(reason: Reason, description: SceneDescription | None) -> Reason:
    if reason.phrase is None:
        return reason  # an image detector's: its box is in this frame's own pixels
    box = _object_box(description, reason.phrase)
    if box is None:
        return dataclasses.replace(reason, box=None)
    return dataclasses.replace(reason, box=(box[0], box[1], box[2], box[3]))


def frame_reasons(result: FrameResult) -> tuple[Reason, ...]:
    """A frame's reasons: those stored with it, else the LLM's (for results built without)."""
    if result.reasons:
        return result.reasons
    return tuple(llm_reasons(result.verdict, result.description))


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
        # the text and boxes of its frames' reasons; their heat maps stay with the frames
        reasons=tuple(
            dataclasses.replace(x, heatmap=None) if x.heatmap is not None else x
            for x in union_reasons([frame_reasons(r) for r in frames])
        ),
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
    "FuseMode",
    "build_intervals",
    "effective_scores",
    "flag_reasons",
    "frame_reasons",
    "fuse",
    "fuse_frames",
    "fuse_observed",
    "llm_reasons",
    "ratio",
    "strength",
    "union_reasons",
]
