"""The results and intervals tables: FrameResult/Interval <-> pandas <-> parquet.

One row per sampled frame (``results.parquet``) and one per interval
(``intervals.parquet``). Nested values (objects, context, LLM reasoning,
interval detectors and reasons) are JSON strings, so that every export format
(CSV included) holds them losslessly. Per detector ``d`` there are
``score_<d>`` (float, NaN where it did not run), ``threshold_<d>`` and
``flag_<d>`` (nullable boolean: null where the detector did not score the
frame). ``reasons`` (per frame and per interval) is a JSON list of
:meth:`~logscan.records.Reason.to_json` objects: why each detector that flagged
the frame did, and the LLM's anomalous objects; an interval's are the union of
its frames', strongest first. ``description_state`` says what the describer could see
(``described``, ``empty``, ``unmatched``, ``no_source``) and
``perception_topic`` which topic described the frame; ``flag_fused`` is a
nullable boolean, null where no fused detector observed the frame. The LLM appears as detector ``llm`` whenever a
verdict exists (score ``Verdict.score``, threshold 0.5, flag ``label ==
"anomaly"``), unless the frame already carries a ``DetectorScore`` named
``llm``, which then wins. :func:`results_from_frame` inverts
:func:`results_frame` exactly.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from logscan._io import atomic_path
from logscan.errors import OutputError
from logscan.fuse import LLM_DETECTOR, effective_scores, llm_score
from logscan.outputs.interval_records import dumps as _dumps
from logscan.outputs.interval_records import interval_of, reasons_from_json, reasons_json
from logscan.outputs.interval_records import is_na as _na
from logscan.records import (
    DetectorScore,
    FrameResult,
    Interval,
    ObjectVerdict,
    SceneDescription,
    SceneObject,
    Verdict,
)

#: Leading columns of the results table, in order.
BASE_COLUMNS = (
    "log",
    "topic",
    "t_ns",
    "digest",
    "description",
    "describer",
    "description_state",
    "perception_topic",
    "description_t_ns",
    "objects",
    "context",
)
#: Base columns older runs may lack (read back as ``described`` / no topic / no reasons).
OPTIONAL_COLUMNS = ("description_state", "perception_topic", "reasons")
#: Trailing columns of the results table, in order.
LLM_COLUMNS = (
    "llm_label",
    "llm_score",
    "llm_reasoning",
    "llm_model",
    "llm_backend",
    "llm_raw",
    "llm_error",
    "llm_cached",
)
TAIL_COLUMNS = ("flag_fused", "interval_id", "reasons")
INTERVAL_COLUMNS = (
    "id",
    "log",
    "topic",
    "start_ns",
    "end_ns",
    "duration_s",
    "n_frames",
    "detectors",
    "peak_t_ns",
    "peak_score",
    "reasons",
)
#: Columns holding JSON text (decoded by the JSON export).
JSON_COLUMNS = ("objects", "context", "llm_reasoning", "detectors", "reasons")


def frame_scores(r: FrameResult) -> list[DetectorScore]:
    """The frame's scores plus the LLM verdict as detector ``llm`` (unless already present)."""
    return list(effective_scores(r))


def _object_json(o: SceneObject) -> dict[str, Any]:
    d: dict[str, Any] = {
        "label": o.label,
        "predicate": o.predicate,
        "box": None if o.box is None else [float(x) for x in o.box],
        "score": o.score,
    }
    if o.attributes:
        d["attributes"] = dict(o.attributes)
    if o.track_id is not None:
        d["track_id"] = o.track_id
    return d


def detector_order(names: Iterable[str]) -> list[str]:
    """The order of a results table's detector columns: sorted, the LLM last."""
    seen = set(names)
    ordered = sorted(n for n in seen if n != LLM_DETECTOR)
    return [*ordered, LLM_DETECTOR] if LLM_DETECTOR in seen else ordered


def _names_in_order(results: Sequence[FrameResult]) -> list[str]:
    return detector_order(s.detector for r in results for s in frame_scores(r))


def results_frame(results: Sequence[FrameResult]) -> pd.DataFrame:
    """One row per frame result; see the module docstring for the columns."""
    names = _names_in_order(results)
    cols: dict[str, list[Any]] = {c: [] for c in BASE_COLUMNS}
    for d in names:
        cols[f"score_{d}"], cols[f"threshold_{d}"], cols[f"flag_{d}"] = [], [], []
    for c in (*LLM_COLUMNS, *TAIL_COLUMNS):
        cols[c] = []
    for r in results:
        desc = r.description
        cols["log"].append(r.log)
        cols["topic"].append(r.topic)
        cols["t_ns"].append(int(r.t_ns))
        cols["digest"].append(r.digest)
        cols["description"].append(None if desc is None else desc.text)
        cols["describer"].append(None if desc is None else desc.source)
        cols["description_state"].append(None if desc is None else desc.state)
        cols["perception_topic"].append(None if desc is None else desc.topic)
        cols["description_t_ns"].append(None if desc is None else desc.t_ns)
        cols["objects"].append(
            None if desc is None else _dumps([_object_json(o) for o in desc.objects])
        )
        cols["context"].append(None if desc is None else _dumps(dict(desc.context)))
        by_name = {s.detector: s for s in frame_scores(r)}
        for d in names:
            s = by_name.get(d)
            cols[f"score_{d}"].append(float("nan") if s is None else float(s.score))
            cols[f"threshold_{d}"].append(float("nan") if s is None else float(s.threshold))
            cols[f"flag_{d}"].append(None if s is None else bool(s.flag))
        v = r.verdict
        cols["llm_label"].append(None if v is None else v.label)
        cols["llm_score"].append(float("nan") if v is None or v.score is None else float(v.score))
        cols["llm_reasoning"].append(
            None
            if v is None
            else _dumps(
                [
                    {"object": o.object, "reasoning": o.reasoning, "anomaly": o.anomaly}
                    for o in v.objects
                ]
            )
        )
        cols["llm_model"].append(None if v is None else v.model)
        cols["llm_backend"].append(None if v is None else v.backend)
        cols["llm_raw"].append(None if v is None else v.raw)
        cols["llm_error"].append(None if v is None else v.error)
        cols["llm_cached"].append(None if v is None else bool(v.cached))
        cols["flag_fused"].append(None if r.fused_flag is None else bool(r.fused_flag))
        cols["interval_id"].append(r.interval_id)
        cols["reasons"].append(reasons_json(r.reasons))
    df = pd.DataFrame(cols)
    df["t_ns"] = df["t_ns"].astype("int64")
    df["description_t_ns"] = df["description_t_ns"].astype("Int64")
    df["interval_id"] = df["interval_id"].astype("Int64")
    df["flag_fused"] = df["flag_fused"].astype("boolean")
    df["llm_cached"] = df["llm_cached"].astype("boolean")
    df["llm_score"] = df["llm_score"].astype("float64")
    for d in names:
        df[f"score_{d}"] = df[f"score_{d}"].astype("float64")
        df[f"threshold_{d}"] = df[f"threshold_{d}"].astype("float64")
        df[f"flag_{d}"] = df[f"flag_{d}"].astype("boolean")
    for c in ("log", "topic", "digest", "description", "describer", "description_state",
              "perception_topic", "objects", "context", "llm_label", "llm_reasoning", "llm_model", "llm_backend", "llm_raw", "llm_error", "reasons"):  # fmt: skip
        df[c] = df[c].astype("string")
    return df


def detector_names(df: pd.DataFrame) -> list[str]:
    """The detectors of a results table (``llm`` included when present), in column order."""
    return [c[len("score_") :] for c in df.columns if c.startswith("score_")]


def _opt(value: Any) -> Any:
    return None if _na(value) else value


def _description(row: Any) -> SceneDescription | None:
    if _na(row["objects"]):
        return None
    objects = tuple(
        SceneObject(
            label=o["label"],
            predicate=o.get("predicate", ""),
            box=None if o.get("box") is None else tuple(float(x) for x in o["box"]),  # type: ignore[arg-type]
            score=o.get("score"),
            attributes=dict(o.get("attributes", {})),
            track_id=o.get("track_id"),
        )
        for o in json.loads(row["objects"])
    )
    context = {} if _na(row["context"]) else json.loads(row["context"])
    t = _opt(row["description_t_ns"])
    state = _opt(row.get("description_state"))
    topic = _opt(row.get("perception_topic"))
    return SceneDescription(
        objects=objects,
        source=str(_opt(row["describer"]) or ""),
        context=context,
        t_ns=None if t is None else int(t),
        state=str(state) if state is not None else "described",  # type: ignore[arg-type]
        topic=None if topic is None else str(topic),
    )


def _verdict(row: Any) -> Verdict | None:
    if _na(row["llm_label"]):
        return None
    objs = tuple(
        ObjectVerdict(o["object"], o["reasoning"], bool(o["anomaly"]))
        for o in json.loads(row["llm_reasoning"] if not _na(row["llm_reasoning"]) else "[]")
    )
    score = row["llm_score"]
    return Verdict(
        label=str(row["llm_label"]),  # type: ignore[arg-type]
        score=None if _na(score) else float(score),
        objects=objs,
        raw=str(_opt(row["llm_raw"]) or ""),
        backend=str(_opt(row["llm_backend"]) or ""),
        model=str(_opt(row["llm_model"]) or ""),
        cached=bool(_opt(row["llm_cached"]) or False),
        error=_opt(row["llm_error"]),
    )


def _same(a: DetectorScore, b: DetectorScore) -> bool:
    same_score = a.score == b.score or (math.isnan(a.score) and math.isnan(b.score))
    return same_score and a.threshold == b.threshold and a.flag == b.flag


def check_results_columns(df: pd.DataFrame) -> None:
    """Raise :class:`OutputError` when ``df`` lacks a column every results table has."""
    missing = [
        c
        for c in (*BASE_COLUMNS, *LLM_COLUMNS, *TAIL_COLUMNS)
        if c not in df.columns and c not in OPTIONAL_COLUMNS
    ]
    if missing:
        raise OutputError(f"results table lacks columns {missing!r}")


def results_from_frame(df: pd.DataFrame) -> list[FrameResult]:
    """Rebuild the frame results of a results table (the inverse of :func:`results_frame`)."""
    check_results_columns(df)
    names = detector_names(df)
    out: list[FrameResult] = []
    for row in df.to_dict("records"):
        verdict = _verdict(row)
        scores: list[DetectorScore] = []
        for d in names:
            flag = row[f"flag_{d}"]
            if _na(flag):
                continue
            s = DetectorScore(d, float(row[f"score_{d}"]), float(row[f"threshold_{d}"]), bool(flag))
            if d == LLM_DETECTOR and verdict is not None and _same(s, llm_score(verdict)):
                continue  # derived from the verdict, not stored in scores
            scores.append(s)
        iid = _opt(row["interval_id"])
        out.append(
            FrameResult(
                log=str(row["log"]),
                topic=str(row["topic"]),
                t_ns=int(row["t_ns"]),
                digest=str(row["digest"]),
                description=_description(row),
                scores=tuple(scores),
                verdict=verdict,
                fused_flag=None if _na(row["flag_fused"]) else bool(row["flag_fused"]),
                interval_id=None if iid is None else int(iid),
                reasons=reasons_from_json(row.get("reasons")),
            )
        )
    return out


def intervals_frame(intervals: Sequence[Interval]) -> pd.DataFrame:
    """One row per interval; ``detectors`` and ``reasons`` are JSON lists."""
    df = pd.DataFrame(
        {
            "id": [i.id for i in intervals],
            "log": [i.log for i in intervals],
            "topic": [i.topic for i in intervals],
            "start_ns": [int(i.start_ns) for i in intervals],
            "end_ns": [int(i.end_ns) for i in intervals],
            "duration_s": [i.duration_s for i in intervals],
            "n_frames": [i.n_frames for i in intervals],
            "detectors": [_dumps(list(i.detectors)) for i in intervals],
            "peak_t_ns": [int(i.peak_t_ns) for i in intervals],
            "peak_score": [float(i.peak_score) for i in intervals],
            "reasons": [reasons_json(i.reasons) for i in intervals],
        },
        columns=list(INTERVAL_COLUMNS),
    )
    for c in ("id", "start_ns", "end_ns", "n_frames", "peak_t_ns"):
        df[c] = df[c].astype("int64")
    for c in ("duration_s", "peak_score"):
        df[c] = df[c].astype("float64")
    for c in ("log", "topic", "detectors", "reasons"):
        df[c] = df[c].astype("string")
    return df


def intervals_from_frame(df: pd.DataFrame) -> list[Interval]:
    """Rebuild the intervals of an intervals table (the inverse of :func:`intervals_frame`)."""
    missing = [c for c in INTERVAL_COLUMNS if c not in df.columns and c != "duration_s"]
    if missing:
        raise OutputError(f"intervals table lacks columns {missing!r}")
    return [interval_of(row, json.loads(row["detectors"])) for row in df.to_dict("records")]


def write_parquet(df: pd.DataFrame, path: Path) -> None:
    """Write ``df`` to ``path`` as parquet, atomically."""
    try:
        with atomic_path(path) as tmp:
            df.to_parquet(tmp, index=False)
    except (OSError, ValueError, TypeError) as err:
        raise OutputError(f"{str(path)!r}: cannot write parquet: {err}") from err


def read_parquet(path: Path) -> pd.DataFrame:
    """Read a table written by :func:`write_parquet`."""
    try:
        return pd.read_parquet(path)
    except (OSError, ValueError) as err:
        raise OutputError(f"{str(path)!r}: cannot read parquet: {err}") from err


__all__ = [
    "BASE_COLUMNS",
    "INTERVAL_COLUMNS",
    "JSON_COLUMNS",
    "LLM_COLUMNS",
    "OPTIONAL_COLUMNS",
    "TAIL_COLUMNS",
    "check_results_columns",
    "detector_names",
    "detector_order",
    "frame_scores",
    "interval_of",
    "intervals_frame",
    "intervals_from_frame",
    "read_parquet",
    "reasons_from_json",
    "reasons_json",
    "results_frame",
    "results_from_frame",
    "write_parquet",
]
