"""The per-log score timeline as inline SVG (no scripts, no external assets).

One strip per detector with its raw score, its threshold and its flagged frames,
the flagged intervals shaded across all strips, and the fused flag at the
bottom. Frames logscan could not see are grey: frames no perception described
(``description_state`` ``unmatched`` / ``no_source``) are shaded grey across
the strips, a score line breaks where a detector did not score, and the fused
row marks unobserved frames (``flag_fused`` null) grey, flagged ones red. Geometry uses only SVG presentation attributes, so the report's strict
Content-Security-Policy (no inline ``style=``) still renders it.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

WIDTH = 1000
LEFT = 150
RIGHT = 16
STRIP = 62
GAP = 10
AXIS = 26
FUSED = 16
GREY = "#9aa0a6"
UNOBSERVED_STATES = ("unmatched", "no_source")
_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22"]


def _e(text: object) -> str:
    return html.escape(str(text), quote=True)


def _ticks(lo: float, hi: float, n: int = 8) -> list[float]:
    span = hi - lo
    if span <= 0:
        return [lo]
    raw = span / n
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    first = math.ceil(lo / step) * step
    return [first + i * step for i in range(int((hi - first) / step) + 1)]


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``(first, last)`` index pairs of the runs of True in ``mask``."""
    out: list[tuple[int, int]] = []
    start = None
    for i, m in enumerate(mask):
        if m and start is None:
            start = i
        elif not m and start is not None:
            out.append((start, i - 1))
            start = None
    if start is not None:
        out.append((start, len(mask) - 1))
    return out


def unobserved_mask(frames: pd.DataFrame) -> np.ndarray:
    """Frames whose description is unobserved (no perception matched / none exists)."""
    if "description_state" not in frames.columns:
        return np.zeros(len(frames), dtype=bool)
    return np.asarray(frames["description_state"].isin(UNOBSERVED_STATES).to_numpy(), dtype=bool)


def fused_states(frames: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """``(flagged, unobserved)`` masks of the fused flag (null = unobserved)."""
    if "flag_fused" not in frames.columns:
        n = len(frames)
        return np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    col = frames["flag_fused"].astype("boolean")
    return (
        np.asarray(col.fillna(False).to_numpy(dtype=bool), dtype=bool),
        np.asarray(col.isna().to_numpy(), dtype=bool),
    )


def timeline_svg(
    frames: pd.DataFrame, intervals: pd.DataFrame, detectors: Sequence[str], *, start_ns: int
) -> str:
    """SVG of one camera's frames (sorted by ``t_ns``) with ``detectors``' scores and the intervals."""
    t = (frames["t_ns"].to_numpy(dtype=np.int64) - start_ns) / 1e9
    dets = [
        d
        for d in detectors
        if f"score_{d}" in frames.columns and frames[f"score_{d}"].notna().any()
    ]
    height = len(dets) * (STRIP + GAP) + FUSED + AXIS + 8
    t0, t1 = (float(t.min()), float(t.max())) if len(t) else (0.0, 1.0)
    if t1 <= t0:
        t1 = t0 + 1.0
    plot_w = WIDTH - LEFT - RIGHT

    def x(v: float) -> float:
        return LEFT + (v - t0) / (t1 - t0) * plot_w

    out = [f'<svg viewBox="0 0 {WIDTH} {height}" xmlns="http://www.w3.org/2000/svg" role="img" '
           f'font-family="system-ui, sans-serif" font-size="11">']  # fmt: skip
    out.append(f"<title>score timeline, {len(t)} frames</title>")
    bottom = len(dets) * (STRIP + GAP) + FUSED
    half = (t1 - t0) / max(len(t) - 1, 1) / 2 if len(t) > 1 else 0.25
    for a_i, b_i in _runs(unobserved_mask(frames)):
        a, b = x(max(t[a_i] - half, t0)), x(min(t[b_i] + half, t1))
        n_un = b_i - a_i + 1
        out.append(f'<rect x="{a:.1f}" y="0" width="{max(b - a, 2.0):.1f}" height="{bottom}" fill="{GREY}" '
                   f'fill-opacity="0.22"><title>unobserved: {n_un} frame(s) no perception described</title></rect>')  # fmt: skip
    for iv in intervals.to_dict("records") if len(intervals) else []:
        a = x((int(iv["start_ns"]) - start_ns) / 1e9)
        b = x((int(iv["end_ns"]) - start_ns) / 1e9)
        w = max(b - a, 3.0)
        out.append(f'<rect x="{a - 1.5:.1f}" y="0" width="{w:.1f}" height="{bottom}" fill="#ffb74d" fill-opacity="0.28">'
                   f"<title>interval {int(iv['id'])}</title></rect>")  # fmt: skip
        out.append(
            f'<text x="{a:.1f}" y="{bottom + 2 + AXIS - 2}" fill="#b26a00" font-size="10">#{int(iv["id"])}</text>'
        )
    for j, d in enumerate(dets):
        top = j * (STRIP + GAP)
        color = _COLORS[j % len(_COLORS)]
        s = frames[f"score_{d}"].to_numpy(dtype=float)
        thr = (
            frames[f"threshold_{d}"].to_numpy(dtype=float)
            if f"threshold_{d}" in frames.columns
            else s * np.nan
        )
        fl = (
            frames[f"flag_{d}"].fillna(False).to_numpy(dtype=bool)
            if f"flag_{d}" in frames.columns
            else np.zeros(len(s), bool)
        )
        vals = np.concatenate([s[~np.isnan(s)], thr[~np.isnan(thr)]])
        lo, hi = float(vals.min()), float(vals.max())
        if hi <= lo:
            lo, hi = lo - 1.0, hi + 1.0
        pad = (hi - lo) * 0.08
        lo, hi = lo - pad, hi + pad

        def y(v: float, top: int = top, lo: float = lo, hi: float = hi) -> float:
            return top + STRIP - (v - lo) / (hi - lo) * STRIP

        out.append(
            f'<rect x="{LEFT}" y="{top}" width="{plot_w}" height="{STRIP}" fill="none" stroke="#dde2ea"/>'
        )
        out.append(
            f'<text x="{LEFT - 8}" y="{top + 16}" text-anchor="end" font-weight="600" fill="#1d2330">{_e(d)}</text>'
        )
        finite_thr = thr[~np.isnan(thr)]
        if len(finite_thr):
            th = float(np.median(finite_thr))
            out.append(f'<line x1="{LEFT}" x2="{LEFT + plot_w}" y1="{y(th):.1f}" y2="{y(th):.1f}" stroke="#555" stroke-dasharray="5 4" stroke-width="1"/>')  # fmt: skip
            out.append(
                f'<text x="{LEFT - 8}" y="{top + 32}" text-anchor="end" fill="#5b6577">thr {th:.3g}</text>'
            )
        ok = ~np.isnan(s)
        for a_i, b_i in _runs(ok):  # the line breaks where the detector did not score
            seg = slice(a_i, b_i + 1)
            pts = " ".join(
                f"{x(tv):.1f},{y(sv):.1f}" for tv, sv in zip(t[seg], s[seg], strict=True)
            )
            if a_i == b_i:
                out.append(
                    f'<circle cx="{x(t[a_i]):.1f}" cy="{y(s[a_i]):.1f}" r="1.6" fill="{color}"/>'
                )
            else:
                out.append(
                    f'<polyline points="{pts}" fill="none" stroke="{color}" stroke-width="1.6"/>'
                )
        for tv, sv in zip(t[ok & fl], s[ok & fl], strict=True):
            out.append(f'<circle cx="{x(tv):.1f}" cy="{y(sv):.1f}" r="2.6" fill="#c62828"/>')
    ftop = len(dets) * (STRIP + GAP)
    out.append(
        f'<text x="{LEFT - 8}" y="{ftop + 11}" text-anchor="end" fill="#5b6577">fused flag</text>'
    )
    fused, unseen = fused_states(frames)
    for tv in t[unseen]:
        out.append(
            f'<rect x="{x(tv) - 1:.1f}" y="{ftop + 2}" width="2.5" height="{FUSED - 4}" fill="{GREY}">'
            "<title>unobserved</title></rect>"
        )
    for tv in t[fused]:
        out.append(
            f'<rect x="{x(tv) - 1:.1f}" y="{ftop + 2}" width="2.5" height="{FUSED - 4}" fill="#c62828"/>'
        )
    axis_y = ftop + FUSED
    out.append(
        f'<line x1="{LEFT}" x2="{LEFT + plot_w}" y1="{axis_y}" y2="{axis_y}" stroke="#8892a6"/>'
    )
    for tick in _ticks(t0, t1):
        out.append(
            f'<line x1="{x(tick):.1f}" x2="{x(tick):.1f}" y1="{axis_y}" y2="{axis_y + 4}" stroke="#8892a6"/>'
        )
        out.append(
            f'<text x="{x(tick):.1f}" y="{axis_y + 15}" text-anchor="middle" fill="#5b6577">{tick:g} s</text>'
        )
    out.append("</svg>")
    return "".join(out)


__all__ = ["GREY", "UNOBSERVED_STATES", "fused_states", "timeline_svg", "unobserved_mask"]
