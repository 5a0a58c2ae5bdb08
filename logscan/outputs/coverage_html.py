"""What a scan could see, as values for the report: coverage per log and camera, warnings, notes.

Read from ``run.json`` (``meta["logs"][log]["cameras"]`` and the summary's
``warnings`` / ``notes``); the templates (``macros.html.j2``) render and
escape them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd


def _cameras(meta: Mapping[str, Any], log: str) -> Mapping[str, Mapping[str, Any]]:
    logs = meta.get("logs") or {}
    entry = logs.get(log) if isinstance(logs, Mapping) else None
    cams = entry.get("cameras") if isinstance(entry, Mapping) else None
    return cams if isinstance(cams, Mapping) else {}


def _int(value: Any) -> int:
    try:
        return int(value or 0)
    except (TypeError, ValueError):
        return 0


def _float(value: Any) -> float | None:
    try:
        return None if value is None else float(value)
    except (TypeError, ValueError):
        return None


def coverage_rows(meta: Mapping[str, Any], logs: Sequence[str]) -> list[dict[str, Any]]:
    """Description states per log and camera (the run's coverage), one row each."""
    rows = []
    for log in logs:
        for cam, c in _cameras(meta, log).items():
            if not isinstance(c, Mapping):
                continue
            cov = _float(c.get("coverage"))
            images_only = c.get("association") == "none" or bool(
                c.get("no_source", 0) and c.get("no_source") == c.get("frames")
            )
            rows.append(
                {
                    "log": log,
                    "camera": cam,
                    "perception_topic": c.get("perception_topic"),
                    **{k: _int(c.get(k)) for k in ("described", "empty", "unmatched", "no_source")},
                    "coverage": cov,
                    "low": cov is not None and cov < 0.9 and not images_only,
                    "lag_ms": _float(c.get("lag_ms")),
                    "images_only": images_only,
                }
            )
    return rows


def notices(meta: Mapping[str, Any], log: str | None = None) -> list[tuple[str, list[str]]]:
    """The run's ``(warnings|notes, lines)`` (those naming ``log`` only, when given)."""
    summary = meta.get("summary") or {}
    out = []
    for kind in ("warnings", "notes"):
        items = [str(w) for w in summary.get(kind, []) or []]
        if log is not None:
            items = [w for w in items if w.startswith(f"{log}:")]
        if items:
            out.append((kind, items))
    return out


def unobserved_count(frames: pd.DataFrame) -> int:
    """Frames no fused detector observed (``flag_fused`` null)."""
    if "flag_fused" not in frames.columns or not len(frames):
        return 0
    return int(frames["flag_fused"].astype("boolean").isna().sum())


def flagged_count(frames: pd.DataFrame) -> int:
    if "flag_fused" not in frames.columns or not len(frames):
        return 0
    return int(frames["flag_fused"].astype("boolean").fillna(False).astype(bool).sum())


__all__ = ["coverage_rows", "flagged_count", "notices", "unobserved_count"]
