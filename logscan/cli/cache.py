"""``logscan cache stats|clear``: inspect or empty the content-addressed result cache."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from logscan.cache import Cache
from logscan.cli._common import console, literal, one_line_errors, say

DEFAULT_CACHE = Path(".logscan-cache") / "cache.sqlite"

cache_app = typer.Typer(
    help="Inspect or clear the result cache (LLM answers, descriptions, features).",
    no_args_is_help=True,
)

CacheOption = Annotated[
    Path,
    typer.Option("--cache", help="The cache file (default: .logscan-cache/cache.sqlite here)."),
]


def _disk_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in (path, Path(f"{path}-wal")) if p.exists())


@cache_app.command("stats")
def stats_command(
    cache: CacheOption = DEFAULT_CACHE,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Entries and bytes per namespace."""
    rows = []
    if cache.exists():
        with one_line_errors(), Cache(cache) as store:
            rows = store.stats()
    if as_json:
        doc = {
            "path": str(cache),
            "exists": cache.exists(),
            "disk_bytes": _disk_bytes(cache),
            "namespaces": {r.namespace: {"entries": r.entries, "bytes": r.bytes} for r in rows},
            "entries": sum(r.entries for r in rows),
        }
        typer.echo(json.dumps(doc, indent=2))
        return
    if not cache.exists():
        say(f"no cache at {str(cache)!r}")
        return
    table = Table(show_edge=False, pad_edge=False, box=None)
    for col in ("namespace", "entries", "bytes"):
        table.add_column(col, justify="left" if col == "namespace" else "right")
    for r in rows:
        table.add_row(r.namespace, str(r.entries), str(r.bytes))
    table.add_row("total", str(sum(r.entries for r in rows)), str(sum(r.bytes for r in rows)))
    console.print(
        f"[bold]{literal(str(cache))}[/bold]  {_disk_bytes(cache)} bytes on disk", highlight=False
    )
    console.print(table)


@cache_app.command("clear")
def clear_command(
    cache: CacheOption = DEFAULT_CACHE,
    namespace: Annotated[
        str | None, typer.Option("--namespace", "-n", help="Clear only this namespace (e.g. llm).")
    ] = None,
) -> None:
    """Delete every entry (of one namespace with --namespace)."""
    if not cache.exists():
        say(f"no cache at {str(cache)!r}: nothing to clear")
        return
    with one_line_errors(), Cache(cache) as store:
        n = store.clear(namespace)
    what = f"namespace {namespace!r}" if namespace else "all namespaces"
    say(f"cleared {n} entries ({what}) from {str(cache)!r}")


def register(app: typer.Typer) -> None:
    """Add the ``cache`` sub-app to the main CLI."""
    app.add_typer(cache_app, name="cache")


__all__ = ["DEFAULT_CACHE", "cache_app", "register"]
