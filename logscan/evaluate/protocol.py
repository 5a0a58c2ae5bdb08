"""The paper's evaluation protocol over a scan's per-frame results.

Driving (Tables 1 and 3 of Elhafsi et al.): each ground-truth anomaly interval
of a log is one true positive when any sampled step inside it is flagged, else
one false negative; every sampled step outside all anomaly intervals is one
true negative or false positive. An interval that contains no sampled step is
*unobserved*: counted apart, neither TP nor FN. A step a detector did not
observe (no score, e.g. a text detector on a frame no perception described, or
a null fused flag) counts neither as TN nor as FP but apart, in
``unobserved_steps``; an interval none of whose steps it observed is
unobserved for it. Manipulation (Tables 5 and 6):
an episode is detected when any of its steps is flagged; detection rates per
task variant and a detected/missed x success/failure confusion. Pure: a results
DataFrame and ground truth in, records out.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import pandas as pd

from logscan.errors import ConfigError
from logscan.evaluate.groundtruth import MANIPULATION_SCENARIOS, LogTruth

#: The paper's driving scenario columns, in table order.
NOMINAL_SCENARIOS = ("nominal_stop_sign", "nominal_traffic_light")
ANOMALOUS_SCENARIOS = ("anomalous_stop_sign", "anomalous_traffic_light", "strange_object")

Group = Literal["nominal", "anomalous", "total"]


# -- counting ------------------------------------------------------------------


def rate(num: int, den: int) -> float | None:
    """``num / den``, or ``None`` (the paper's N/A) when ``den`` is zero."""
    return num / den if den else None


@dataclass(frozen=True, slots=True)
class Counts:
    """Interval-level TP/FN and step-level TN/FP of one table cell."""

    tp: int = 0
    fn: int = 0
    unobserved: int = 0
    tn: int = 0
    fp: int = 0
    #: Sampled steps outside anomaly intervals the detector did not observe.
    unobserved_steps: int = 0

    @property
    def anomalies(self) -> int:
        """Observed anomaly intervals (the paper's "semantic anomalies" row)."""
        return self.tp + self.fn

    @property
    def nominal(self) -> int:
        """Sampled steps outside anomaly intervals ("nominal observations")."""
        return self.tn + self.fp

    @property
    def tpr(self) -> float | None:
        return rate(self.tp, self.anomalies)

    @property
    def fnr(self) -> float | None:
        return rate(self.fn, self.anomalies)

    @property
    def tnr(self) -> float | None:
        return rate(self.tn, self.nominal)

    @property
    def fpr(self) -> float | None:
        return rate(self.fp, self.nominal)

    def __add__(self, other: Counts) -> Counts:
        return Counts(
            self.tp + other.tp,
            self.fn + other.fn,
            self.unobserved + other.unobserved,
            self.tn + other.tn,
            self.fp + other.fp,
            self.unobserved_steps + other.unobserved_steps,
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "anomalies": self.anomalies,
            "nominal": self.nominal,
            "tp": self.tp,
            "fn": self.fn,
            "unobserved": self.unobserved,
            "unobserved_steps": self.unobserved_steps,
            "tn": self.tn,
            "fp": self.fp,
            "tpr": self.tpr,
            "fnr": self.fnr,
            "tnr": self.tnr,
            "fpr": self.fpr,
        }


def in_intervals(t_ns: np.ndarray, intervals: Sequence[tuple[int, int]]) -> np.ndarray:
    """Boolean mask of steps with ``start_ns <= t_ns <= end_ns`` for some interval."""
    t = np.asarray(t_ns, dtype=np.int64)
    mask = np.zeros(t.shape, dtype=bool)
    for start, end in intervals:
        mask |= (t >= start) & (t <= end)
    return mask


def count_log(
    t_ns: np.ndarray,
    flags: np.ndarray,
    intervals: Sequence[tuple[int, int]],
    valid: np.ndarray | None = None,
) -> Counts:
    """Apply the driving protocol to one log's sampled steps.

    ``valid`` marks steps the detector produced a score for; invalid steps
    count neither inside nor outside intervals (an interval whose steps are
    all invalid is unobserved for that detector).
    """
    t = np.asarray(t_ns, dtype=np.int64)
    f = np.asarray(flags, dtype=bool)
    ok = np.ones(t.shape, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    if not (t.shape == f.shape == ok.shape):
        raise ConfigError(
            f"count_log: t_ns, flags and valid differ in shape: {t.shape}, {f.shape}, {ok.shape}"
        )
    tp = fn = unobserved = 0
    for start, end in intervals:
        inside = (t >= start) & (t <= end) & ok
        if not inside.any():
            unobserved += 1
        elif f[inside].any():
            tp += 1
        else:
            fn += 1
    out_all = ~in_intervals(t, intervals)
    outside = out_all & ok
    fp = int((f & outside).sum())
    tn = int(outside.sum()) - fp
    unseen = int((out_all & ~ok).sum())
    return Counts(tp=tp, fn=fn, unobserved=unobserved, tn=tn, fp=fp, unobserved_steps=unseen)


# -- results frames --------------------------------------------------------------


def detector_names(results: pd.DataFrame) -> tuple[str, ...]:
    """Detectors of a results frame: the suffixes of its ``flag_*`` columns, fused last."""
    names = sorted(c[len("flag_") :] for c in results.columns if str(c).startswith("flag_"))
    if "fused" in names:
        names.remove("fused")
        names.append("fused")
    return tuple(names)


def step_flags(df: pd.DataFrame, detector: str) -> np.ndarray:
    col = df[f"flag_{detector}"]
    return np.asarray(col.fillna(False).astype(bool).to_numpy(), dtype=bool)


def step_valid(df: pd.DataFrame, detector: str) -> np.ndarray:
    """Steps the detector observed: a score, or (``fused``, no score column) a non-null flag."""
    name = f"score_{detector}"
    if name in df.columns:
        return np.asarray(pd.to_numeric(df[name], errors="coerce").notna().to_numpy(), dtype=bool)
    flag = f"flag_{detector}"
    if flag in df.columns:
        return ~np.asarray(df[flag].isna().to_numpy(), dtype=bool)
    return np.ones(len(df), dtype=bool)


def step_scores(df: pd.DataFrame, detector: str) -> np.ndarray:
    """The detector's scores as floats (NaN when missing)."""
    return np.asarray(
        pd.to_numeric(df[f"score_{detector}"], errors="coerce").to_numpy(), dtype=float
    )


def check_results(results: pd.DataFrame, source: str = "results") -> None:
    """Raise :class:`ConfigError` unless the frame has the columns evaluation reads."""
    missing = [c for c in ("log", "t_ns") if c not in results.columns]
    if missing:
        raise ConfigError(f"{source!r}: results lack column(s) {missing}")
    if not detector_names(results):
        raise ConfigError(f"{source!r}: results have no flag_<detector> columns")


# -- driving ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Column:
    """One column of the driving table: a scenario, a group total or the grand total."""

    key: str
    group: Group
    scenarios: tuple[str, ...]
    n_logs: int = 0


@dataclass(frozen=True, slots=True)
class DrivingTable:
    """Tables 1/3: per column, ground-truth counts and each detector's counts."""

    columns: tuple[Column, ...]
    truth: Mapping[str, Counts]
    detectors: Mapping[str, Mapping[str, Counts]]


def driving_columns(
    scenarios: Iterable[str], logs_per_scenario: Mapping[str, int]
) -> tuple[Column, ...]:
    """Paper columns plus any unknown scenario (``nominal_*`` joins the nominal group)."""
    seen = set(scenarios)
    extra_nom = sorted(s for s in seen if s.startswith("nominal") and s not in NOMINAL_SCENARIOS)
    extra_anom = sorted(
        s for s in seen if not s.startswith("nominal") and s not in ANOMALOUS_SCENARIOS
    )
    nominal = (*NOMINAL_SCENARIOS, *extra_nom)
    anomalous = (*ANOMALOUS_SCENARIOS, *extra_anom)

    def col(key: str, group: Group, members: tuple[str, ...]) -> Column:
        return Column(key, group, members, sum(logs_per_scenario.get(s, 0) for s in members))

    return (
        *(col(s, "nominal", (s,)) for s in nominal),
        col("nominal_total", "total", nominal),
        *(col(s, "anomalous", (s,)) for s in anomalous),
        col("anomalous_total", "total", anomalous),
        col("total", "total", (*nominal, *anomalous)),
    )


def evaluate_driving(
    logs: Mapping[str, tuple[pd.DataFrame, LogTruth]], detectors: Sequence[str]
) -> DrivingTable:
    """Apply the driving protocol to every driving log and aggregate per column."""
    per_scenario: dict[str, int] = {}
    truth_by: dict[str, Counts] = {}
    det_by: dict[str, dict[str, Counts]] = {d: {} for d in detectors}
    for steps, truth in logs.values():
        s = truth.scenario
        per_scenario[s] = per_scenario.get(s, 0) + 1
        t = steps["t_ns"].to_numpy()
        none = np.zeros(len(steps), dtype=bool)
        truth_by[s] = truth_by.get(s, Counts()) + count_log(t, none, truth.anomaly_intervals)
        for d in detectors:
            c = count_log(t, step_flags(steps, d), truth.anomaly_intervals, step_valid(steps, d))
            det_by[d][s] = det_by[d].get(s, Counts()) + c
    columns = driving_columns(per_scenario, per_scenario)

    def agg(cells: Mapping[str, Counts]) -> dict[str, Counts]:
        return {
            c.key: sum((cells.get(s, Counts()) for s in c.scenarios), Counts()) for c in columns
        }

    return DrivingTable(
        columns=columns,
        truth=agg(truth_by),
        detectors={d: agg(det_by[d]) for d in detectors},
    )


# -- manipulation -------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class VariantStats:
    """Table 5 cell (detection rate) and Table 6 block (confusion) of one variant."""

    episodes: int = 0
    detected: int = 0
    confusion: Mapping[str, Mapping[str, int]] = field(default_factory=dict)

    @property
    def rate(self) -> float | None:
        return rate(self.detected, self.episodes)

    def to_json(self) -> dict[str, Any]:
        return {
            "episodes": self.episodes,
            "detected": self.detected,
            "rate": self.rate,
            "confusion": {k: dict(v) for k, v in self.confusion.items()},
        }


@dataclass(frozen=True, slots=True)
class ManipulationTable:
    """Per detector and task variant: episodes, detections and outcome confusion."""

    variants: tuple[str, ...]
    detectors: Mapping[str, Mapping[str, VariantStats]]


def _outcome(success: bool | None) -> str:
    return "unknown" if success is None else ("success" if success else "failure")


def evaluate_manipulation(
    logs: Mapping[str, tuple[pd.DataFrame, LogTruth]], detectors: Sequence[str]
) -> ManipulationTable:
    """Per episode, detected = any valid step flagged; aggregate per variant.

    An episode on which a detector scored no step (it does not run in that domain,
    or a cascade never asked it) is left out of that detector's counts.
    """
    present = {t.scenario for _, t in logs.values()}
    variants = (
        *(v for v in MANIPULATION_SCENARIOS if v in present),
        *sorted(present - set(MANIPULATION_SCENARIOS)),
    )
    table: dict[str, dict[str, VariantStats]] = {}
    for d in detectors:
        cells: dict[str, dict[str, Any]] = {
            v: {"episodes": 0, "detected": 0, "confusion": {}} for v in variants
        }
        for steps, truth in logs.values():
            valid = step_valid(steps, d)
            if not valid.any():  # the detector did not run on this episode: unobserved
                continue
            hit = bool((step_flags(steps, d) & valid).any())
            cell = cells[truth.scenario]
            cell["episodes"] += 1
            cell["detected"] += int(hit)
            block = cell["confusion"].setdefault(
                _outcome(truth.success), {"detected": 0, "missed": 0}
            )
            block["detected" if hit else "missed"] += 1
        table[d] = {v: VariantStats(**c) for v, c in cells.items()}
    return ManipulationTable(variants=variants, detectors=table)


__all__ = [
    "ANOMALOUS_SCENARIOS",
    "NOMINAL_SCENARIOS",
    "Column",
    "Counts",
    "DrivingTable",
    "ManipulationTable",
    "VariantStats",
    "check_results",
    "count_log",
    "detector_names",
    "driving_columns",
    "evaluate_driving",
    "evaluate_manipulation",
    "in_intervals",
    "rate",
    "step_flags",
    "step_scores",
    "step_valid",
]
