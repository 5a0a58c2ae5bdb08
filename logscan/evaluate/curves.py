"""Threshold-free metrics: AUROC, AUPRC and ROC curves with the thresholds' operating points.

Implemented with numpy (ties merged into one ROC point, as scikit-learn does)
so the numbers match ``sklearn.metrics`` without depending on it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from logscan.evaluate.groundtruth import LogTruth
from logscan.evaluate.protocol import in_intervals, rate, step_flags, step_scores, step_valid

#: Most points a stored ROC curve keeps (AUROC is computed on the full curve).
MAX_CURVE_POINTS = 400


def roc_curve(labels: np.ndarray, scores: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ROC points ``(fpr, tpr, thresholds)`` from (0, 0), one per distinct score, ties merged."""
    y = np.asarray(labels, dtype=bool)
    s = np.asarray(scores, dtype=float)
    order = np.argsort(-s, kind="mergesort")
    s, y = s[order], y[order]
    last = np.r_[np.flatnonzero(np.diff(s)), s.size - 1]
    tps = np.cumsum(y)[last].astype(float)
    fps = (last + 1) - tps
    pos, neg = y.sum(), (~y).sum()
    tpr = np.r_[0.0, tps] / pos if pos else np.zeros(last.size + 1)
    fpr = np.r_[0.0, fps] / neg if neg else np.zeros(last.size + 1)
    return fpr, tpr, np.r_[np.inf, s[last]]


def auroc(labels: np.ndarray, scores: np.ndarray) -> float | None:
    """Area under the ROC curve (trapezoids; ties count one half); ``None`` with one class."""
    y = np.asarray(labels, dtype=bool)
    if y.all() or not y.any():
        return None
    fpr, tpr, _ = roc_curve(y, scores)
    return float(np.sum(np.diff(fpr) * (tpr[1:] + tpr[:-1]) / 2.0))


def average_precision(labels: np.ndarray, scores: np.ndarray) -> float | None:
    """AUPRC as average precision (step-wise, like scikit-learn); ``None`` without positives."""
    y = np.asarray(labels, dtype=bool)
    if not y.any():
        return None
    s = np.asarray(scores, dtype=float)
    order = np.argsort(-s, kind="mergesort")
    s, y = s[order], y[order]
    last = np.r_[np.flatnonzero(np.diff(s)), s.size - 1]
    tps = np.cumsum(y)[last].astype(float)
    precision = tps / (last + 1)
    recall = tps / y.sum()
    return float(np.sum(np.diff(np.r_[0.0, recall]) * precision))


@dataclass(frozen=True, slots=True)
class ScoreCurve:
    """One detector's threshold-free metrics on one domain, with its operating point."""

    detector: str
    domain: str
    unit: str  # "step" or "episode"
    positives: int
    negatives: int
    auroc: float | None
    auprc: float | None
    fpr: tuple[float, ...]
    tpr: tuple[float, ...]
    op_fpr: float | None
    op_tpr: float | None
    threshold: float | None

    def to_json(self) -> dict[str, Any]:
        return {
            "detector": self.detector,
            "domain": self.domain,
            "unit": self.unit,
            "positives": self.positives,
            "negatives": self.negatives,
            "auroc": self.auroc,
            "auprc": self.auprc,
            "roc": {"fpr": list(self.fpr), "tpr": list(self.tpr)},
            "operating_point": {
                "fpr": self.op_fpr,
                "tpr": self.op_tpr,
                "threshold": self.threshold,
            },
        }


def _thin(fpr: np.ndarray, tpr: np.ndarray) -> tuple[tuple[float, ...], tuple[float, ...]]:
    if fpr.size > MAX_CURVE_POINTS:
        idx = np.unique(np.linspace(0, fpr.size - 1, MAX_CURVE_POINTS).round().astype(int))
        fpr, tpr = fpr[idx], tpr[idx]
    return tuple(round(float(v), 6) for v in fpr), tuple(round(float(v), 6) for v in tpr)


def score_curve(
    detector: str,
    domain: str,
    unit: str,
    labels: np.ndarray,
    scores: np.ndarray,
    flags: np.ndarray,
    threshold: float | None,
) -> ScoreCurve:
    """Metrics of one score against binary labels; the operating point is the flags' (FPR, TPR)."""
    y = np.asarray(labels, dtype=bool)
    f = np.asarray(flags, dtype=bool)
    fpr, tpr, _ = roc_curve(y, scores) if y.size else (np.zeros(1), np.zeros(1), None)
    pos, neg = int(y.sum()), int((~y).sum())
    thin_fpr, thin_tpr = _thin(fpr, tpr)
    return ScoreCurve(
        detector=detector,
        domain=domain,
        unit=unit,
        positives=pos,
        negatives=neg,
        auroc=auroc(y, scores) if y.size else None,
        auprc=average_precision(y, scores) if y.size else None,
        fpr=thin_fpr,
        tpr=thin_tpr,
        op_fpr=rate(int((f & ~y).sum()), neg),
        op_tpr=rate(int((f & y).sum()), pos),
        threshold=threshold,
    )


def _threshold(df: pd.DataFrame, detector: str) -> float | None:
    name = f"threshold_{detector}"
    if name not in df.columns:
        return None
    values = pd.to_numeric(df[name], errors="coerce").dropna()
    return float(values.median()) if len(values) else None


def threshold_free(
    driving: Mapping[str, tuple[pd.DataFrame, LogTruth]],
    manipulation: Mapping[str, tuple[pd.DataFrame, LogTruth]],
    detectors: Sequence[str],
) -> tuple[ScoreCurve, ...]:
    """Curves for every detector with a ``score_*`` column, per domain present.

    Driving labels each valid step by whether it lies in an anomaly interval;
    manipulation labels each episode by whether its variant is the semantic
    distractor, scored by the maximum over its steps.
    """
    curves: list[ScoreCurve] = []
    for d in detectors:
        if driving:
            frames = [steps for steps, _ in driving.values()]
            if f"score_{d}" in frames[0].columns:
                ys, ss, fs = [], [], []
                for steps, truth in driving.values():
                    ok = step_valid(steps, d)
                    ys.append(in_intervals(steps["t_ns"].to_numpy(), truth.anomaly_intervals)[ok])
                    ss.append(step_scores(steps, d)[ok])
                    fs.append(step_flags(steps, d)[ok])
                thr = _threshold(pd.concat(frames), d)
                curves.append(
                    score_curve(
                        d,
                        "driving",
                        "step",
                        np.concatenate(ys),
                        np.concatenate(ss),
                        np.concatenate(fs),
                        thr,
                    )
                )
        if manipulation:
            frames = [steps for steps, _ in manipulation.values()]
            if f"score_{d}" in frames[0].columns:
                ys2, ss2, fs2 = [], [], []
                for steps, truth in manipulation.values():
                    ok = step_valid(steps, d)
                    if not ok.any():
                        continue
                    ys2.append(truth.scenario == "semantic_distractor")
                    ss2.append(float(step_scores(steps, d)[ok].max()))
                    fs2.append(bool(step_flags(steps, d)[ok].any()))
                thr = _threshold(pd.concat(frames), d)
                curves.append(
                    score_curve(
                        d,
                        "manipulation",
                        "episode",
                        np.array(ys2, dtype=bool),
                        np.array(ss2),
                        np.array(fs2, dtype=bool),
                        thr,
                    )
                )
    return tuple(curves)


__all__ = [
    "MAX_CURVE_POINTS",
    "ScoreCurve",
    "auroc",
    "average_precision",
    "roc_curve",
    "score_curve",
    "threshold_free",
]
