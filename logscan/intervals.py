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
from collections.abc import Collection, Mapping, Sequence
from typing import Literal

import numpy as np

from logscan.errors import ConfigError
from logscan.records import DetectorScore, FrameResult, Interval, Verdict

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


def fuse_observed(
    flags: Mapping[str, np.ndarray],
    observed: Mapping[str, np.ndarray],
    scores_over_threshold: Mapping[str, np.ndarray] | None = None,
    *,
    mode: Literal["any", "k_of_n", "weighted"] = "any",
    k: int = 2,
    weights: Mapping[str, float] | None = None,
    weighted_threshold: float = 0.5,
) -> list[bool | None]:
    """:func:`fuse` over the detectors that *observed* each frame; ``None`` where none did.

    ``observed[d]`` marks the frames detector ``d`` scored (a finite score, or a
    determined LLM verdict). A detector that did not observe a frame neither flags
    it nor votes on it (its flag counts as not raised, its ratio as missing); the
    fused flag of a frame no fused detector observed is ``None`` (unobserved), never
    ``False``: logscan does not call a frame normal that nothing looked at.
    """
    names = list(flags)
    if not names:
        raise ConfigError("fuse_observed: no detector flags given; nothing to fuse")
    n = len(np.asarray(flags[names[0]]).reshape(-1))
    seen = np.zeros(n, dtype=bool)
    masked: dict[str, np.ndarray] = {}
    ratios: dict[str, np.ndarray] = {}
    for d in names:
        ok = np.asarray(observed[d], dtype=bool).reshape(-1)
        if ok.shape[0] != n:
            raise ConfigError(
                f"fuse_observed: observed mask of detector {d!r} has {ok.shape[0]} frames, expected {n}"
            )
        seen |= ok
        masked[d] = np.asarray(flags[d], dtype=bool).reshape(-1) & ok
        if scores_over_threshold is not None and d in scores_over_threshold:
            r = np.asarray(scores_over_threshold[d], dtype=float).reshape(-1)
        else:  # a hard vote (1 or 0) that can still be left out where unobserved
            r = masked[d].astype(float) * 2.0
        ratios[d] = np.where(ok, r, np.nan)
    fused = fuse(
        masked,
        ratios,
        mode=mode,
        k=k,
        weights=weights,
        weighted_threshold=weighted_threshold,
    )
    return [bool(f) if s else None for f, s in zip(fused, seen, strict=True)]


def fuse_frames(
    scores: Sequence[Mapping[str, float]],
    no_source: Sequence[bool],
    verdicts: Sequence[Verdict | None],
    thresholds: Mapping[str, float],
    *,
    fused: Sequence[str],
    image_detectors: Sequence[str] = (),
    known: Collection[str] = (),
    mode: Literal["any", "k_of_n", "weighted"] = "any",
    k: int = 2,
    weights: Mapping[str, float] | None = None,
    weighted_threshold: float = 0.5,
) -> tuple[list[tuple[DetectorScore, ...]], list[bool | None]]:
    """Per frame, the detector scores it got and its fused flag (``None``: unobserved).

    ``scores[i]`` maps detector names (those of ``thresholds``) to frame ``i``'s raw
    score (NaN: not scored); ``fused`` names the fused detectors (``llm`` among them
    where the LLM fuses). The observers of a frame are the fused detectors that
    scored it: a finite score, or for ``llm`` a verdict of ``normal`` / ``anomaly``
    (never ``undetermined``, never a frame it was not asked about). For a
    ``no_source`` frame (its camera has no perception) the ``image_detectors`` join
    the fused set, so a camera-only log is judged from its pixels. The fused flag
    is the fusion rule over the observers (:func:`fuse_observed`), ``None`` where
    none observed the frame. A ``weights`` entry naming a fused detector a frame
    lacks is dropped for it; one naming a detector not in ``known`` still fails.
    """
    n = len(scores)
    flags: dict[str, np.ndarray] = {}
    ratios: dict[str, np.ndarray] = {}
    valid: dict[str, np.ndarray] = {}
    per_frame: list[list[DetectorScore]] = [[] for _ in range(n)]
    for d, thr in thresholds.items():
        s = np.array([row.get(d, np.nan) for row in scores], dtype=np.float64)
        ok = ~np.isnan(s)
        f = np.nan_to_num(s, nan=-np.inf) > thr
        flags[d], ratios[d], valid[d] = f, s / thr if thr else s, ok
        for i in np.flatnonzero(ok).tolist():
            per_frame[i].append(DetectorScore(d, float(s[i]), float(thr), bool(f[i])))
    if LLM_DETECTOR in fused:
        valid[LLM_DETECTOR] = np.array(
            [v is not None and v.label in ("normal", "anomaly") for v in verdicts], dtype=bool
        )
        flags[LLM_DETECTOR] = np.array(
            [v is not None and v.label == "anomaly" for v in verdicts], dtype=bool
        )
        ratios[LLM_DETECTOR] = np.array(
            [np.nan if v is None or v.score is None else v.score / LLM_THRESHOLD for v in verdicts],
            dtype=np.float64,
        )
    base = [d for d in fused if d in flags]
    extra = [d for d in image_detectors if d in flags and d not in base]
    groups: dict[tuple[str, ...], list[int]] = {}
    for i in range(n):
        groups.setdefault(tuple(base + extra if no_source[i] else base), []).append(i)
    out: list[bool | None] = [None] * n
    known_names = {*known, *thresholds, *fused}
    for names, idx in groups.items():
        if not names:
            continue  # no fused detector at all: these frames stay unobserved
        sel = np.array(idx, dtype=np.int64)
        w = {d: x for d, x in (weights or {}).items() if d in names or d not in known_names}
        got = fuse_observed(
            {d: flags[d][sel] for d in names},
            {d: valid[d][sel] for d in names},
            {d: ratios[d][sel] for d in names},
            mode=mode,
            k=k if set(names) <= set(base) else min(k, len(names)),
            weights=w or None,
            weighted_threshold=weighted_threshold,
        )
        for i, flag in zip(idx, got, strict=True):
            out[i] = flag
    return [tuple(p) for p in per_frame], out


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
