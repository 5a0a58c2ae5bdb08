"""Helpers shared by the command modules: one-line errors and consoles."""

from __future__ import annotations

import re
import sys
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

import typer
from rich.console import Console, ConsoleDimensions
from rich.markup import escape

from logscan.config_compat import ConfigDeprecationWarning
from logscan.errors import ConfigError, LogscanError

T = TypeVar("T")

#: The width of output that does not go to a terminal (a pipe, a file, CI's log): wide
#: enough that rich never cuts a path or a table cell (tables keep their natural width).
PIPE_WIDTH = 100_000


class _Console(Console):
    """A rich console that cuts nothing when its output is not a terminal.

    rich assumes 80 columns (or ``$COLUMNS``) for a pipe and ellipsises table cells and
    wraps lines to fit: a path in ``logscan scan | tee scan.txt`` came out as ``drive…``.
    """

    @property
    def size(self) -> ConsoleDimensions:
        if self.is_terminal:
            return Console.size.fget(self)  # type: ignore[attr-defined]
        return ConsoleDimensions(PIPE_WIDTH, Console.size.fget(self).height)  # type: ignore[attr-defined]

    @size.setter
    def size(self, new_size: tuple[int, int]) -> None:
        Console.size.fset(self, new_size)  # type: ignore[attr-defined]


#: ``emoji=False``: rich would turn ``:smile:`` in a topic name or an LLM's reason into
#: an emoji; untrusted text is printed as it is (markup is escaped by each caller).
console = _Console(emoji=False)
err_console = _Console(stderr=True, emoji=False)


#: C0 and C1 control characters and DEL. A name or a cause from a log printed as it is
#: would reach the terminal as an escape sequence (colours, the window title, the
#: clipboard); rich passes ESC through.
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")


def printable(text: str) -> str:
    """``text`` with each control character shown as its escape (``\\x1b``), never sent."""
    return _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}", text)


def literal(text: str) -> str:
    """Untrusted text (a topic, a path, a server's words) for a rich table cell or a line
    with markup: control characters shown as escapes, markup characters literal."""
    return escape(printable(text))


def _line(message: str) -> str:
    """Untrusted text (topic names, causes) as one line of literal text for rich."""
    return literal(" ".join(message.split()))


def say(text: str) -> None:
    """Print ``text`` on stdout as it is: no markup, emoji or highlighting (paths, topics),
    control characters shown as escapes."""
    console.print(printable(text), markup=False, highlight=False, soft_wrap=True)


def error(message: str) -> None:
    """Print ``message`` as one error line (newlines folded, markup characters literal)."""
    err_console.print(
        f"[red]error:[/red] {_line(message)}", markup=True, highlight=False, soft_wrap=True
    )


def fail(message: str, code: int = 1) -> typer.Exit:
    """Print ``message`` as one error line and return the exit to raise."""
    error(message)
    return typer.Exit(code)


def warn(message: str) -> None:
    """Print ``message`` as one warning line (newlines folded, markup characters literal)."""
    err_console.print(
        f"[yellow]warning:[/yellow] {_line(message)}", markup=True, highlight=False, soft_wrap=True
    )


def note(message: str) -> None:
    """Print ``message`` as one note line (newlines folded, markup characters literal)."""
    err_console.print(
        f"[cyan]note:[/cyan] {_line(message)}", markup=True, highlight=False, soft_wrap=True
    )


@contextmanager
def one_line_errors() -> Iterator[None]:
    """Turn a :class:`LogscanError` into one printed line and exit code 1 (2 for a
    :class:`ConfigError`: a usage or configuration error, as typer's own usage errors).

    A :class:`ConfigDeprecationWarning` (a config key that moved) is printed as one
    warning line, the other warnings as Python shows them.
    """
    shown = warnings.showwarning

    def show(message: Any, category: type[Warning], *args: Any, **kwargs: Any) -> None:
        if issubclass(category, ConfigDeprecationWarning):
            warn(str(message))
        else:
            shown(message, category, *args, **kwargs)

    warnings.showwarning = show
    try:
        yield
    except ConfigError as err:
        raise fail(str(err), code=2) from None
    except LogscanError as err:
        raise fail(str(err)) from None
    finally:
        warnings.showwarning = shown


def run_or_exit(fn: Callable[[], T]) -> T:
    with one_line_errors():
        return fn()


def is_tty() -> bool:
    return sys.stderr.isatty()
