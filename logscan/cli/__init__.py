"""logscan's command line: one module per command, composed here.

Each command module exposes ``register(app)``; the bodies are thin and call one
library function each. Only :class:`~logscan.errors.LogscanError` is caught, and
printed as one line.

Commands that live outside the package come in through the ``logscan.commands``
entry-point group: each entry names a ``register(app)`` callable. The sample-log
generator (``tools/samplegen``, a development tool) adds ``logscan samples`` that way;
where it is not installed, ``logscan samples`` says how to install it in one line.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Iterable
from importlib.metadata import EntryPoint, entry_points

import typer

from logscan.cli._common import fail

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
    "llm",
)

#: The entry-point group of command plugins.
COMMAND_GROUP = "logscan.commands"

#: Plugin commands logscan knows about, and the line it prints when one is not installed.
KNOWN_PLUGINS = {
    "samples": (
        "the sample-log generator is a development tool, not installed here: "
        "run scripts/setup.sh --dev (or pip install -e tools/samplegen)"
    ),
}


def _missing(target: typer.Typer, name: str, hint: str) -> None:
    """``logscan NAME``: one error line saying how to install the plugin that provides it."""

    def command() -> None:
        raise fail(f"logscan {name}: {hint}")

    command.__doc__ = f"(not installed) {hint}."
    target.command(
        name, context_settings={"allow_extra_args": True, "ignore_unknown_options": True}
    )(command)


def load_plugins(target: typer.Typer, plugins: Iterable[EntryPoint]) -> list[str]:
    """Register each ``logscan.commands`` entry point on ``target``; return their names.

    A plugin that fails to load costs one warning line on stderr, never the CLI.
    """
    loaded: list[str] = []
    for ep in sorted(plugins, key=lambda e: e.name):
        try:
            ep.load()(target)
        except Exception as err:  # a broken plugin must not break `logscan scan`
            cause = " ".join(f"{type(err).__name__}: {err}".split())
            print(
                f"warning: logscan command plugin {ep.name!r} ({ep.value}) failed to load: {cause}",
                file=sys.stderr,
            )
            continue
        loaded.append(ep.name)
    return loaded


def build_app(plugins: Iterable[EntryPoint]) -> typer.Typer:
    """The ``logscan`` command: the modules in :data:`COMMANDS`, then ``plugins``."""
    target = typer.Typer(
        name="logscan",
        help="Find semantic anomalies in recorded robot logs (MCAP, ROS 1 .bag, ROS 2 bags).",
        no_args_is_help=True,
        add_completion=False,
        pretty_exceptions_enable=False,
    )
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"logscan.cli.{name}")
        except ModuleNotFoundError as err:  # pragma: no cover - only while a command is being built
            if err.name != f"logscan.cli.{name}":
                raise
            continue
        module.register(target)
    loaded = load_plugins(target, plugins)
    for name, hint in KNOWN_PLUGINS.items():
        if name not in loaded:
            _missing(target, name, hint)
    return target


app = build_app(entry_points(group=COMMAND_GROUP))


def main() -> None:
    app()


__all__ = ["COMMAND_GROUP", "KNOWN_PLUGINS", "app", "build_app", "load_plugins", "main"]
