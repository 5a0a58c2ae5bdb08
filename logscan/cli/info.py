"""``logscan info PATH``: every log under PATH with its topics, roles and rates."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from logscan.cli._common import console, error, one_line_errors, warn
from logscan.logs.export import InfoResult, read_infos
from logscan.records import LogInfo, as_plain


def _info_json(info: LogInfo) -> dict[str, Any]:
    d: dict[str, Any] = as_plain(info)
    d["duration_s"] = info.duration_s
    for t, topic in zip(d["topics"], info.topics, strict=True):
        t["rate_hz"] = topic.rate_hz
    d["cameras"] = [t.name for t in info.topics_with_role("camera")]
    d["perception"] = [t.name for t in info.topics_with_role("perception")]
    return d


def _print_table(info: LogInfo) -> None:
    span = f"{info.duration_s:.1f} s" if info.start_ns is not None else "empty"
    console.print(f"[bold]{escape(info.path)}[/bold]  {info.format}  {span}", highlight=False)
    rows = [
        (
            t.name,
            t.msgtype,
            str(t.count),
            f"{t.rate_hz:.2f}" if t.rate_hz is not None else "-",
            t.role,
        )
        for t in info.topics
    ]
    table = Table(show_edge=False, pad_edge=False, box=None)
    for k, col in enumerate(("topic", "type", "count", "rate Hz", "role")):
        widest = max([len(col), *(len(r[k]) for r in rows)])
        table.add_column(
            col, justify="right" if k in (2, 3) else "left", min_width=widest, no_wrap=True
        )
    for row in rows:
        table.add_row(*(escape(cell) for cell in row))  # names from the log are literal text
    wide = Console(width=max(console.width, table_width(rows)), highlight=False)
    wide.print(table)  # never cut topic or type names
    console.print()


def table_width(rows: Sequence[Sequence[str]]) -> int:
    """Characters a topic table needs so that no name is cut."""
    if not rows:
        return 0
    return sum(max(len(r[k]) for r in rows) for k in range(len(rows[0]))) + 4 * len(rows[0])


def info_command(
    path: Annotated[
        Path, typer.Argument(exists=True, help="A log file, ROS 2 bag folder or directory of logs.")
    ],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of tables.")] = False,
) -> None:
    """List every log under PATH: format, time span, and each topic's type, count, rate and role."""
    with one_line_errors():
        results: list[InfoResult] = read_infos(path)
    for r in results:
        if r.error is not None:
            error(r.error)
        elif r.info is not None:
            for w in r.info.warnings:
                warn(w)
    if as_json:
        doc = {
            "logs": [_info_json(r.info) for r in results if r.info is not None],
            "errors": [
                {"path": str(r.path), "error": r.error} for r in results if r.error is not None
            ],
        }
        typer.echo(json.dumps(doc, indent=2))
    else:
        for r in results:
            if r.info is not None:
                _print_table(r.info)
        if not results:
            warn(f"{str(path)!r}: no logs found (.mcap, .bag, .db3, ROS 2 bag folders)")
    if any(r.error is not None for r in results):
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.command("info")(info_command)
