"""The per-log score timeline as inline SVG (no scripts, no external assets).

One strip per detector with its raw score, its threshold and its flagged frames,
the flagged intervals shaded across all strips, and the fused flag at the
bottom. Geometry uses only SVG presentation attributes, so the report's strict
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
        pts = " ".join(f"{x(tv):.1f},{y(sv):.1f}" for tv, sv in zip(t[ok], s[ok], strict=True))
        if pts:
            out.append(
                f'<polyline points="{pts}" fill="none" stroke="{color}" stroke-width="1.6"/>'
            )
        for tv, sv in zip(t[ok & fl], s[ok & fl], strict=True):
            out.append(f'<circle cx="{x(tv):.1f}" cy="{y(sv):.1f}" r="2.6" fill="#c62828"/>')
    ftop = len(dets) * (STRIP + GAP)
    out.append(
        f'<text x="{LEFT - 8}" y="{ftop + 11}" text-anchor="end" fill="#5b6577">fused flag</text>'
    )
    fused = (
        frames["flag_fused"].astype(bool).to_numpy()
        if "flag_fused" in frames.columns
        else np.zeros(len(t), bool)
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


__all__ = ["timeline_svg"]
