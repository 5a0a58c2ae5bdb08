"""logscan's command line: one module per command, composed here.

Each command module exposes ``register(app)``; the bodies are thin and call one
library function each. Only :class:`~logscan.errors.LogscanError` is caught, and
printed as one line.
"""

from __future__ import annotations

import importlib

import typer

#: Command modules, in the order ``logscan --help`` lists them.
COMMANDS = (
    "scan",
    "info",
    "frames",
    "view",
    "report",
    "review",
    "export",
    "eval",
    "fit",
    "cache",
    "samples",
    "llm",
)

app = typer.Typer(
    name="logscan",
    help="Find semantic anomalies in recorded robot logs (MCAP, ROS 1 .bag, ROS 2 bags).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

for _name in COMMANDS:
    try:
        _module = importlib.import_module(f"logscan.cli.{_name}")
    except ModuleNotFoundError as _err:  # pragma: no cover - only while a command is being built
        if _err.name != f"logscan.cli.{_name}":
            raise
        continue
    _module.register(app)


def main() -> None:
    app()


__all__ = ["app", "main"]
