"""Fusion of per-detector flags and grouping of flagged frames into intervals.

Pure functions over arrays and :class:`~logscan.records.FrameResult`: the
pipeline computes each detector's flags, fuses them into one flag per frame
with :func:`fuse`, stores that as ``FrameResult.fused_flag`` and then calls
:func:`build_intervals`, which turns runs of flagged frames of one camera of one
log into :class:`~logscan.records.Interval` records.

The LLM monitor counts as a detector named ``llm`` (score ``Verdict.score``,
threshold 0.5, flag ``label == "anomaly"``) unless the frame already carries a
``DetectorScore`` of that name.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Literal

import numpy as np

from logscan.errors import ConfigError
from logscan.records import DetectorScore, FrameResult, Interval

#: The name under which the LLM monitor's verdict appears among the detectors.
LLM_DETECTOR = "llm"
#: The fixed threshold on ``Verdict.score`` (a probability of "anomaly").
LLM_THRESHOLD = 0.5
#: At most this many distinct LLM reasons are kept per interval.
MAX_REASONS = 10

FuseMode = Literal["any", "k_of_n", "weighted"]


def _stack(flags: Mapping[str, np.ndarray]) -> tuple[list[str], np.ndarray]:
    names = list(flags)
    if not names:
        raise ConfigError("fuse: no detector flags given; nothing to fuse")
    arrays = [np.asarray(flags[n], dtype=bool).reshape(-1) for n in names]
    n = arrays[0].shape[0]
    for name, arr in zip(names, arrays, strict=True):
        if arr.shape[0] != n:
            raise ConfigError(
                f"fuse: flags of detector {name!r} have {arr.shape[0]} frames, expected {n}"
            )
    return names, np.stack(arrays)


def fuse(
    flags: Mapping[str, np.ndarray],
    scores_over_threshold: Mapping[str, np.ndarray] | None = None,
    *,
    mode: Literal["any", "k_of_n", "weighted"] = "any",
    k: int = 2,
    weights: Mapping[str, float] | None = None,
    weighted_threshold: float = 0.5,
) -> np.ndarray:
    """Fuse per-detector boolean flags (each shape ``(N,)``) into one flag per frame.

    * ``any``: a frame is flagged when any detector flags it.
    * ``k_of_n``: when at least ``k`` detectors flag it.
    * ``weighted``: when the weighted mean vote reaches ``weighted_threshold``.
      A detector's vote is its flag (0/1), or, where ``scores_over_threshold``
      holds its ``score / threshold`` ratios, the soft vote ``clip(ratio / 2, 0, 1)``
      (0.5 exactly at the threshold, so one detector alone reproduces its flag).
      NaN ratios (detector not run on that frame) leave the vote out of that
      frame's mean. Weights default to 1; unknown names in ``weights`` are errors.
    """
    names, stacked = _stack(flags)
    if mode == "any":
        return np.asarray(stacked.any(axis=0), dtype=bool)
    if mode == "k_of_n":
        if k < 1:
            raise ConfigError(f"fuse: k must be >= 1 for k_of_n, got {k!r}")
        if k > len(names):
            raise ConfigError(
                f"fuse: k={k} exceeds the number of detectors ({len(names)}: {', '.join(names)})"
            )
        return np.asarray(stacked.sum(axis=0) >= k, dtype=bool)
    if mode != "weighted":
        raise ConfigError(f"fuse: unknown mode {mode!r}; expected any, k_of_n or weighted")

    weights = dict(weights or {})
    unknown = sorted(set(weights) - set(names))
    if unknown:
        raise ConfigError(f"fuse: weights name unknown detectors {unknown!r}")
    w = np.array([float(weights.get(n, 1.0)) for n in names])
    if (w < 0).any() or not np.isfinite(w).all() or w.sum() <= 0:
        raise ConfigError(f"fuse: weights must be finite, >= 0 and not all 0, got {weights!r}")
    votes = stacked.astype(float)
    ratios = scores_over_threshold or {}
    for i, name in enumerate(names):
        if name in ratios:
            r = np.asarray(ratios[name], dtype=float).reshape(-1)
            if r.shape[0] != votes.shape[1]:
                raise ConfigError(
                    f"fuse: ratios of detector {name!r} have {r.shape[0]} frames, expected {votes.shape[1]}"
                )
            votes[i] = np.clip(r / 2.0, 0.0, 1.0)  # NaN stays NaN
    present = ~np.isnan(votes)
    wsum = (w[:, None] * present).sum(axis=0)
    total = (w[:, None] * np.where(present, votes, 0.0)).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(wsum > 0, total / np.where(wsum > 0, wsum, 1.0), 0.0)
    return np.asarray((wsum > 0) & (mean >= weighted_threshold), dtype=bool)


def ratio(score: float, threshold: float) -> float:
    """How far ``score`` is past ``threshold``: ``score / threshold`` (1.0 at the threshold).

    Thresholds <= 0 (e.g. negative log-likelihoods) make a quotient meaningless;
    there the margin ``1 + score - threshold`` is used, which is also 1.0 at the
    threshold and grows with the score.
    """
    if threshold > 0:
        return float(score) / float(threshold)
    return 1.0 + float(score) - float(threshold)


def effective_scores(result: FrameResult) -> tuple[DetectorScore, ...]:
    """The frame's detector scores, plus the LLM verdict as detector ``llm`` if not already there."""
    v = result.verdict
    if v is None or result.score_of(LLM_DETECTOR) is not None:
        return result.scores
    score = float("nan") if v.score is None else float(v.score)
    return (
        *result.scores,
        DetectorScore(LLM_DETECTOR, score, LLM_THRESHOLD, v.label == "anomaly"),
    )


def _make_interval(iid: int, frames: Sequence[FrameResult]) -> Interval:
    flagged = [r for r in frames if r.fused_flag]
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
        flagged_pos = [p for p, i in enumerate(order) if results[i].fused_flag]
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
    "ratio",
]
