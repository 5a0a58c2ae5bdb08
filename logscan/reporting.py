"""Rebuild a run's HTML report from what the run directory holds."""

from __future__ import annotations

import json
import logging
from pathlib import Path

from logscan.scan.run import Run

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


__all__ = ["eval_sections", "rebuild_report"]
