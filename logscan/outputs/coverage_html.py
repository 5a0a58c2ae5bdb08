"""Report fragments for what a scan could see: coverage per log and camera, warnings, notes.

Read from ``run.json`` (``meta["logs"][log]["cameras"]`` and the summary's
``warnings`` / ``notes``); every value from a log passes through :func:`esc`.
"""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd

_HEAD = ("camera", "perception topic", "described", "empty", "unmatched", "no source",
         "coverage", "lag", "judged from")  # fmt: skip
_NUM = {"described", "empty", "unmatched", "no source", "coverage", "lag"}


def esc(value: Any) -> str:
    return html.escape("" if value is None else str(value), quote=True)


def _cameras(meta: Mapping[str, Any], log: str) -> Mapping[str, Mapping[str, Any]]:
    logs = meta.get("logs") or {}
    entry = logs.get(log) if isinstance(logs, Mapping) else None
    cams = entry.get("cameras") if isinstance(entry, Mapping) else None
    return cams if isinstance(cams, Mapping) else {}


def _row(cam: str, c: Mapping[str, Any]) -> list[str]:
    cov = c.get("coverage")
    lag = c.get("lag_ms")
    images_only = c.get("association") == "none" or (
        c.get("no_source", 0) and c.get("no_source") == c.get("frames")
    )
    low = cov is not None and cov < 0.9 and not images_only
    cov_html = "–" if cov is None else f"{100 * float(cov):.0f} %"
    return [
        f'<td class="path">{esc(cam)}</td>',
        f'<td class="path">{esc(c.get("perception_topic") or "–")}</td>',
        *(f'<td class="num">{int(c.get(k, 0) or 0)}</td>' for k in ("described", "empty", "unmatched", "no_source")),
        f'<td class="num{" bad" if low else ""}" data-sort="{"" if cov is None else cov}">{cov_html}</td>',
        f'<td class="num">{"–" if lag is None else f"{float(lag):.0f} ms"}</td>',
        f"<td>{'images only' if images_only else 'perception + images'}</td>",
    ]  # fmt: skip


def coverage_table(meta: Mapping[str, Any], logs: Sequence[str], *, show_log: bool = True) -> str:
    """Description states per log and camera (the run's coverage), as a sortable table."""
    rows = []
    for log in logs:
        for cam, c in _cameras(meta, log).items():
            if not isinstance(c, Mapping):
                continue
            lead = [f'<td class="path">{esc(log)}</td>'] if show_log else []
            rows.append("<tr>" + "".join(lead + _row(cam, c)) + "</tr>")
    if not rows:
        return '<p class="empty">No coverage was recorded for these logs.</p>'
    head = (("log",) if show_log else ()) + _HEAD
    ths = "".join(f"<th{' class=num' if h in _NUM else ''}>{esc(h)}</th>" for h in head)
    return (
        '<div class="scroll"><table class="sortable coverage">'
        f"<thead><tr>{ths}</tr></thead><tbody>{''.join(rows)}</tbody></table></div>"
        '<p class="muted">Only <b>described</b> and <b>empty</b> frames are observed by the text '
        "detectors and the LLM; <b>unmatched</b> (perception exists, no message in tolerance) and "
        "<b>no source</b> (no perception for the camera) frames are unobserved and shown grey "
        "in the timelines.</p>"
    )


def notices(meta: Mapping[str, Any], log: str | None = None) -> str:
    """The run's warnings and notes (those naming ``log`` only, when given)."""
    summary = meta.get("summary") or {}
    out = []
    for kind in ("warnings", "notes"):
        items = [str(w) for w in summary.get(kind, []) or []]
        if log is not None:
            items = [w for w in items if w.startswith(f"{log}:")]
        if items:
            lis = "".join(f"<li>{esc(w)}</li>" for w in items)
            out.append(f'<h3>{esc(kind.capitalize())}</h3><ul class="{kind}">{lis}</ul>')
    return "".join(out)


def unobserved_count(frames: pd.DataFrame) -> int:
    """Frames no fused detector observed (``flag_fused`` null)."""
    if "flag_fused" not in frames.columns or not len(frames):
        return 0
    return int(frames["flag_fused"].astype("boolean").isna().sum())


def flagged_count(frames: pd.DataFrame) -> int:
    if "flag_fused" not in frames.columns or not len(frames):
        return 0
    return int(frames["flag_fused"].astype("boolean").fillna(False).astype(bool).sum())


__all__ = ["coverage_table", "flagged_count", "notices", "unobserved_count"]
