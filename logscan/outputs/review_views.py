"""What the report shows a reviewer besides the queue, as plain data for the templates.

The log outcomes at the top of the index and its "What logscan did not scan" section,
the cause cards, and on a log's page the filmstrip of its frames, the scores of a frame
and the "closest calls" that almost fired. :mod:`logscan.outputs.html` renders them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

from logscan.outputs.interval_records import is_na
from logscan.outputs.report_data import ratio, rel_s
from logscan.review import STATES

if TYPE_CHECKING:
    import pandas as pd

    from logscan.causes import Cause


#: Keyframes shown on a cause's card.
CAUSE_KEYFRAMES = 4


def cause_cards(causes: Sequence[Cause], q: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The review queue's cause cards: every cause of two or more intervals, with its
    intervals (queue rows), review states, logs and its strongest keyframes."""
    by_key = {str(r["key"]): r for r in q}
    cards = []
    for c in causes:
        rows = [by_key[k] for k in c.intervals if k in by_key]
        if len(rows) < 2:
            continue  # an interval of no larger cause stays single in the queue
        states = {st: sum(1 for r in rows if r["state"] == st) for st in STATES}
        strongest = sorted(rows, key=lambda r: -float(r["peak"] or 0.0))
        cards.append(
            {
                "cause": c,
                "rows": sorted(rows, key=lambda r: (r["log"], r["start_ns"])),
                "states": states,
                "keyframes": [r for r in strongest if r["thumb"]][:CAUSE_KEYFRAMES],
                "flagged_s": sum(float(r["duration_s"]) for r in rows),
            }
        )
    return cards


def log_outcome_counts(meta: Mapping[str, Any], n_scanned: int) -> list[dict[str, Any]]:
    """The index's first line of counts: logs found, scanned, skipped, failed."""
    summary = meta.get("summary") or {}
    found = int(summary.get("logs", n_scanned) or 0)
    scanned = int(summary.get("logs_scanned", n_scanned) or 0)
    skipped = int(summary.get("logs_skipped", 0) or 0)
    failed = int(summary.get("logs_failed", 0) or 0)
    return [
        {"state": "found", "n": found, "href": "#logs"},
        {"state": "scanned", "n": scanned, "href": "#logs"},
        {"state": "skipped", "n": skipped, "href": "#not-scanned" if skipped else ""},
        {"state": "failed", "n": failed, "href": "#not-scanned" if failed else ""},
    ]


def not_scanned_groups(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """``run.json["not_scanned"]`` grouped by reason, failed logs first, then the skip reasons."""
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault(str(r.get("group") or r.get("state") or "?"), []).append(r)
    order = sorted(groups, key=lambda g: (g != "failed", g))
    return [
        {
            "group": g,
            "state": "failed" if g == "failed" else "skipped",
            "rows": [
                {
                    "log": str(r.get("log", "")),
                    "path": str(r.get("path", "")),
                    "reason": str(r.get("reason", "")),
                }
                for r in groups[g]
            ],
        }
        for g in order
    ]


def detector_scores(row: Mapping[str, Any], detectors: Sequence[str]) -> list[dict[str, Any]]:
    """Per detector that scored ``row`` (a frame of the results table): its score, threshold,
    score / threshold and flag, in ``detectors`` order."""
    out = []
    for d in detectors:
        s: Any = row.get(f"score_{d}")
        t: Any = row.get(f"threshold_{d}")
        if is_na(s):
            continue
        f = row.get(f"flag_{d}")
        thr = None if is_na(t) else float(t)
        out.append({
            "detector": d, "score": s, "threshold": t,
            "ratio": float("nan") if thr is None else ratio(float(s), thr),
            "flag": "–" if is_na(f) else ("flagged" if bool(f) else "normal"),
        })  # fmt: skip
    return out


#: A log's filmstrip shows at most this many frames per camera (one every N seconds beyond).
FILMSTRIP_MAX = 120
#: The "closest calls" list: the most anomalous frames that stayed under every threshold.
CLOSEST_CALLS = 8


def _frame_state(flag: Any) -> str:
    """``flag_fused`` of a frame as the filmstrip marks it (null: no fused detector observed it)."""
    if is_na(flag):
        return "unobserved"
    return "flagged" if bool(flag) else "normal"


def filmstrip(
    sel: pd.DataFrame, start: int | None, limit: int = FILMSTRIP_MAX
) -> list[dict[str, Any]]:
    """Per camera, the log's sampled frames in time order (every k-th one past ``limit``:
    flagged and unobserved frames are kept first), marked flagged, unobserved or normal."""
    out = []
    for topic in sorted(set(sel["topic"].astype(str))) if len(sel) else []:
        tsel = sel[sel["topic"] == topic].sort_values("t_ns")
        rows = tsel.to_dict("records")
        state = [_frame_state(r.get("flag_fused")) for r in rows]
        step = max(1, -(-len(rows) // limit))
        picked = [k for k in range(len(rows)) if k % step == 0]
        if step > 1:  # a long log: the flagged frames between the picks stay visible
            flagged = [k for k in range(len(rows)) if k % step and state[k] == "flagged"]
            picked = sorted([*picked, *flagged[: limit // 4]])
        frames = [
            {
                "t_s": rel_s(rows[k]["t_ns"], start),
                "state": state[k],
                "thumb": "../" + str(rows[k]["thumb"]) if rows[k].get("thumb") else None,
                "interval": None if is_na(iv := rows[k].get("interval_id")) else int(iv),
            }
            for k in picked
        ]
        states = {st: state.count(st) for st in ("flagged", "unobserved", "normal")}
        out.append({"topic": topic, "frames": frames, "every_s": step / 2.0 if step > 1 else None,
                    "n": len(rows), "states": states})  # fmt: skip
    return out


def closest_calls(
    sel: pd.DataFrame, dets: Sequence[str], start: int | None, k: int = CLOSEST_CALLS
) -> list[dict[str, Any]]:
    """The frames that came nearest a threshold without being flagged: the highest
    score / threshold under 1 of any of ``dets`` (the fused detectors, whose flags decide),
    per frame, strongest first."""
    rows = []
    for r in sel.to_dict("records") if len(sel) else []:
        if _frame_state(r.get("flag_fused")) == "flagged":
            continue
        under = [(x["ratio"], x["detector"]) for x in detector_scores(r, dets)
                 if 0.0 < x["ratio"] < 1.0]  # NaN (no threshold) is never under  # fmt: skip
        if under:
            rows.append((max(under), r))
    rows.sort(key=lambda t: -t[0][0])
    return [
        {
            "ratio": b[0],
            "detector": b[1],
            "topic": str(r["topic"]),
            "t_s": rel_s(r["t_ns"], start),
            "thumb": "../" + str(r["thumb"]) if r.get("thumb") else None,
            "description": str(r.get("description") or "")[:200],
        }
        for b, r in rows[:k]
    ]


__all__ = [
    "CAUSE_KEYFRAMES",
    "CLOSEST_CALLS",
    "FILMSTRIP_MAX",
    "cause_cards",
    "closest_calls",
    "detector_scores",
    "filmstrip",
    "log_outcome_counts",
    "not_scanned_groups",
]
