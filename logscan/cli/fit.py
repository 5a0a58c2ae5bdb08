"""``logscan fit``: fit every detector on nominal logs into a versioned bundle."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from logscan.cli._accepted import AcceptedRuns
from logscan.cli._common import note, one_line_errors, say, warn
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
    accepted: AcceptedRuns = None,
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
    for n in notes:
        note(n)
    for profile, path in written.items():
        say(f"{profile}: {path}")


def register(app: typer.Typer) -> None:
    app.command("fit")(fit_command)
