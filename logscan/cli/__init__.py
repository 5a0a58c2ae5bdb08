"""logscan's command line: one module per command, composed here.

Each command module exposes ``register(app)``; the bodies are thin and call one
library function each. Only :class:`~logscan.errors.LogscanError` is caught, and
printed as one line.

Commands that live outside the package come in through the ``logscan.commands``
entry-point group: each entry names a ``register(app)`` callable. The sample-log
generator (``tools/samplegen``, a development tool) adds ``logscan samples`` that way;
where it is not installed, ``logscan samples`` says how to install it in one line.

Start-up stays cheap: a core command's module is imported only when that command
runs (or its own ``--help`` is asked for); ``logscan --help`` lists the core commands
from :data:`SUMMARIES`, so ``logscan info`` never pays for torch, pandas or the scan
package (``tests/cli/test_lazy_imports.py``, ``bench/cli.py``).
"""

from __future__ import annotations

import gc
import importlib
import os
import sys
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import typer
import typer.main
from typer.core import TyperCommand, TyperGroup

from logscan.cli._common import fail

if TYPE_CHECKING:
    from importlib.metadata import EntryPoint

    from typer._click import Command, Context, HelpFormatter  # typer's vendored click

#: Command modules, in the order ``logscan --help`` lists them.
COMMANDS = (
    "scan",
    "info",
    "frames",
    "view",
    "report",
    "review",
    "export",
    "find",
    "eval",
    "fit",
    "cache",
    "llm",
)

#: First paragraph of each core command's help, for ``logscan --help`` without importing
#: the command modules (a test checks them against the commands' own help).
SUMMARIES = {
    "scan": "Scan a log directory: sample, describe, detect, fuse, and write results, "
    "recordings and a report.",
    "info": "List every log under PATH: format, time span, each topic's type, count, rate and "
    "role, and per camera the perception that describes it, its lag and the coverage a scan "
    "would get.",
    "frames": "Sample camera frames at RATE Hz and write them as <topic>/<t_ns>.jpg|png plus "
    "index.csv.",
    "view": "Open the rerun viewer on a recording (analytics disabled).",
    "report": "Rebuild index.html and the per-log pages from results.parquet (and eval.json if "
    "present).",
    "review": "List the open intervals of RUN, or record a verdict on one (stored in "
    "RUN/reviews.json).",
    "export": "Export a run's tables, or extract the event clips of its intervals.",
    "find": "Find the moments of RUN... like a text, or like an interval or moment (--like).",
    "eval": "TPR/FNR/TNR/FPR (paper Tables 1/3), manipulation Tables 5/6, AUROC/AUPRC per "
    "detector.",
    "fit": "Fit the detectors on nominal logs (one bundle per profile found).",
    "cache": "Inspect or clear the result cache (LLM answers, descriptions, features).",
    "llm": "Check an OpenAI-compatible LLM endpoint.",
}

#: Commands whose outputs are all written and closed by logscan itself when they return:
#: their process ends without a last garbage collection of the objects still alive, which
#: for a short command is a sizeable share of its time (``gc.freeze``; objects are still
#: freed as their modules are torn down, only reference cycles are left to the operating
#: system).
QUICK_EXIT = frozenset({"info", "frames"})

#: Commands that do no linear algebra. numpy's and OpenCV's OpenBLAS each start a thread
#: per further core when they load, and those threads spin for a while waiting for work
#: that never comes, on the cores the command's own reading and JPEG checking need. For
#: these commands they start none
#: (``OPENBLAS_NUM_THREADS=1`` unless the user set it; it must be set before numpy loads).
NO_BLAS_THREADS = frozenset({"info", "frames"})

#: ``ctx.meta`` key set while the top-level help lists the commands.
_LISTING = "logscan.cli.listing"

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


def load_command(name: str) -> Command | None:
    """The click command of core command ``name``: imports ``logscan.cli.<name>`` now."""
    try:
        module = importlib.import_module(f"logscan.cli.{name}")
    except ModuleNotFoundError as err:  # pragma: no cover - only while a command is being built
        if err.name != f"logscan.cli.{name}":
            raise
        return None
    holder = typer.Typer(
        add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None
    )
    module.register(holder)
    return typer.main.get_group(holder).commands.get(name)


class LazyGroup(TyperGroup):
    """The ``logscan`` group: core commands are loaded by name, on first use."""

    def list_commands(self, ctx: Context) -> list[str]:
        return [*COMMANDS, *(n for n in self.commands if n not in COMMANDS)]

    def get_command(self, ctx: Context, cmd_name: str) -> Command | None:
        if cmd_name in COMMANDS and cmd_name not in self.commands:
            if ctx.meta.get(_LISTING):  # the listing only needs the one-line summary
                return TyperCommand(cmd_name, help=SUMMARIES[cmd_name])
            command = load_command(cmd_name)
            if command is None:  # pragma: no cover - only while a command is being built
                return None
            self.commands[cmd_name] = command
        return super().get_command(ctx, cmd_name)

    def format_help(self, ctx: Context, formatter: HelpFormatter) -> None:
        ctx.meta[_LISTING] = True
        try:
            super().format_help(ctx, formatter)
        finally:
            ctx.meta.pop(_LISTING, None)


def _root() -> None:
    """Find semantic anomalies in recorded robot logs (MCAP, ROS 1 .bag, ROS 2 bags)."""


def build_app(plugins: Iterable[EntryPoint]) -> typer.Typer:
    """The ``logscan`` command: the modules in :data:`COMMANDS` (loaded lazily), then ``plugins``."""
    target = typer.Typer(
        name="logscan",
        cls=LazyGroup,
        rich_markup_mode=None,  # plain help: typer's rich help imports rich's markdown on every call
        help="Find semantic anomalies in recorded robot logs (MCAP, ROS 1 .bag, ROS 2 bags).",
        no_args_is_help=True,
        add_completion=False,
        pretty_exceptions_enable=False,
    )
    target.callback()(_root)  # a group even when no plugin adds a registered command
    loaded = load_plugins(target, plugins)
    for name, hint in KNOWN_PLUGINS.items():
        if name not in loaded:
            _missing(target, name, hint)
    return target


def installed_plugins() -> list[EntryPoint]:
    """The installed ``logscan.commands`` entry points (reads every installed package's
    metadata, plus each plugin's own imports when it registers)."""
    from importlib.metadata import entry_points

    return list(entry_points(group=COMMAND_GROUP))


_APP: typer.Typer | None = None


def _full_app() -> typer.Typer:
    """The full command, plugins included, built once."""
    global _APP
    if _APP is None:
        _APP = build_app(installed_plugins())
    return _APP


def __getattr__(name: str) -> Any:
    """``app``: :func:`_full_app`, built on first use."""
    if name != "app":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return _full_app()


def main(argv: list[str] | None = None) -> None:
    """Run ``logscan``. A core command (``logscan info ...``) runs without looking for
    plugins: they add commands of their own names, which that command line does not name."""
    args = sys.argv[1:] if argv is None else argv
    command = args[0] if args else None
    if command in NO_BLAS_THREADS:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        app = build_app(()) if command in COMMANDS else _full_app()
        app(args, prog_name="logscan")
    finally:
        if command in QUICK_EXIT:
            gc.freeze()  # the exit's last collection skips what is alive now


__all__ = [
    "COMMANDS",
    "COMMAND_GROUP",
    "KNOWN_PLUGINS",
    "NO_BLAS_THREADS",
    "SUMMARIES",
    "LazyGroup",
    "app",
    "build_app",
    "load_command",
    "load_plugins",
    "main",
]
