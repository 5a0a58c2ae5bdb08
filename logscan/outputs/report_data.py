"""What the report shows, as plain values: the review queue, reasons, keyframes.

No markup here: the templates escape every value. :func:`reason_lines` is the
one place that decides why an interval is shown as flagged, shared by the
report and ``logscan review``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd

from logscan.outputs._names import log_page_relpath
from logscan.outputs.interval_records import is_na
from logscan.review import Review, interval_key
from logscan.scores import threshold_ratio as ratio

LLM = "llm"


def json_list(value: Any) -> list[Any]:
    """A JSON list column's value as a list (``[]`` for null, ``[text]`` for non-JSON text)."""
    if is_na(value):
        return []
    if isinstance(value, (list, tuple)):
        return list(value)
    try:
        out = json.loads(str(value))
    except json.JSONDecodeError:
        return [str(value)]
    return out if isinstance(out, list) else [out]


def reason_text(item: Any) -> str:
    """One stored reason (text, or a mapping a detector wrote) as one line of text."""
    if isinstance(item, Mapping):
        for k in ("text", "reason", "message"):
            if isinstance(item.get(k), str) and item[k]:
                return str(item[k])
        return json.dumps(item, default=str, ensure_ascii=False)
    return " ".join(str(item).split())


def log_start(frames: pd.DataFrame, log: str) -> int | None:
    sel = frames.loc[frames["log"] == log, "t_ns"] if len(frames) else pd.Series(dtype="int64")
    return int(sel.min()) if len(sel) else None


def rel_s(t_ns: Any, start: int | None) -> float:
    return (int(t_ns) - start) / 1e9 if start is not None else float("nan")


def interval_rows(frames: pd.DataFrame, iv: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The frames of interval ``iv`` (by ``interval_id``, else by log, camera and time), in time order."""
    if not len(frames):
        return []
    sel = frames[(frames["log"] == iv["log"]) & (frames["topic"] == iv["topic"])]
    return _rows_of(sel, iv)


def _rows_of(sel: pd.DataFrame, iv: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The frames of ``iv`` among ``sel``, the frames of its log and camera."""
    if "interval_id" in sel.columns:
        by_id = sel[sel["interval_id"].eq(int(iv["id"])).fillna(False).astype(bool)]
        if len(by_id):
            return list(by_id.sort_values("t_ns").to_dict("records"))
    inside = sel[(sel["t_ns"] >= int(iv["start_ns"])) & (sel["t_ns"] <= int(iv["end_ns"]))]
    return list(inside.sort_values("t_ns").to_dict("records"))


def peak_row(rows: Sequence[Mapping[str, Any]], peak_t: int) -> Mapping[str, Any]:
    return next((r for r in rows if int(r["t_ns"]) == peak_t), rows[0] if rows else {})


def llm_reasons(rows: Sequence[Mapping[str, Any]], peak_t: int) -> list[str]:
    """``object: reasoning`` of the objects the LLM called anomalous (peak frame first)."""
    order = sorted(rows, key=lambda r: int(r["t_ns"]) != peak_t)
    out: list[str] = []
    for r in order:
        for o in json_list(r.get("llm_reasoning")):
            if isinstance(o, Mapping) and o.get("anomaly"):
                line = reason_text(f"{o.get('object') or 'object'}: {o.get('reasoning') or ''}")
                if line not in out:
                    out.append(line)
    return out


def detector_scores(
    rows: Sequence[Mapping[str, Any]], detectors: Sequence[str]
) -> list[dict[str, Any]]:
    """Per detector that flagged: its largest score/threshold ratio over the interval's frames."""
    out = []
    for d in detectors:
        best: tuple[float, float, float] | None = None
        for r in rows:
            s, t, f = r.get(f"score_{d}"), r.get(f"threshold_{d}"), r.get(f"flag_{d}")
            if s is None or t is None or pd.isna(s) or pd.isna(t) or f is None or pd.isna(f):
                continue
            if not bool(f):
                continue
            q = ratio(float(s), float(t))
            if best is None or q > best[0]:
                best = (q, float(s), float(t))
        if best is not None:
            out.append({"detector": d, "ratio": best[0], "score": best[1], "threshold": best[2]})
    return sorted(out, key=lambda x: -x["ratio"])


def score_line(s: Mapping[str, Any]) -> str:
    """``knn 2.30× threshold`` (or ``embedding 0.389 > threshold 0`` where the threshold is not positive)."""
    if s["threshold"] > 0:
        return f"{s['detector']} {s['ratio']:.2f}× threshold"
    return f"{s['detector']} {s['score']:.3g} > threshold {s['threshold']:.3g}"


def reason_lines(iv: Mapping[str, Any], rows: Sequence[Mapping[str, Any]]) -> tuple[list[str], str]:
    """Why ``iv`` was flagged, and where that came from.

    The interval's stored ``reasons`` when there are any (``"detectors"``),
    else the LLM's anomalous objects (``"llm"``), else one line per detector
    that flagged with how far past its threshold it went (``"scores"``).
    ``([], "none")`` when none of those exist.
    """
    stored = [reason_text(r) for r in json_list(iv.get("reasons"))]
    stored = list(dict.fromkeys(r for r in stored if r))  # a line once, first (strongest) first
    if stored:
        return stored, "detectors"
    peak_t = int(iv["peak_t_ns"])
    llm = llm_reasons(rows, peak_t)
    if llm:
        return llm, "llm"
    dets = [d for d in json_list(iv.get("detectors")) if isinstance(d, str) and d != LLM]
    scores = detector_scores(rows, dets)
    if scores:
        return ["flagged by " + ", ".join(score_line(s) for s in scores)], "scores"
    return [], "none"


def keyframe_thumb(rows: Sequence[Mapping[str, Any]], peak_t: int) -> str | None:
    """The peak frame's thumbnail, else the nearest frame's that has one."""
    have = [r for r in rows if isinstance(r.get("thumb"), str) and r["thumb"]]
    if not have:
        return None
    return str(min(have, key=lambda r: abs(int(r["t_ns"]) - peak_t))["thumb"])


def _sort_key(iv: Mapping[str, Any]) -> tuple[float, str, int]:
    peak = iv.get("peak_score")
    p = float(peak) if peak is not None and not pd.isna(peak) else -math.inf
    return (-p, str(iv["log"]), int(iv["start_ns"]))


def queue(
    frames: pd.DataFrame,
    intervals: pd.DataFrame,
    reviews: Mapping[str, Review],
    *,
    link_prefix: str = "",
) -> list[dict[str, Any]]:
    """One row per interval, most anomalous (highest peak ratio) first."""
    if not len(intervals):
        return []
    starts = {log: log_start(frames, log) for log in set(intervals["log"].astype(str))}
    cameras = (
        {(str(k[0]), str(k[1])): g for k, g in frames.groupby(["log", "topic"], sort=False)}
        if len(frames)
        else {}
    )
    empty = frames.iloc[0:0]
    out = []
    for iv in sorted(intervals.to_dict("records"), key=_sort_key):
        log, iid = str(iv["log"]), int(iv["id"])
        start = starts.get(log)
        rows = _rows_of(cameras.get((log, str(iv["topic"])), empty), iv)
        lines, source = reason_lines(iv, rows)
        key = interval_key(log, str(iv["topic"]), int(iv["start_ns"]), int(iv["end_ns"]))
        rev = reviews.get(key)
        thumb = keyframe_thumb(rows, int(iv["peak_t_ns"]))
        out.append(
            {
                "id": iid,
                "key": key,
                "log": log,
                "topic": str(iv["topic"]),
                "log_href": link_prefix + log_page_relpath(log),
                "href": f"{link_prefix}{log_page_relpath(log)}#interval-{iid}",
                "start_ns": int(iv["start_ns"]),
                "end_ns": int(iv["end_ns"]),
                "peak_t_ns": int(iv["peak_t_ns"]),
                "start_s": rel_s(iv["start_ns"], start),
                "end_s": rel_s(iv["end_ns"], start),
                "peak_s": rel_s(iv["peak_t_ns"], start),
                "duration_s": (int(iv["end_ns"]) - int(iv["start_ns"])) / 1e9,
                "n_frames": int(iv["n_frames"]),
                "detectors": [str(d) for d in json_list(iv.get("detectors"))],
                "peak": iv.get("peak_score"),
                "reasons": lines,
                "reason_source": source,
                "thumb": None if thumb is None else link_prefix + thumb,
                "state": rev.verdict if rev else "open",
                "review": rev,
                "rows": rows,
            }
        )
    return out


#: The nominal-score histograms of "How this was judged": size in SVG units.
DIST_W, DIST_H, DIST_BASE = 280, 64, 52


def nominal_distributions(detectors: Any) -> list[dict[str, Any]]:
    """Per detector and profile of ``run.json["detectors"]`` that kept its held-out nominal
    scores, what the report draws: histogram bars (SVG geometry), the threshold's position
    (clamped to the edge, ``outside`` saying which, when it lies beyond the scores)."""
    out: list[dict[str, Any]] = []
    if not isinstance(detectors, Mapping):
        return out
    for name, by_profile in sorted(detectors.items()):
        if not isinstance(by_profile, Mapping):
            continue
        for profile, entry in sorted(by_profile.items()):
            nominal = entry.get("nominal") if isinstance(entry, Mapping) else None
            if not isinstance(nominal, Mapping) or not nominal.get("counts"):
                continue
            counts = [int(c) for c in nominal["counts"]]
            lo, hi = float(nominal["min"]), float(nominal["max"])
            thr = float(entry.get("threshold", math.nan))
            width, top = DIST_W / len(counts), max(counts) or 1
            bars = [
                (round(i * width, 2), round(DIST_BASE - c / top * (DIST_BASE - 4), 2),
                 round(max(width - 1, 0.5), 2), round(c / top * (DIST_BASE - 4), 2))
                for i, c in enumerate(counts)
                if c
            ]  # fmt: skip
            span = hi - lo
            if span > 0:
                pos = (thr - lo) / span
                outside = "above" if pos > 1 else "below" if pos < 0 else ""
            else:  # every nominal score is the same (e.g. 0: all phrases seen in fitting)
                pos = 0.0 if thr <= lo else 1.0
                outside = "above" if thr > lo else "below" if thr < lo else ""
            out.append(
                {
                    "detector": str(name),
                    "profile": str(profile),
                    "n": int(nominal.get("n", sum(counts))),
                    "min": lo,
                    "max": hi,
                    "quantile": nominal.get("quantile"),
                    "threshold": thr,
                    # the embedding's floor raised the threshold above the quantile, which was:
                    "calibrated": _number_or_none(nominal.get("calibrated")),
                    "bars": bars,
                    "tx": round(min(max(pos, 0.0), 1.0) * DIST_W, 2),
                    "outside": outside,
                    "w": DIST_W,
                    "h": DIST_H,
                    "base": DIST_BASE,
                }
            )
    return out


def _number_or_none(value: Any) -> float | None:
    try:
        return None if value is None else float(value)
    except (TypeError, ValueError):
        return None


def without_nominal(detectors: Any) -> Any:
    """``run.json["detectors"]`` without the histograms (drawn apart, not listed as values)."""
    if not isinstance(detectors, Mapping):
        return detectors
    return {
        name: {
            p: {k: v for k, v in e.items() if k != "nominal"} if isinstance(e, Mapping) else e
            for p, e in by_profile.items()
        }
        if isinstance(by_profile, Mapping)
        else by_profile
        for name, by_profile in detectors.items()
    }


__all__ = [
    "detector_scores",
    "interval_rows",
    "json_list",
    "keyframe_thumb",
    "llm_reasons",
    "log_page_relpath",
    "log_start",
    "nominal_distributions",
    "queue",
    "ratio",
    "reason_lines",
    "reason_text",
    "rel_s",
    "without_nominal",
]
