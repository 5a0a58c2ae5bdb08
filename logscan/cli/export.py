"""``logscan export``: tables as csv/json/parquet, and event clips as MCAP."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from logscan.cli._common import one_line_errors, say


def export_command(
    run: Annotated[
        Path,
        typer.Argument(exists=True, file_okay=False, help="A run directory (or a find result)."),
    ],
    fmt: Annotated[str | None, typer.Option("--format", "-f", help="csv, json or parquet.")] = None,
    clips: Annotated[
        bool,
        typer.Option("--clips", help="Write an MCAP clip of every flagged interval (or find hit)."),
    ] = False,
    pad: Annotated[
        str, typer.Option(help="Padding around each interval, e.g. 10s, 500ms.")
    ] = "10s",
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Output folder (default: inside the run).")
    ] = None,
) -> None:
    """Export a run's tables, or extract the event clips of its intervals."""
    if not fmt and not clips:
        fmt = "csv"
    with one_line_errors():
        written: list[Path] = []
        if fmt:
            from logscan.outputs.export import export_tables

            if fmt not in ("csv", "json", "parquet"):
                raise typer.BadParameter(f"--format must be csv, json or parquet, not {fmt!r}")
            written += export_tables(run, fmt, out)  # type: ignore[arg-type]
        if clips:
            from logscan.clips import export_clips, parse_duration
            from logscan.search.result import export_clips as export_hits
            from logscan.search.result import is_result

            if is_result(run):  # a `logscan find` result: each hit cut from its source log
                written += export_hits(run, pad_ns=parse_duration(pad), dest=out)
            else:
                written += export_clips(run, pad_ns=parse_duration(pad), out=out)
    for path in written:
        say(str(path))


def register(app: typer.Typer) -> None:
    app.command("export")(export_command)
