"""``logscan frames LOG --out DIR``: export the sampled camera frames with an index.csv."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from logscan.cli._common import error, fail, one_line_errors, say, warn
from logscan.logs.export import corrupt_summary, export_frames


def frames_command(
    log: Annotated[Path, typer.Argument(exists=True, help="A log file or ROS 2 bag folder.")],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Directory for the images and index.csv.")
    ],
    topic: Annotated[
        list[str] | None,
        typer.Option("--topic", "-t", help="Camera topic (repeatable; default: all cameras)."),
    ] = None,
    rate: Annotated[float, typer.Option("--rate", min=0.001, help="Sampling rate in Hz.")] = 2.0,
    header_time: Annotated[
        bool, typer.Option("--header-time", help="Sample on header stamps instead of log time.")
    ] = False,
) -> None:
    """Sample camera frames at RATE Hz and write them as <topic>/<t_ns>.jpg|png plus index.csv.

    Exits 1 when a camera could not be read or has no good frame (the others are
    still written); corrupt frames are reported in one line per log.
    """
    with one_line_errors():
        result = export_frames(log, out, topic or None, rate, "header" if header_time else "log")
    for w in result.warnings:
        warn(w)
    summary = corrupt_summary(log, result.stats)
    if summary is not None:
        warn(summary)
    for st in result.stats:
        say(
            f"{st.topic}: {st.sampled} frames of {st.messages} messages at {st.rate_hz:g} Hz"
            f" ({st.gaps} gaps, {st.skipped} corrupt)"
        )
    say(f"wrote {result.files} images and {result.index}")
    for problem in result.errors:
        error(problem)
    if not result.stats:
        raise fail(f"{str(log)!r}: no camera topics")
    if result.errors:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.command("frames")(frames_command)
