"""Evaluation results as terminal tables (rich) and as an HTML fragment with ROC plots.

The HTML is self-contained: autoescaped Jinja2 templates (``eval.html.j2``,
``eval_page.html.j2``, ``roc.svg.j2``), inline SVG, no external assets, so the
report writer can embed it as a section and ``eval.html`` can stand alone.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from rich import box
from rich.markup import escape
from rich.table import Table

from logscan._templates import render
from logscan.evaluate.curves import ScoreCurve
from logscan.evaluate.protocol import Column, Counts
from logscan.evaluate.result import EvalResult

_LABELS = {
    "nominal_stop_sign": "Stop signs",
    "nominal_traffic_light": "Traffic lights",
    "anomalous_stop_sign": "Stop signs",
    "anomalous_traffic_light": "Traffic lights",
    "strange_object": "Strange objects",
    "nominal_total": "Total",
    "anomalous_total": "Total",
    "total": "Total",
    "baseline": "Baseline",
    "neutral_distractor": "Neutral distractor",
    "semantic_distractor": "Semantic distractor",
}

_RATES = ("tpr", "fnr", "tnr", "fpr")
_DOMAIN = {"driving": "drive", "manipulation": "manip"}

#: Terminal column headers, short enough for an 80-column table.
_SHORT = {
    "nominal_stop_sign": "nom\nstop",
    "nominal_traffic_light": "nom\nlight",
    "nominal_total": "nom\ntotal",
    "anomalous_stop_sign": "anom\nstop",
    "anomalous_traffic_light": "anom\nlight",
    "strange_object": "anom\nodd",
    "anomalous_total": "anom\ntotal",
    "total": "all\ntotal",
}


def column_label(key: str) -> str:
    """Display name of a driving column or manipulation variant."""
    return _LABELS.get(key, key.replace("_", " "))


def column_group(col: Column) -> str:
    """The header group a driving column sits under."""
    if col.key == "total":
        return ""
    if col.group == "nominal" or col.key == "nominal_total":
        return "Nominal episodes"
    return "Anomalous episodes"


def name_list(names: Sequence[str], most: int = 6) -> str:
    """``a, b, c`` — cut to ``most`` names with a count of the rest."""
    shown = ", ".join(names[:most])
    return shown if len(names) <= most else f"{shown}, … (+{len(names) - most} more)"


def fmt_rate(value: float | None) -> str:
    return "N/A" if value is None else f"{value:.2f}"


def _unobserved_cells(cells: Mapping[str, Counts], columns: Sequence[Column]) -> list[str] | None:
    """``intervals/steps`` the detector did not observe per column, or ``None`` if it saw all."""
    if not any(cells[c.key].unobserved or cells[c.key].unobserved_steps for c in columns):
        return None
    return [f"{cells[c.key].unobserved}/{cells[c.key].unobserved_steps}" for c in columns]


def _count_rows(truth: dict[str, Counts], columns: Sequence[Column]) -> list[tuple[str, list[str]]]:
    rows = [
        ("Semantic anomalies", [str(truth[c.key].anomalies) for c in columns]),
        ("Nominal observations", [str(truth[c.key].nominal) for c in columns]),
        ("Logs", [str(c.n_logs) for c in columns]),
    ]
    if any(truth[c.key].unobserved for c in columns):
        rows.append(("Unobserved intervals", [str(truth[c.key].unobserved) for c in columns]))
    return rows


# -- terminal ------------------------------------------------------------------------


_TERSE = {"Semantic anomalies": "anomalies", "Nominal observations": "nominal obs", "Logs": "logs",
          "Unobserved intervals": "unobserved"}  # fmt: skip


def driving_rich_table(result: EvalResult) -> Table | None:
    """Tables 1/3 in one: ground-truth counts, then TPR/FNR/TNR/FPR per detector.

    Scenario columns without any log are left out here (JSON and HTML keep
    the paper's full layout) so the table fits a terminal.
    """
    dt = result.driving
    if dt is None:
        return None
    cols = [c for c in dt.columns if c.n_logs or c.group == "total"]
    table = Table(
        title="Tables 1/3 (driving): interval TP/FN, step TN/FP",
        box=box.SIMPLE_HEAD,
        pad_edge=False,
    )
    table.add_column("", no_wrap=True)
    for c in cols:
        table.add_column(
            escape(_SHORT.get(c.key, c.key.replace("_", " "))), justify="right", min_width=4
        )
    for name, values in _count_rows(dict(dt.truth), cols):
        table.add_row(_TERSE.get(name, name), *values)
    table.add_section()
    for d in result.detectors:
        cells = dt.detectors[d]
        unobs = _unobserved_cells(cells, cols)
        for i, rate in enumerate(_RATES):
            table.add_row(
                escape(f"{d} {rate.upper()}"),
                *(fmt_rate(getattr(cells[c.key], rate)) for c in cols),
                end_section=i == len(_RATES) - 1 and unobs is None,
            )
        if unobs is not None:
            table.add_row(escape(f"{d} unobs iv/steps"), *unobs, end_section=True)
    return table


def manipulation_rich_tables(result: EvalResult) -> list[Table]:
    """Table 5 (detection rate per variant) and Table 6 (detections vs task outcome)."""
    mt = result.manipulation
    if mt is None:
        return []
    rates = Table(title="Table 5: detection rate", box=box.SIMPLE_HEAD)
    rates.add_column("variant")
    rates.add_column("episodes", justify="right")
    for d in result.detectors:
        rates.add_column(escape(d), justify="right")
    for v in mt.variants:
        n = mt.detectors[result.detectors[0]][v].episodes if result.detectors else 0
        rates.add_row(
            escape(column_label(v)),
            str(n),
            *(fmt_rate(mt.detectors[d][v].rate) for d in result.detectors),
        )
    outcomes = [
        o
        for o in ("success", "failure", "unknown")
        if any(o in mt.detectors[d][v].confusion for d in result.detectors for v in mt.variants)
    ]
    conf = Table(title="Table 6: detections vs task outcome", box=box.SIMPLE_HEAD, pad_edge=False)
    conf.add_column("variant", no_wrap=True)
    conf.add_column("detector", no_wrap=True)
    for o in outcomes:
        conf.add_column(f"{o}\ndetected", justify="right")
        conf.add_column(f"{o}\nmissed", justify="right")
    for v in mt.variants:
        for i, d in enumerate(result.detectors):
            cells: list[str] = []
            for o in outcomes:
                block = mt.detectors[d][v].confusion.get(o, {"detected": 0, "missed": 0})
                cells += [str(block["detected"]), str(block["missed"])]
            conf.add_row(
                escape(column_label(v)) if i == 0 else "",
                escape(d),
                *cells,
                end_section=i == len(result.detectors) - 1,
            )
    return [rates, conf]


def curves_rich_table(result: EvalResult) -> Table | None:
    """AUROC / AUPRC per detector and domain, with the threshold's operating point."""
    if not result.curves:
        return None
    table = Table(
        title="Threshold-free: AUROC / AUPRC, threshold operating point",
        box=box.SIMPLE_HEAD,
        pad_edge=False,
    )
    for name in ("detector", "domain", "pos", "neg", "AUROC", "AUPRC", "thr", "op FPR", "op TPR"):
        left = name in ("detector", "domain")
        table.add_column(name, justify="left" if left else "right", no_wrap=left)
    for c in result.curves:
        thr = "N/A" if c.threshold is None else f"{c.threshold:.3g}"
        table.add_row(
            escape(c.detector), _DOMAIN.get(c.domain, c.domain), str(c.positives), str(c.negatives),
            fmt_rate(c.auroc), fmt_rate(c.auprc), thr, fmt_rate(c.op_fpr), fmt_rate(c.op_tpr),
        )  # fmt: skip
    return table


def rich_tables(result: EvalResult) -> list[Table]:
    """Every terminal table of ``result``, in report order."""
    out: list[Table] = []
    t = driving_rich_table(result)
    if t is not None:
        out.append(t)
    out += manipulation_rich_tables(result)
    t = curves_rich_table(result)
    if t is not None:
        out.append(t)
    return out


def summary_lines(result: EvalResult) -> list[str]:
    """One sentence per ranking: best detector, ties, and its margin over the next one."""
    lines = []
    for key, r in result.summary.items():
        if not r:
            continue
        tied = f", tied with {', '.join(r['tied_with'])}" if r.get("tied_with") else ""
        margin = "" if r["margin"] is None else f", {r['margin']:+.2f} over {r['runner_up']}"
        lines.append(f"{key}: best {r['best']}{tied} ({r['criterion']} = {r['value']:.2f}{margin})")
    return lines


# -- HTML ------------------------------------------------------------------------------
# The markup lives in templates (logscan/outputs/templates/eval*.j2, roc.svg.j2), rendered
# with autoescape: these functions only compute the values.

_Table = dict[str, Any]


def _roc(curve: ScoreCurve, size: int = 220) -> dict[str, Any]:
    """Geometry and labels of one ROC plot (see ``roc.svg.j2``)."""
    pad = 30
    w = size - 2 * pad

    def xy(fpr: float, tpr: float) -> tuple[str, str]:
        return f"{pad + fpr * w:.1f}", f"{pad + (1 - tpr) * w:.1f}"

    op = None
    if curve.op_fpr is not None and curve.op_tpr is not None:
        x, y = xy(curve.op_fpr, curve.op_tpr)
        thr = "" if curve.threshold is None else f" threshold {curve.threshold:.4g}"
        op = {
            "x": x,
            "y": y,
            "thr": thr,
            "fpr": f"{curve.op_fpr:.2f}",
            "tpr": f"{curve.op_tpr:.2f}",
        }
    return {
        "size": size, "pad": pad, "w": w, "detector": curve.detector, "domain": curve.domain,
        "unit": curve.unit, "auroc": fmt_rate(curve.auroc), "op": op,
        "points": " ".join(",".join(xy(f, t)) for f, t in zip(curve.fpr, curve.tpr, strict=True)),
    }  # fmt: skip


def roc_svg(curve: ScoreCurve, size: int = 220) -> str:
    """Inline SVG ROC plot with the diagonal, the curve and the operating point marked."""
    return render("roc.svg.j2", c=_roc(curve, size))


def _table(head: Sequence[Sequence[tuple[str, int]]], rows: Sequence[Sequence[str]]) -> _Table:
    return {"head": [list(line) for line in head], "rows": [list(r) for r in rows]}


def _driving_table(result: EvalResult) -> _Table | None:
    dt = result.driving
    if dt is None:
        return None
    groups: list[tuple[str, int]] = [("", 2)]
    for c in dt.columns:
        g = column_group(c) or "Total"
        if groups[-1][0] == g:
            groups[-1] = (g, groups[-1][1] + 1)
        else:
            groups.append((g, 1))
    head = [groups, [("detector", 1), ("", 1), *((column_label(c.key), 1) for c in dt.columns)]]
    rows = [["", name, *cells] for name, cells in _count_rows(dict(dt.truth), dt.columns)]
    for d in result.detectors:
        for i, rate in enumerate(_RATES):
            rows.append(
                [
                    d if i == 0 else "",
                    rate.upper(),
                    *(fmt_rate(getattr(dt.detectors[d][c.key], rate)) for c in dt.columns),
                ]
            )
        unobs = _unobserved_cells(dt.detectors[d], dt.columns)
        if unobs is not None:
            rows.append(["", "unobserved (intervals/steps)", *unobs])
    return _table(head, rows)


def _manipulation_tables(result: EvalResult) -> tuple[_Table, _Table] | None:
    mt = result.manipulation
    if mt is None or not result.detectors:
        return None
    dets = result.detectors
    head = [[("variant", 1), ("episodes", 1), *((d, 1) for d in dets)]]
    rows = [
        [
            column_label(v),
            str(mt.detectors[dets[0]][v].episodes),
            *(fmt_rate(mt.detectors[d][v].rate) for d in dets),
        ]
        for v in mt.variants
    ]
    head2 = [
        [("", 2), *((d, 2) for d in dets)],
        [
            ("variant", 1),
            ("outcome", 1),
            *(x for _ in dets for x in (("detected", 1), ("missed", 1))),
        ],
    ]
    rows2 = []
    for v in mt.variants:
        outcomes = sorted({o for d in dets for o in mt.detectors[d][v].confusion})
        for i, o in enumerate(outcomes):
            row = [column_label(v) if i == 0 else "", f"task {o}"]
            for d in dets:
                block = mt.detectors[d][v].confusion.get(o, {"detected": 0, "missed": 0})
                row += [str(block["detected"]), str(block["missed"])]
            rows2.append(row)
    return _table(head, rows), _table(head2, rows2)


def _curves_table(result: EvalResult) -> _Table | None:
    if not result.curves:
        return None
    names = ("detector", "domain", "pos", "neg", "AUROC", "AUPRC", "threshold", "op FPR", "op TPR")
    rows = [
        [
            c.detector,
            f"{c.domain} ({c.unit})",
            str(c.positives),
            str(c.negatives),
            fmt_rate(c.auroc),
            fmt_rate(c.auprc),
            "N/A" if c.threshold is None else f"{c.threshold:.4g}",
            fmt_rate(c.op_fpr),
            fmt_rate(c.op_tpr),
        ]
        for c in result.curves
    ]
    return _table([[(n, 1) for n in names]], rows)


def _context(result: EvalResult) -> dict[str, Any]:
    m = result.match
    notes = [
        f"Ground truth: {result.groundtruth_source or 'unknown'}; {len(m.matched)} log(s) matched."
    ]
    if m.unmatched:
        notes.append(f"Without ground truth (skipped): {name_list(m.unmatched)}.")
    if m.missing:
        notes.append(f"Ground truth without results: {name_list(m.missing)}.")
    notes += summary_lines(result)
    return {
        "notes": notes,
        "driving": _driving_table(result),
        "manipulation": _manipulation_tables(result),
        "curves": _curves_table(result),
        "rocs": [_roc(c) for c in result.curves],
    }


def render_eval_html(result: EvalResult) -> str:
    """The evaluation as an HTML fragment: tables and inline SVG ROC plots, all text escaped."""
    return render("eval.html.j2", **_context(result))


def render_eval_page(result: EvalResult, title: str = "logscan evaluation") -> str:
    """A standalone HTML page around :func:`render_eval_html`, with its own inline CSS."""
    return render("eval_page.html.j2", title=title, run=result.run, **_context(result))


__all__ = [
    "column_label",
    "curves_rich_table",
    "driving_rich_table",
    "fmt_rate",
    "manipulation_rich_tables",
    "name_list",
    "render_eval_html",
    "render_eval_page",
    "rich_tables",
    "roc_svg",
    "summary_lines",
]
