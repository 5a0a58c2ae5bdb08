"""Rebuild a run's HTML report from what the run directory holds."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import pandas as pd

from logscan.pipeline.run import Run

log = logging.getLogger("logscan")


def eval_sections(run_dir: Path) -> list[tuple[str, str]]:
    """The evaluation section, when ``logscan eval`` has written ``eval.json``."""
    path = run_dir / "eval.json"
    if not path.is_file():
        return []
    try:
        from logscan.evaluate import render_eval_html, result_from_json

        result = result_from_json(json.loads(path.read_text(encoding="utf-8")))
        return [("Evaluation", render_eval_html(result))]
    except Exception as err:  # a stale or foreign eval.json must not break the report
        log.warning("%s: evaluation not included in the report: %s", path, err)
        return []


def rebuild_report(run_dir: Path) -> Path:
    from logscan.outputs.html import write_report

    run = Run.load(run_dir)
    return write_report(
        run_dir, run.frames, run.intervals, run.meta, extra_sections=eval_sections(run_dir)
    )


def review_queue(run_dir: Path | str, *, include_all: bool = False) -> list[dict[str, Any]]:
    """The run's intervals as the report's queue shows them (most anomalous first), with state.

    Only open intervals unless ``include_all``. Reasons come from the results
    table when the run has one (without it, from the intervals table alone).
    """
    from logscan.outputs.report_data import queue
    from logscan.review import ReviewError, load_intervals, load_reviews

    run_dir = Path(run_dir)
    intervals = load_intervals(run_dir)
    results = run_dir / "results.parquet"
    try:
        frames = pd.read_parquet(results) if results.is_file() else pd.DataFrame()
    except Exception as err:  # pyarrow raises several types for a damaged file
        raise ReviewError(f"{str(results)!r}: cannot read the results: {err}") from err
    if not len(frames):
        frames = pd.DataFrame({"log": pd.Series(dtype=str), "topic": pd.Series(dtype=str),
                               "t_ns": pd.Series(dtype="int64")})  # fmt: skip
    rows = queue(frames, intervals.drop(columns="key"), load_reviews(run_dir))
    return [r for r in rows if include_all or r["state"] == "open"]


__all__ = ["eval_sections", "rebuild_report", "review_queue"]
