"""The whole evaluation of a run: every table, every curve, and which detector wins."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import pandas as pd

from logscan.errors import ConfigError
from logscan.evaluate.curves import ScoreCurve, threshold_free
from logscan.evaluate.groundtruth import GroundTruth, LogMatch, LogTruth, match_logs
from logscan.evaluate.protocol import (
    Column,
    Counts,
    DrivingTable,
    ManipulationTable,
    VariantStats,
    check_results,
    detector_names,
    evaluate_driving,
    evaluate_manipulation,
)


@dataclass(frozen=True, slots=True)
class EvalResult:
    """Everything ``logscan eval`` reports; :meth:`to_json` is ``eval.json``."""

    detectors: tuple[str, ...]
    match: LogMatch
    groundtruth_source: str
    driving: DrivingTable | None
    manipulation: ManipulationTable | None
    curves: tuple[ScoreCurve, ...]
    summary: Mapping[str, Any]
    run: str = ""

    def to_json(self) -> dict[str, Any]:
        driving = None
        if self.driving is not None:
            driving = {
                "columns": [
                    {
                        "key": c.key,
                        "group": c.group,
                        "scenarios": list(c.scenarios),
                        "logs": c.n_logs,
                    }
                    for c in self.driving.columns
                ],
                "groundtruth": {k: v.to_json() for k, v in self.driving.truth.items()},
                "detectors": {
                    d: {k: v.to_json() for k, v in cells.items()}
                    for d, cells in self.driving.detectors.items()
                },
            }
        manipulation = None
        if self.manipulation is not None:
            manipulation = {
                "variants": list(self.manipulation.variants),
                "detectors": {
                    d: {v: s.to_json() for v, s in cells.items()}
                    for d, cells in self.manipulation.detectors.items()
                },
            }
        return {
            "version": 1,
            "run": self.run,
            "groundtruth": {
                "source": self.groundtruth_source,
                "matched": {
                    k: {
                        "groundtruth_log": v.log,
                        "domain": v.domain,
                        "scenario": v.scenario,
                        "anomaly_intervals": [list(iv) for iv in v.anomaly_intervals],
                        "success": v.success,
                        "distractor": v.distractor,
                    }
                    for k, v in sorted(self.match.matched.items())
                },
                "matched_by_name": list(self.match.by_basename),
                "unmatched_results_logs": list(self.match.unmatched),
                "missing_from_results": list(self.match.missing),
            },
            "detectors": list(self.detectors),
            "driving": driving,
            "manipulation": manipulation,
            "threshold_free": [c.to_json() for c in self.curves],
            "summary": dict(self.summary),
        }


def _counts(d: Mapping[str, Any]) -> Counts:
    return Counts(
        tp=d["tp"],
        fn=d["fn"],
        unobserved=d["unobserved"],
        tn=d["tn"],
        fp=d["fp"],
        unobserved_steps=int(d.get("unobserved_steps", 0)),
    )


def result_from_json(data: Mapping[str, Any]) -> EvalResult:
    """Rebuild an :class:`EvalResult` from its ``eval.json`` form (the inverse of ``to_json``)."""
    if not isinstance(data, Mapping) or data.get("version") != 1:
        raise ConfigError(
            f"eval.json: unsupported version {data.get('version') if isinstance(data, Mapping) else data!r}"
        )
    try:
        gt = data["groundtruth"]
        matched = {
            log: LogTruth(
                log=m["groundtruth_log"],
                domain=m["domain"],
                scenario=m["scenario"],
                anomaly_intervals=tuple((int(a), int(b)) for a, b in m["anomaly_intervals"]),
                success=m["success"],
                distractor=m["distractor"],
            )
            for log, m in gt["matched"].items()
        }
        match = LogMatch(
            matched=matched,
            unmatched=tuple(gt["unmatched_results_logs"]),
            missing=tuple(gt["missing_from_results"]),
            by_basename=tuple(gt["matched_by_name"]),
        )
        driving = None
        if data["driving"] is not None:
            dj = data["driving"]
            driving = DrivingTable(
                columns=tuple(
                    Column(c["key"], c["group"], tuple(c["scenarios"]), int(c["logs"]))
                    for c in dj["columns"]
                ),
                truth={k: _counts(v) for k, v in dj["groundtruth"].items()},
                detectors={
                    d: {k: _counts(v) for k, v in cells.items()}
                    for d, cells in dj["detectors"].items()
                },
            )
        manipulation = None
        if data["manipulation"] is not None:
            mj = data["manipulation"]
            manipulation = ManipulationTable(
                variants=tuple(mj["variants"]),
                detectors={
                    d: {
                        v: VariantStats(int(s["episodes"]), int(s["detected"]), s["confusion"])
                        for v, s in cells.items()
                    }
                    for d, cells in mj["detectors"].items()
                },
            )
        curves = tuple(
            ScoreCurve(
                detector=c["detector"],
                domain=c["domain"],
                unit=c["unit"],
                positives=int(c["positives"]),
                negatives=int(c["negatives"]),
                auroc=c["auroc"],
                auprc=c["auprc"],
                fpr=tuple(c["roc"]["fpr"]),
                tpr=tuple(c["roc"]["tpr"]),
                op_fpr=c["operating_point"]["fpr"],
                op_tpr=c["operating_point"]["tpr"],
                threshold=c["operating_point"]["threshold"],
            )
            for c in data["threshold_free"]
        )
        return EvalResult(
            detectors=tuple(data["detectors"]),
            match=match,
            groundtruth_source=gt["source"],
            driving=driving,
            manipulation=manipulation,
            curves=curves,
            summary=dict(data["summary"]),
            run=data.get("run", ""),
        )
    except (KeyError, TypeError, ValueError) as err:
        raise ConfigError(
            f"eval.json: malformed evaluation result: {type(err).__name__} {err}"
        ) from err


def _ranking(values: Mapping[str, float | None], criterion: str) -> dict[str, Any] | None:
    """Best detector, the ones tied with it, and its margin over the next-best one.

    Ties keep detector order, so a single detector ranks ahead of ``fused``
    when fusing adds nothing.
    """
    ranked = sorted(((d, v) for d, v in values.items() if v is not None), key=lambda x: -x[1])
    if not ranked:
        return None
    top = ranked[0][1]
    tied = [d for d, v in ranked[1:] if abs(v - top) < 1e-9]
    rest = [(d, v) for d, v in ranked[1:] if abs(v - top) >= 1e-9]
    return {
        "criterion": criterion,
        "best": ranked[0][0],
        "value": top,
        "tied_with": tied,
        "runner_up": rest[0][0] if rest else None,
        "margin": top - rest[0][1] if rest else None,
        "ranking": [[d, v] for d, v in ranked],
    }


def summarize(
    driving: DrivingTable | None,
    manipulation: ManipulationTable | None,
    curves: Sequence[ScoreCurve],
) -> dict[str, Any]:
    """Which detector does best, by how much: balanced accuracy, rate gap, AUROC."""
    out: dict[str, Any] = {}
    if driving is not None:
        bal: dict[str, float | None] = {}
        for d, counts in driving.detectors.items():
            c = counts["total"]
            bal[d] = (c.tpr + c.tnr) / 2 if c.tpr is not None and c.tnr is not None else None
        out["driving"] = _ranking(bal, "balanced accuracy (TPR + TNR) / 2, Total column")
    if manipulation is not None:
        gap: dict[str, float | None] = {}
        for d, cells in manipulation.detectors.items():
            sem = cells["semantic_distractor"].rate if "semantic_distractor" in cells else None
            neu = cells["neutral_distractor"].rate if "neutral_distractor" in cells else None
            gap[d] = sem - neu if sem is not None and neu is not None else None
        out["manipulation"] = _ranking(gap, "semantic minus neutral distractor detection rate")
    for domain in ("driving", "manipulation"):
        aucs = {c.detector: c.auroc for c in curves if c.domain == domain}
        if aucs:
            out[f"{domain}_auroc"] = _ranking(aucs, f"AUROC ({domain})")
    return out


def evaluate(
    results: pd.DataFrame,
    truth: GroundTruth,
    *,
    detectors: Sequence[str] | None = None,
    run: str = "",
) -> EvalResult:
    """Evaluate every detector of ``results`` against ``truth`` (logs matched by path/name)."""
    check_results(results, run or "results")
    names = tuple(detectors) if detectors is not None else detector_names(results)
    for d in names:
        if f"flag_{d}" not in results.columns:
            raise ConfigError(f"{run or 'results'!r}: no flag_{d} column for detector {d!r}")
    match = match_logs(results["log"].astype(str).unique(), truth)
    driving: dict[str, tuple[pd.DataFrame, LogTruth]] = {}
    manipulation: dict[str, tuple[pd.DataFrame, LogTruth]] = {}
    for log, steps in results.groupby(results["log"].astype(str), sort=True):
        lt = match.matched.get(str(log))
        if lt is None:
            continue
        steps = steps.sort_values("t_ns", kind="mergesort")
        (driving if lt.domain == "driving" else manipulation)[str(log)] = (steps, lt)
    drive_table = evaluate_driving(driving, names) if driving else None
    manip_table = evaluate_manipulation(manipulation, names) if manipulation else None
    curves = threshold_free(driving, manipulation, names)
    return EvalResult(
        detectors=names,
        match=match,
        groundtruth_source=truth.source,
        driving=drive_table,
        manipulation=manip_table,
        curves=curves,
        summary=summarize(drive_table, manip_table, curves),
        run=run,
    )


__all__ = ["EvalResult", "evaluate", "result_from_json", "summarize"]
