"""``logscan samples OUTDIR``: write the sample logs, ground truth and contact sheet."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import Progress

from logscan.cli._common import console, one_line_errors


def samples_command(
    outdir: Annotated[
        Path, typer.Argument(help="Folder to write the samples into (created if missing).")
    ],
    only: Annotated[
        list[str] | None,
        typer.Option(
            "--only", help="Write only this log (name like drive/strange_object_01); repeatable."
        ),
    ] = None,
    no_contact_sheet: Annotated[
        bool, typer.Option("--no-contact-sheet", help="Skip contact_sheet.png.")
    ] = False,
) -> None:
    """Generate the driving and manipulation sample logs (deterministic: a rerun is byte-identical)."""
    from logscan_samplegen import generate_samples, select

    with one_line_errors():
        specs = select(only)
        with Progress(console=console, transient=True) as progress:
            task = progress.add_task("rendering", total=len(specs))

            def step(spec: object) -> None:
                progress.update(task, advance=1, description=str(getattr(spec, "name", "")))

            result = generate_samples(
                outdir, only, contact_sheet=not no_contact_sheet, progress=step
            )
    size = sum(f.stat().st_size for f in result.files)
    console.print(
        f"wrote {len(result.logs)} logs ({size / 1e6:.1f} MB) and groundtruth.json to {outdir}",
        highlight=False,
    )


def register(app: typer.Typer) -> None:
    app.command("samples")(samples_command)
