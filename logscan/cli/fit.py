"""``logscan fit``: fit every detector on nominal logs into a versioned bundle."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from logscan.cli._common import console, err_console, one_line_errors, warn
from logscan.config import load_config


def fit_command(
    nominal: Annotated[
        Path, typer.Argument(exists=True, file_okay=False, help="Folder of nominal logs.")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Models folder to write.")],
    config: Annotated[
        Path | None, typer.Option("--config", "-c", exists=True, dir_okay=False)
    ] = None,
    detectors: Annotated[str | None, typer.Option(help="Comma-separated detector names.")] = None,
    accepted: Annotated[
        list[Path] | None,
        typer.Option(
            "--accepted",
            exists=True,
            file_okay=False,
            help="A run whose accepted intervals (logscan review --accept) are nominal too (repeatable).",
        ),
    ] = None,
) -> None:
    """Fit the detectors on nominal logs (one bundle per profile found)."""
    from logscan.models import fit_models

    with one_line_errors():
        cfg = load_config(config, {"scan.detectors": detectors.split(",") if detectors else None})
        notes: list[str] = []
        if accepted:
            from logscan.review import fit_with_accepted

            written = fit_with_accepted(cfg, nominal, out, accepted, notes=notes, warn=warn)
        else:
            written = fit_models(cfg, nominal, out, notes)
    for note in notes:
        err_console.print(f"[cyan]note:[/cyan] {escape(note)}", highlight=False, soft_wrap=True)
    for profile, path in written.items():
        console.print(f"{profile}: {path}")


def register(app: typer.Typer) -> None:
    app.command("fit")(fit_command)
