"""``logscan eval``: score a scan against ground truth with the paper's protocol.

Ground truth comes from ``--groundtruth`` (JSON or CSV sidecar), else the
scanned root's ``groundtruth.json``, else the logs' ``/groundtruth/anomaly``
topic. Writes ``RUN/eval.json`` and ``RUN/eval.html`` and, when the report
writer is available, refreshes the run's HTML report with an Evaluation
section.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from logscan.cli._common import console, one_line_errors, say, warn
from logscan.errors import ConfigError, LogscanError
from logscan.evaluate import rich_tables
from logscan.evaluate.render import name_list, summary_lines
from logscan.evaluate.runner import (  # re-exported for older callers
    excluded,
    load_run,
    message_text,
    resolve_groundtruth,
    run_eval,
    truth_from_logs,
    write_eval_outputs,
)


def eval_command(
    run: Annotated[
        Path, typer.Argument(exists=True, file_okay=False, help="A run directory written by scan.")
    ],
    groundtruth: Annotated[
        Path | None,
        typer.Option(
            "--groundtruth",
            "-g",
            exists=True,
            dir_okay=False,
            help="Ground-truth JSON or CSV sidecar.",
        ),
    ] = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print eval.json to stdout instead of tables.")
    ] = False,
    exclude: Annotated[
        list[str] | None,
        typer.Option(
            "--exclude", "-x", help="Glob of logs to leave out, e.g. 'nominal/*' (repeatable)."
        ),
    ] = None,
    reviews: Annotated[
        bool,
        typer.Option(
            "--reviews",
            help="Logs without labels take their ground truth from the run's review verdicts "
            "(confirmed intervals anomalous, accepted ones normal).",
        ),
    ] = False,
) -> None:
    """TPR/FNR/TNR/FPR (paper Tables 1/3), manipulation Tables 5/6, AUROC/AUPRC per detector."""
    with one_line_errors():
        try:
            result, written = run_eval(run, groundtruth, exclude or (), warn=warn, reviews=reviews)
        except LogscanError:
            raise
        except (OSError, ValueError, KeyError) as err:
            raise ConfigError(
                f"{str(run)!r}: evaluation failed: {type(err).__name__}: {err}"
            ) from err
    if as_json:
        typer.echo(json.dumps(result.to_json(), indent=2, allow_nan=False))
        return
    m = result.match
    say(f"ground truth: {result.groundtruth_source} ({len(m.matched)} log(s) matched)")
    if m.unmatched:
        warn(f"{len(m.unmatched)} scanned log(s) have no ground truth: {name_list(m.unmatched)}")
    if m.missing:
        warn(f"{len(m.missing)} ground-truth log(s) are not in the run: {name_list(m.missing)}")
    for table in rich_tables(result):
        console.print(table)
    for line in summary_lines(result):
        console.print(line, highlight=False)
    for path in written:
        say(f"wrote {path}")


def register(app: typer.Typer) -> None:
    app.command("eval")(eval_command)


__all__ = [
    "eval_command",
    "excluded",
    "load_run",
    "message_text",
    "register",
    "resolve_groundtruth",
    "run_eval",
    "truth_from_logs",
    "write_eval_outputs",
]
