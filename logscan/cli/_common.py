"""Helpers shared by the command modules: one-line errors and consoles."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

import typer
from rich.console import Console

from logscan.errors import LogscanError

T = TypeVar("T")

console = Console()
err_console = Console(stderr=True)


def fail(message: str, code: int = 1) -> typer.Exit:
    """Print ``message`` as one error line and return the exit to raise."""
    err_console.print(f"[red]error:[/red] {message}", markup=True, highlight=False, soft_wrap=True)
    return typer.Exit(code)


def warn(message: str) -> None:
    err_console.print(
        f"[yellow]warning:[/yellow] {message}", markup=True, highlight=False, soft_wrap=True
    )


@contextmanager
def one_line_errors() -> Iterator[None]:
    """Turn a :class:`LogscanError` into one printed line and exit code 1."""
    try:
        yield
    except LogscanError as err:
        raise fail(str(err)) from None


def run_or_exit(fn: Callable[[], T]) -> T:
    with one_line_errors():
        return fn()


def is_tty() -> bool:
    return sys.stderr.isatty()
