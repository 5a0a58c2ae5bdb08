"""``logscan info PATH``: every log under PATH with its topics, roles and rates."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from logscan.cli._common import console, error, literal, one_line_errors, printable, say, warn
from logscan.logs.export import InfoResult, read_infos
from logscan.records import LogInfo, as_plain

if TYPE_CHECKING:
    from logscan.config import ScanConfig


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
    console.print(f"[bold]{literal(info.path)}[/bold]  {info.format}  {span}", highlight=False)
    rows = [
        (
            printable(t.name),  # names from the log: escapes shown, not sent
            printable(t.msgtype),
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
        table.add_row(*(escape(cell) for cell in row))  # markup characters literal
    wide = Console(width=max(console.width, table_width(rows)), highlight=False, emoji=False)
    wide.print(table)  # never cut topic or type names
    console.print()


def _print_video(streams: Sequence[Any]) -> None:
    """Per video camera: codec, resolution, frame rate and keyframe interval (GOP)."""
    if not streams:
        return
    rows = []
    for v in streams:
        size = f"{v.width}x{v.height}" if v.width else "-"
        rate = f"{v.rate_hz:.2f}" if v.rate_hz else "-"
        gop = f"{v.gop_frames:g} frames / {v.gop_s:.2f} s" if v.gop_frames else "-"
        keys = f"{v.keyframes} in {v.packets_read} packets" if v.packets_read else "-"
        rows.append((printable(v.topic), v.codec, size, rate, gop, keys))
    table = Table(show_edge=False, pad_edge=False, box=None)
    for col in ("video camera", "codec", "size", "fps", "GOP", "keyframes"):
        table.add_column(col, no_wrap=True)
    for row in rows:
        table.add_row(*(escape(cell) for cell in row))
    Console(width=max(console.width, table_width(rows)), highlight=False, emoji=False).print(table)
    console.print()


def table_width(rows: Sequence[Sequence[str]]) -> int:
    """Characters a topic table needs so that no name is cut."""
    if not rows:
        return 0
    return sum(max(len(r[k]) for r in rows) for k in range(len(rows[0]))) + 4 * len(rows[0])


def perception_plans(results: Sequence[InfoResult], cfg: ScanConfig) -> dict[str, dict[str, Any]]:
    """Per readable log: each camera's perception link and planned coverage (no scan)."""
    from logscan.describe import context_for, describer_from_config
    from logscan.describe.coverage import plan_coverage, vision_infos
    from logscan.errors import LogscanError
    from logscan.logs import open_log, select_sample_indices

    out: dict[str, dict[str, Any]] = {}
    describer = describer_from_config(cfg.describe)
    for r in results:
        if r.info is None:
            continue
        try:
            with open_log(r.path) as lg:
                ctx = context_for(lg, describer)
                plans = plan_coverage(
                    lg,
                    describer,
                    select=lambda t: select_sample_indices(t, cfg.rate_hz),
                    context=ctx,
                )
                out[str(r.path)] = {
                    "cameras": [p.as_dict() for p in plans],
                    "vision_info": vision_infos(ctx),
                }
        except LogscanError as err:
            out[str(r.path)] = {"error": str(err)}
    return out


def _print_perception(plan: dict[str, Any], rate_hz: float) -> None:
    """The per-camera perception table of one log, then its notes."""
    if "error" in plan:
        warn(f"perception plan: {plan['error']}")
        return
    if not plan["cameras"]:  # one line, not an empty table
        say("no camera topic: a scan skips this log (nothing to sample)")
        console.print()
        return
    rows = []
    for c in plan["cameras"]:
        cov = c["coverage"]
        rows.append(
            (
                printable(c["camera"]),
                printable(c["perception_topic"] or "-"),
                c["association"],
                c["match_by"],
                "-" if c["lag_ms"] is None else f"{c['lag_ms']:.0f}",
                f"{c['tolerance_ms']:.0f}" if c["perception_topic"] else "-",
                f"{c['described'] + c['empty']}/{c['sampled']}"
                + ("" if cov is None else f" {100 * cov:.0f} %"),
            )
        )
    cols = ("camera", "perception", "association", "match", "lag ms", "tol ms", "coverage")
    table = Table(show_edge=False, pad_edge=False, box=None, title_justify="left")
    for k, col in enumerate(cols):
        widest = max([len(col), *(len(r[k]) for r in rows)])
        table.add_column(col, justify="right" if k >= 4 else "left", min_width=widest, no_wrap=True)
    for row in rows:
        table.add_row(*(escape(cell) for cell in row))  # topic names: markup literal
    console.print(f"perception per camera ({rate_hz:g} Hz frames):", highlight=False)
    Console(width=max(console.width, table_width(rows)), highlight=False, emoji=False).print(table)
    for line in plan["vision_info"]:
        say(f"perception pipeline: {line}")  # names from the log's VisionInfo
    for c in plan["cameras"]:
        for w in c["warnings"]:
            warn(w)
    console.print()


def info_command(
    path: Annotated[
        Path, typer.Argument(exists=True, help="A log file, ROS 2 bag folder or directory of logs.")
    ],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of tables.")] = False,
    config: Annotated[
        Path | None,
        typer.Option("--config", "-c", exists=True, help="logscan.toml ([describe] settings)."),
    ] = None,
    labels: Annotated[
        Path | None,
        typer.Option("--labels", exists=True, help="Label map for numeric class ids."),
    ] = None,
) -> None:
    """List every log under PATH: format, time span, each topic's type, count, rate and role,
    and per camera the perception that describes it, its lag and the coverage a scan would get."""
    from logscan.config import load_config

    with one_line_errors():
        results: list[InfoResult] = read_infos(path)
        cfg = load_config(config, {"describe.annotations.labels": str(labels) if labels else None})
        plans = perception_plans(results, cfg)
    for r in results:
        if r.error is not None:
            error(r.error)
        elif r.info is not None:
            for w in r.info.warnings:
                warn(w)
            for e in r.info.errors:  # listed below all the same: what it holds, unreadable
                error(e)
    if as_json:
        doc = {
            "logs": [
                {
                    **_info_json(r.info),
                    "video": [v.as_dict() for v in r.video],
                    "perception_plan": plans.get(str(r.path)),
                }
                for r in results
                if r.info is not None
            ],
            "errors": [
                {"path": str(r.path), "error": r.error} for r in results if r.error is not None
            ],
        }
        typer.echo(json.dumps(doc, indent=2))
    else:
        for r in results:
            if r.info is not None:
                _print_table(r.info)
                _print_video(r.video)
                if str(r.path) in plans:
                    _print_perception(plans[str(r.path)], cfg.rate_hz)
        if not results:
            warn(f"{str(path)!r}: no logs found (.mcap, .bag, .db3, ROS 2 bag folders)")
    if any(r.error is not None or (r.info is not None and r.info.errors) for r in results):
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.command("info")(info_command)
