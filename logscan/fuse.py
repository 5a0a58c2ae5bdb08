"""Fusion: per-detector scores and the LLM verdict -> one flag per frame.

The one home of the rules every output shares:

* the LLM monitor counts as a detector named ``llm`` (score ``Verdict.score``,
  threshold :data:`LLM_THRESHOLD`, flag ``label == "anomaly"``) unless the frame
  already carries a ``DetectorScore`` of that name (:func:`llm_score`,
  :func:`effective_scores`);
* how far a score is past its threshold (:func:`ratio`, :func:`ratios`), used by
  weighted fusion's soft votes and by an interval's peak alike;
* the fusion modes (:func:`fuse`), fusion over the detectors that observed a frame
  (:func:`fuse_observed`) and per frame (:func:`fuse_frames`).

Pure functions over arrays and records; no stage, no I/O.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from typing import Literal

import numpy as np

from logscan.errors import ConfigError
from logscan.records import DetectorScore, FrameResult, Verdict
from logscan.scores import threshold_ratio

#: The name under which the LLM monitor's verdict appears among the detectors.
LLM_DETECTOR = "llm"
#: The fixed threshold on ``Verdict.score`` (a probability of "anomaly").
LLM_THRESHOLD = 0.5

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
    ratio_of: dict[str, np.ndarray] = {}
    valid: dict[str, np.ndarray] = {}
    per_frame: list[list[DetectorScore]] = [[] for _ in range(n)]
    for d, thr in thresholds.items():
        s = np.array([row.get(d, np.nan) for row in scores], dtype=np.float64)
        ok = ~np.isnan(s)
        f = np.nan_to_num(s, nan=-np.inf) > thr
        flags[d], ratio_of[d], valid[d] = f, ratios(s, thr), ok
        for j in np.flatnonzero(ok).tolist():
            per_frame[j].append(DetectorScore(d, float(s[j]), float(thr), bool(f[j])))
    if LLM_DETECTOR in fused:
        valid[LLM_DETECTOR] = np.array(
            [v is not None and v.label in ("normal", "anomaly") for v in verdicts], dtype=bool
        )
        flags[LLM_DETECTOR] = np.array(
            [v is not None and v.label == "anomaly" for v in verdicts], dtype=bool
        )
        ratio_of[LLM_DETECTOR] = np.array(
            [
                np.nan if v is None or v.score is None else ratio(v.score, LLM_THRESHOLD)
                for v in verdicts
            ],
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
            {d: ratio_of[d][sel] for d in names},
            mode=mode,
            k=k if set(names) <= set(base) else min(k, len(names)),
            weights=w or None,
            weighted_threshold=weighted_threshold,
        )
        for frame, flag in zip(idx, got, strict=True):
            out[frame] = flag
    return [tuple(p) for p in per_frame], out


def ratio(score: float, threshold: float) -> float:
    """How far ``score`` is past ``threshold`` (:func:`~logscan.records.threshold_ratio`)."""
    return threshold_ratio(float(score), float(threshold))


def ratios(scores: np.ndarray, threshold: float) -> np.ndarray:
    """:func:`ratio` over an array of scores (NaN stays NaN)."""
    return threshold_ratio(np.asarray(scores, dtype=np.float64), float(threshold))


def llm_score(verdict: Verdict) -> DetectorScore:
    """The LLM verdict as detector ``llm``: score ``Verdict.score``, threshold 0.5."""
    score = float("nan") if verdict.score is None else float(verdict.score)
    return DetectorScore(LLM_DETECTOR, score, LLM_THRESHOLD, verdict.label == "anomaly")


def effective_scores(result: FrameResult) -> tuple[DetectorScore, ...]:
    """The frame's detector scores, plus the LLM verdict as detector ``llm`` if not already there."""
    v = result.verdict
    if v is None or result.score_of(LLM_DETECTOR) is not None:
        return result.scores
    return (*result.scores, llm_score(v))


__all__ = [
    "LLM_DETECTOR",
    "LLM_THRESHOLD",
    "FuseMode",
    "effective_scores",
    "fuse",
    "fuse_frames",
    "fuse_observed",
    "llm_score",
    "ratio",
    "ratios",
]
