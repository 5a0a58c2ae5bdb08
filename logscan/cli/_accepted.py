"""``scan --accepted RUN``: fit the detectors on the nominal logs plus the intervals a reviewer
accepted, into the run directory, and scan with those bundles."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import typer

from logscan.cli._common import note, warn
from logscan.errors import ConfigError

#: Where the bundles fitted with accepted data land inside the run directory.
ACCEPTED_MODELS_DIR = "models-accepted"

#: The ``--accepted RUN`` option of ``fit`` and ``scan``.
AcceptedRuns = Annotated[
    list[Path] | None,
    typer.Option(
        "--accepted",
        exists=True,
        file_okay=False,
        help="A run whose accepted intervals (logscan review --accept) are nominal too: the "
        "detectors are fitted on the nominal logs plus them (repeatable).",
    ),
]


def models_with_accepted(cfg: Any, root: Path, run_dir: Path, runs: Sequence[Path]) -> Path:
    """Fit into ``run_dir/models-accepted`` and return it (``--nominal`` or ``root/nominal``)."""
    from logscan.review import fit_with_accepted

    if cfg.models:
        raise ConfigError("--accepted refits the detectors: give --nominal, not --models")
    nominal = Path(cfg.nominal) if cfg.nominal else root / "nominal"
    if not nominal.is_dir():
        raise ConfigError(
            f"{str(nominal)!r}: --accepted needs the nominal logs to fit on (--nominal DIR)"
        )
    out = Path(run_dir) / ACCEPTED_MODELS_DIR
    notes: list[str] = []
    fit_with_accepted(cfg, nominal, out, runs, notes=notes, warn=warn)
    for n in notes:
        note(n)
    return out


__all__ = ["ACCEPTED_MODELS_DIR", "AcceptedRuns", "models_with_accepted"]
