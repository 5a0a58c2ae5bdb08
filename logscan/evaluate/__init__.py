"""Evaluate a scan against ground truth with the paper's protocol (issue 7).

``evaluate(results, truth)`` applies the driving protocol (Tables 1/3), the
manipulation tables (5/6) and threshold-free AUROC/AUPRC; ``render_eval_html``
and ``rich_tables`` present the result. Pure: no log reading here.
"""

from __future__ import annotations

from logscan.evaluate.groundtruth import (
    GroundTruth,
    LogTruth,
    load_groundtruth,
    match_logs,
    truth_from_topic,
)
from logscan.evaluate.protocol import Counts, count_log, detector_names
from logscan.evaluate.render import render_eval_html, render_eval_page, rich_tables
from logscan.evaluate.result import EvalResult, evaluate, result_from_json

__all__ = [
    "Counts",
    "EvalResult",
    "GroundTruth",
    "LogTruth",
    "count_log",
    "detector_names",
    "evaluate",
    "load_groundtruth",
    "match_logs",
    "render_eval_html",
    "render_eval_page",
    "result_from_json",
    "rich_tables",
    "truth_from_topic",
]
