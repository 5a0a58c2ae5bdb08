"""The HTML report: ``index.html`` (the review queue) and one page per log.

Pages are Jinja2 templates (``logscan/outputs/templates/*.html.j2``) rendered
with autoescape on, so every text from a log or a model (log names, topics,
labels, descriptions, LLM answers, reviewers' notes, meta values) is escaped
unless a template passes it through the ``trusted`` filter (only logscan's
own stylesheet, score timelines and the caller's trusted sections do).

Self-contained and offline, one folder: the stylesheet is inline and allowed
by its hash in a strict Content-Security-Policy, the sorting and filtering
script is ``report.js`` in the run directory (``script-src 'self'``; no inline
script), thumbnails are relative ``<img>`` links under the run directory. The
script reads only ``data-`` attributes and never builds markup; without it
the queue is already sorted and complete.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd
from markupsafe import escape

from logscan import _templates as tpl
from logscan._io import atomic_write_text
from logscan.causes import load_causes, review_cost
from logscan.errors import OutputError
from logscan.outputs._names import REPORT_SCRIPT
from logscan.outputs.coverage_html import coverage_rows, flagged_count, notices, unobserved_count
from logscan.outputs.page_keys import (
    RUN_ACTIVITY,
    Rows,
    is_current,
    page_key,
    read_keyed,
    row_hashes,
    stamp_created,
    steady_meta,
    write_keyed,
)
from logscan.outputs.report_data import (
    json_list,
    log_page_relpath,
    log_start,
    nominal_distributions,
    peak_row,
    queue,
    rel_s,
    without_nominal,
)
from logscan.outputs.review_views import (
    cause_cards,
    closest_calls,
    detector_scores,
    filmstrip,
    log_outcome_counts,
    not_scanned_groups,
)
from logscan.outputs.tables import detector_names
from logscan.outputs.timeline import timeline_svg
from logscan.review import STATES, Review, ReviewError, load_reviews, stale, with_keys

MAX_THUMBS = 12
SCRIPT = REPORT_SCRIPT
#: Results columns no page shows (dropped first: selecting rows of wide text columns is slow).
_UNUSED = ("digest", "describer", "objects", "context", "llm_raw", "llm_model", "llm_backend",
           "llm_error", "llm_cached", "description_t_ns", "perception_topic")  # fmt: skip
#: The scan's time on the index (the one part of it that changes with every scan).
_REASON_NOTE = {
    "detectors": "The reasons stored with the interval (from its detectors and the LLM).",
    "llm": "The LLM's reasons for the objects it called anomalous.",
    "scores": "No detector gave a reason: these are the detectors that flagged and how far past their thresholds.",
}


def esc(value: Any) -> str:
    """HTML-escape any value's text (quotes included, so it is safe in attributes too)."""
    return str(escape("" if value is None else str(value)))


def csp() -> str:
    """The pages' Content-Security-Policy: nothing but the inline stylesheet, our script and local images."""
    return (
        f"default-src 'none'; img-src 'self'; style-src '{tpl.sha256_source(tpl.asset('report.css'))}'; "
        "script-src 'self'; base-uri 'none'; form-action 'none'"
    )


def _page(name: str, *, root: str, **context: Any) -> str:
    return tpl.render(name, csp=csp(), css=tpl.asset("report.css"), root=root, **context)


# -- index -------------------------------------------------------------------
def _logs(frames: pd.DataFrame, intervals: pd.DataFrame, meta: Mapping[str, Any]) -> list[str]:
    names: dict[str, None] = {}
    for df in (frames, intervals):
        if "log" in df.columns:
            for log in df["log"].astype(str):
                names.setdefault(log, None)
    for log in meta.get("rrd") or {}:
        names.setdefault(str(log), None)
    return sorted(names)


def _by_log(frames: pd.DataFrame) -> dict[str, pd.DataFrame]:
    return {str(k): g for k, g in frames.groupby("log", sort=False)} if len(frames) else {}


def _log_rows(
    frames: pd.DataFrame, intervals: pd.DataFrame, meta: Mapping[str, Any], logs: list[str]
) -> list[dict[str, Any]]:
    rows = []
    by_log, empty = _by_log(frames), frames.iloc[0:0]
    for log in logs:
        sel = by_log.get(log, empty)
        rows.append(
            {
                "log": log,
                "href": log_page_relpath(log),
                "cameras": sorted(set(sel["topic"].astype(str))) if len(sel) else [],
                "frames": len(sel),
                "flagged": flagged_count(sel),
                "intervals": int((intervals["log"] == log).sum()) if len(intervals) else 0,
                "span": (int(sel["t_ns"].max()) - int(sel["t_ns"].min())) / 1e9
                if len(sel)
                else 0.0,
                "rrd": (meta.get("rrd") or {}).get(log),
            }
        )
    return rows


def _counts(frames: pd.DataFrame, q: list[dict[str, Any]], logs: list[str]) -> str:
    states = {s: sum(1 for r in q if r["state"] == s) for s in STATES}
    review = ", ".join(f"{n} {s}" for s, n in states.items() if n or s == "open")
    return (
        f"{tpl.plural(len(q), 'interval')} ({review}) · {tpl.plural(len(logs), 'log')} · "
        f"{tpl.plural(len(frames), 'frame')}, {flagged_count(frames)} flagged, "
        f"{unobserved_count(frames)} unobserved"
    )


def _index(
    run_dir: Path,
    frames: pd.DataFrame,
    intervals: pd.DataFrame,
    meta: Mapping[str, Any],
    logs: list[str],
    extra_sections: Sequence[tuple[str, str]],
    reviews: Mapping[str, Review],
    review_error: str | None,
) -> str:
    q = queue(frames, intervals, reviews)
    dets = meta.get("detectors", detector_names(frames))
    judged = [("detectors", without_nominal(dets)),
              ("models", meta.get("models")), ("LLM", meta.get("llm"))]  # fmt: skip
    skip = {
        "detectors",
        "models",
        "llm",
        "llm_note",
        "rrd",
        "title",
        "logs",
        "summary",
        *RUN_ACTIVITY,
    }
    skip.update({"not_scanned", "causes", "review_cost"})
    details = [(k, v) for k, v in meta.items() if k not in skip]
    unscanned = not_scanned_groups(meta.get("not_scanned") or [])
    note = notices(meta)
    if review_error:
        note = [("warnings", [review_error]), *note]
    title = str(meta.get("title") or f"logscan report · {Path(run_dir).name}")
    sub = f"{tpl.plural(len(logs), 'log')} · {tpl.plural(len(intervals), 'interval')}"
    outcome_counts = log_outcome_counts(meta, len(logs))
    return _page(
        "index.html.j2",
        root="",
        title=title,
        sub=sub,
        outcome_counts=outcome_counts,
        not_scanned=unscanned,
        causes=cause_cards(load_causes(meta), q),
        review_cost=review_cost(
            meta.get("logs") or {},
            load_causes(meta),
            [(str(r["key"]), str(r["log"]), str(r["state"])) for r in q],
        ),
        created=meta.get("created") or "",
        counts=_counts(frames, q, logs),
        n_warnings=sum(len(lines) for kind, lines in note if kind == "warnings"),
        llm_note=meta.get("llm_note"),
        queue=q,
        filter_detectors=sorted({d for r in q for d in r["detectors"]}),
        filter_logs=sorted({r["log"] for r in q}),
        filter_states=list(STATES),
        run_dir=str(run_dir),
        logs=_log_rows(frames, intervals, meta, logs),
        notices=note,
        coverage=coverage_rows(meta, logs),
        judged=judged,
        distributions=nominal_distributions(dets),
        details=details,
        stale=stale(with_keys(intervals), reviews) if reviews else [],
        extra=[{"title": t, "html": h} for t, h in extra_sections],
    )


# -- per log -----------------------------------------------------------------
def _pick(rows: list[dict[str, Any]], peak_t: int) -> list[dict[str, Any]]:
    if len(rows) <= MAX_THUMBS:
        return rows
    step = (len(rows) - 1) / (MAX_THUMBS - 1)
    idx = {round(i * step) for i in range(MAX_THUMBS)}
    idx |= {i for i, r in enumerate(rows) if int(r["t_ns"]) == peak_t}
    return [rows[i] for i in sorted(idx)]


def _card(q: dict[str, Any], start: int | None, detectors: Sequence[str]) -> dict[str, Any]:
    """Add what the log page shows of one interval (thumbnails, peak frame) to its queue row."""
    rows, peak_t = q["rows"], q["peak_t_ns"]
    thumbs = []
    for r in _pick(rows, peak_t):
        thumb = r.get("thumb")
        thumbs.append({
            "thumb": "../" + thumb if isinstance(thumb, str) and thumb else None,
            "caption": f"{tpl.num(rel_s(r['t_ns'], start), '.1f')} s",
            "peak": int(r["t_ns"]) == peak_t,
        })  # fmt: skip
    peak = peak_row(rows, peak_t)
    desc = peak.get("description")
    reasoning = [o for o in json_list(peak.get("llm_reasoning")) if isinstance(o, Mapping)]
    return {
        **q,
        "thumbs": thumbs,
        "description": desc if isinstance(desc, str) and desc else None,
        "reasoning": [
            {
                "object": o.get("object"),
                "reasoning": o.get("reasoning"),
                "anomaly": bool(o.get("anomaly")),
            }
            for o in reasoning
        ],
        "peak_scores": detector_scores(peak, detectors),
        "reason_note": _REASON_NOTE.get(q["reason_source"], ""),
    }


def _log_inputs(
    run_dir: Path,
    log: str,
    intervals: pd.DataFrame,
    meta: Mapping[str, Any],
    sel: pd.DataFrame,
    dets: list[str],
    reviewed: list[tuple[str, dict[str, Any]]],
) -> dict[str, Any]:
    """Everything a log's page is rendered from (and keyed by); ``dets`` are the run's
    detectors, ``reviewed`` its reviews as plain data (both the same for every page)."""
    ivs = intervals[intervals["log"] == log] if len(intervals) else intervals
    rel = (meta.get("rrd") or {}).get(log)
    return {
        "log": log,
        "run_dir": str(run_dir),
        "sel": sel,
        "ivs": ivs,
        "rrd": None if rel is None else str(Path(run_dir) / str(rel)),
        "dets": dets,
        "notices": notices(meta, log),
        "coverage": coverage_rows(meta, [log]),
        "reviews": reviewed,
        "fused": _fused_of(meta, log, dets),
    }


def _fused_of(meta: Mapping[str, Any], log: str, dets: Sequence[str]) -> list[str]:
    """The detectors whose flags decide a frame of ``log`` (its profile's fused set)."""
    profile = str(((meta.get("logs") or {}).get(log) or {}).get("profile") or "")
    fused = (meta.get("fused") or {}).get(profile)
    return [d for d in dets if d in fused] if fused else list(dets)


def _log_page(inputs: Mapping[str, Any], reviews: Mapping[str, Review]) -> str:
    log, sel, ivs, dets = inputs["log"], inputs["sel"], inputs["ivs"], inputs["dets"]
    start = log_start(sel, log)
    timelines = []
    for topic in sorted(set(sel["topic"].astype(str))) if len(sel) else []:
        tsel = sel[sel["topic"] == topic].sort_values("t_ns")
        tivs = ivs[ivs["topic"] == topic] if len(ivs) else ivs
        timelines.append(
            {"topic": topic, "svg": timeline_svg(tsel, tivs, dets, start_ns=start or 0)}
        )
    q = sorted(queue(sel, ivs, reviews, link_prefix="../"), key=lambda r: r["id"])
    sub = (
        f"{len(sel)} frames · {flagged_count(sel)} flagged · {unobserved_count(sel)} unobserved · "
        f"{tpl.plural(len(ivs), 'interval')}"
    )
    return _page(
        "log.html.j2",
        root="../",
        title=f"logscan · {log}",
        log=log,
        sub=sub,
        rrd=inputs["rrd"],
        run_dir=inputs["run_dir"],
        notices=inputs["notices"],
        coverage=inputs["coverage"],
        timelines=timelines,
        filmstrips=filmstrip(sel, start),
        closest=closest_calls(sel, inputs.get("fused") or dets, start),
        queue=[_card(r, start, dets) for r in q],
    )


def _reviews(
    run_dir: Path, given: Mapping[str, Review] | None
) -> tuple[dict[str, Review], str | None]:
    if given is not None:
        return dict(given), None
    try:
        return load_reviews(run_dir), None
    except ReviewError as err:  # the report still renders; it says the verdicts are missing
        return {}, f"{err}; every interval is shown as open"


def write_report(
    run_dir: Path,
    frames: pd.DataFrame,
    intervals: pd.DataFrame,
    meta: Mapping[str, Any],
    *,
    extra_sections: Sequence[tuple[str, str]] = (),
    reviews: Mapping[str, Review] | None = None,
) -> Path:
    """Write ``run_dir/index.html``, ``run_dir/logs/<slug>.html`` and ``run_dir/report.js``.

    ``frames``/``intervals`` are the results and intervals tables (see
    :mod:`logscan.outputs.tables`), optionally with a ``thumb`` column of
    paths relative to ``run_dir``. ``extra_sections`` are ``(title, trusted
    HTML)`` pairs appended to the index. ``reviews`` are the verdicts to show
    (default: ``run_dir/reviews.json``, when there is one). Returns the index.
    """
    run_dir = Path(run_dir)
    for col in ("log", "topic", "t_ns"):
        if col not in frames.columns:
            raise OutputError(f"{str(run_dir)!r}: results table has no {col!r} column")
    frames = frames.drop(columns=[c for c in _UNUSED if c in frames.columns])
    # pandas deep-copies ``attrs`` into every column and row it hands out: the run table's
    # list of parts (for the next scan, not for the report) doubled the report's time
    frames.attrs = {}
    logs = _logs(frames, intervals, meta)
    revs, review_error = _reviews(run_dir, reviews)
    by_log, empty = _by_log(frames), frames.iloc[0:0]
    try:
        atomic_write_text(run_dir / SCRIPT, tpl.asset(SCRIPT))
        hashes = row_hashes(frames)  # once: each page's key takes its log's rows' hashes
        dets = list(detector_names(frames))
        reviewed = sorted((k, dataclasses.asdict(r)) for k, r in revs.items())
        for log in logs:  # a page whose inputs are unchanged is kept as it is
            sel = by_log.get(log, empty)
            inputs = _log_inputs(run_dir, log, intervals, meta, sel, dets, reviewed)
            path = run_dir / log_page_relpath(log)
            key = page_key(Rows.of(sel, hashes), *(v for k, v in inputs.items() if k != "sel"))
            if not is_current(path, key):
                write_keyed(path, _log_page(inputs, revs), key)
        index = run_dir / "index.html"
        # keyed without the scan's time: an unchanged run only gets its time replaced
        created = str(meta.get("created") or "")
        steady = steady_meta(meta)
        key = page_key(
            Rows.of(frames, hashes),
            bool(created),
            str(run_dir),
            logs,
            intervals,
            steady,
            list(extra_sections),
            reviewed,
            review_error,
        )
        kept = read_keyed(index, key)
        if kept is not None and created:
            kept = stamp_created(kept, created)
        if kept is None:
            kept = _index(
                run_dir, frames, intervals, meta, logs, extra_sections, revs, review_error
            )
        write_keyed(index, kept, key)
    except OSError as err:
        raise OutputError(f"{str(run_dir)!r}: cannot write the HTML report: {err}") from err
    return index


__all__ = ["csp", "esc", "log_page_relpath", "write_report"]
