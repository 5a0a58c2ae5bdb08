"""The Jinja2 environment of every HTML logscan writes (report pages, evaluation).

Templates are package data under ``logscan/outputs/templates/``. Every template
is autoescaped (``autoescape=True``, whatever its file name), so a field added
to a template is text unless it passes through :func:`trusted`, the one filter
that lets markup through. Undefined names raise instead of rendering empty
(``StrictUndefined``): a typo in a template is an error, not a blank cell.
"""

from __future__ import annotations

import base64
import hashlib
import json
import math
from datetime import datetime, timezone
from functools import lru_cache
from typing import TYPE_CHECKING, Any
from urllib.parse import quote

from markupsafe import Markup, escape

if TYPE_CHECKING:  # Jinja is imported to render, not to key a page (a rescan that keeps them)
    from jinja2 import BytecodeCache, Environment

TEMPLATES = "outputs/templates"


def trusted(fragment: Any) -> Markup:
    """Mark HTML that logscan itself built (escaping what it interpolated) as markup.

    The only raw-HTML door of the templates; its uses are listed in
    ``TRUSTED_USES`` and a test fails on any other.
    """
    return Markup("" if fragment is None else str(fragment))


def wbr(text: Any) -> Markup:
    """Escaped text that may wrap after each ``/`` (paths and topics keep tables narrow)."""
    return Markup(str(escape("" if text is None else str(text))).replace("/", "/<wbr>"))


def url(path: Any) -> str:
    """A relative path percent-encoded for ``href``/``src`` (autoescape then quotes it)."""
    return quote("" if path is None else str(path), safe="/.-_~#")


def num(value: Any, fmt: str = ".2f") -> str:
    """A number in ``fmt``, or ``–`` where it is missing or not a number."""
    try:
        f = float(value)
    except (TypeError, ValueError):
        return "–"
    return "–" if math.isnan(f) else format(f, fmt)


def ratio(value: Any) -> str:
    """A score/threshold ratio: two decimals, or three significant digits when huge."""
    text = num(value)
    return num(value, ".3g") if text != "–" and abs(float(value)) >= 1000 else text


def iso(t_ns: Any) -> str:
    """Integer nanoseconds as an ISO-8601 UTC time with milliseconds."""
    t = int(t_ns)
    s = datetime.fromtimestamp(t // 1_000_000_000, tz=timezone.utc).strftime("%Y-%m-%dT%H:%M:%S")
    return f"{s}.{(t % 1_000_000_000) // 1_000_000:03d}Z"


def plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def jsontext(value: Any) -> str:
    """Compact JSON text of a value (for ``data-`` attributes and deep meta values)."""
    return json.dumps(value, default=str, ensure_ascii=False, separators=(",", ":"))


def sha256_source(text: str) -> str:
    """A CSP hash source (``sha256-…``) of an inline asset."""
    return "sha256-" + base64.b64encode(hashlib.sha256(text.encode("utf-8")).digest()).decode()


FILTERS = {
    "iso": iso,
    "jsontext": jsontext,
    "num": num,
    "plural": plural,
    "ratio": ratio,
    "trusted": trusted,
    "url": url,
    "wbr": wbr,
}

#: ``(template, expression)`` of every ``| trusted`` in the templates (checked by a test).
TRUSTED_USES = frozenset(
    {
        ("base.html.j2", "css"),
        ("index.html.j2", "s.html"),
        ("log.html.j2", "tl.svg"),
    }
)


def _bytecode_cache() -> BytecodeCache | None:
    """Compiled templates under ``~/.cache/logscan/jinja`` (Jinja checks each against its
    source), so a process that renders one page does not compile the templates first;
    ``None`` (compile in memory) where that folder cannot be made."""
    import os
    from pathlib import Path

    from jinja2 import FileSystemBytecodeCache

    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    folder = Path(base) / "logscan" / "jinja"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return FileSystemBytecodeCache(str(folder))


@lru_cache(maxsize=1)
def environment() -> Environment:
    """The shared environment (templates are compiled once per process, or read compiled)."""
    from jinja2 import Environment, PackageLoader, StrictUndefined

    env = Environment(
        loader=PackageLoader("logscan", TEMPLATES),
        bytecode_cache=_bytecode_cache(),
        autoescape=True,
        undefined=StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )
    env.filters.update(FILTERS)
    return env


def render(name: str, **context: Any) -> str:
    """Render template ``name`` with ``context``."""
    return environment().get_template(name).render(**context)


@lru_cache(maxsize=1)
def templates_digest() -> str:
    """A digest of every template and asset: part of the key of a page rendered from them."""
    from importlib import resources

    h = hashlib.sha256()
    root = resources.files("logscan") / TEMPLATES
    for entry in sorted(root.iterdir(), key=lambda e: e.name):
        if entry.is_file():
            h.update(entry.name.encode() + b"\0" + entry.read_bytes() + b"\0")
    return h.hexdigest()


@lru_cache(maxsize=8)
def asset(name: str) -> str:
    """The text of a static asset shipped beside the templates (stylesheet, script)."""
    from importlib import resources

    return (resources.files("logscan") / TEMPLATES / name).read_text("utf-8")


__all__ = [
    "FILTERS",
    "TRUSTED_USES",
    "asset",
    "environment",
    "iso",
    "jsontext",
    "num",
    "plural",
    "ratio",
    "render",
    "sha256_source",
    "templates_digest",
    "trusted",
    "url",
    "wbr",
]
