"""``logscan report``: rebuild a run's HTML report from its results."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from logscan.cli._common import one_line_errors, say


def report_command(
    run: Annotated[Path, typer.Argument(exists=True, file_okay=False, help="A run directory.")],
) -> None:
    """Rebuild index.html and the per-log pages from results.parquet (and eval.json if present)."""
    from logscan.reporting import rebuild_report

    with one_line_errors():
        index = rebuild_report(run)
    say(f"report: {index}")


def register(app: typer.Typer) -> None:
    app.command("report")(report_command)
