"""Rendered pages keyed by their inputs, so a rescan rewrites only the pages that changed.

A page written by :func:`write_keyed` ends with a comment holding the digest of
everything it was rendered from (:func:`page_key`): the data (tables hashed
cell by cell, with their columns and dtypes), the templates and assets, the
source of the modules that render, and logscan's version. :func:`is_current`
reads that comment back from the end of the file. The key lives in the page
itself, so a page and its key are replaced together by one atomic write: an
interrupted report never leaves a key that vouches for another page's text.
"""

from __future__ import annotations

import hashlib
import html
import json
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

from logscan import __version__
from logscan import _templates as tpl
from logscan._io import atomic_write_text

if TYPE_CHECKING:  # pandas is imported where a table is keyed, not to read a key
    import numpy as np
    import pandas as pd

_MARK = "<!-- logscan page key "
_END = " -->\n"
#: Bytes read from a page's end to find its key (the mark, 64 hex digits, the end).
_TAIL = 128

#: Modules whose code shapes a page's text (their source is part of every key).
RENDERERS = (
    "logscan.outputs.html",
    "logscan.outputs.report_data",
    "logscan.outputs.review_views",
    "logscan.outputs.timeline",
    "logscan.outputs.coverage_html",
    "logscan.outputs.page_keys",
    "logscan._templates",
)


@lru_cache(maxsize=1)
def code_digest() -> str:
    import importlib.util

    h = hashlib.sha256(__version__.encode())
    h.update(tpl.templates_digest().encode())
    for name in RENDERERS:
        spec = importlib.util.find_spec(name)
        origin = spec.origin if spec is not None else None
        h.update(name.encode() + b"\0")
        if origin:
            h.update(Path(origin).read_bytes())
    return h.hexdigest()


@dataclass(frozen=True)
class Rows:
    """Rows of a table as a key input: its columns, dtypes and per-row hashes, taken from
    :func:`row_hashes` of a larger table (hashed once for all the pages cut from it)."""

    columns: tuple[str, ...]
    dtypes: tuple[str, ...]
    hashes: np.ndarray

    @classmethod
    def of(cls, part: pd.DataFrame, hashes: pd.Series) -> Rows:
        """``part`` (rows of the table ``hashes`` was computed on) as a key input."""
        import numpy as np

        return cls(
            tuple(map(str, part.columns)),
            tuple(map(str, part.dtypes)),
            hashes.loc[part.index].to_numpy(dtype=np.uint64),
        )


def row_hashes(df: pd.DataFrame) -> pd.Series:
    """One 64-bit hash per row of ``df`` (its cells only, not its index)."""
    import numpy as np
    import pandas as pd

    if not len(df) or not len(df.columns):
        return pd.Series(np.zeros(len(df), dtype=np.uint64), index=df.index)
    return pd.util.hash_pandas_object(df, index=False)


def _feed(h: Any, value: Any) -> None:
    pd = sys.modules.get("pandas")  # not imported: no input is a table
    if pd is not None and isinstance(value, pd.DataFrame):  # a whole table: its rows, hashed here
        table = value.reset_index(drop=True)  # (positions: an index may repeat labels)
        value = Rows.of(table, row_hashes(table))
    if isinstance(value, Rows):
        h.update(b"rows\0" + json.dumps([value.columns, value.dtypes]).encode())
        h.update(value.hashes.tobytes())
        return
    h.update(json.dumps(value, sort_keys=True, default=str).encode())


def page_key(*inputs: Any) -> str:
    """The digest of a page's inputs (tables, JSON-able values) and of the code that renders it."""
    h = hashlib.sha256(code_digest().encode())
    for value in inputs:
        h.update(b"\1")
        _feed(h, value)
    return h.hexdigest()


def stored_key(path: Path) -> str | None:
    """The key a page at ``path`` was written with, or ``None`` (no page, no key, unreadable)."""
    try:
        with open(path, "rb") as fh:
            fh.seek(0, 2)
            size = fh.tell()
            fh.seek(max(0, size - _TAIL))
            tail = fh.read().decode("ascii", "replace")
    except OSError:
        return None
    at = tail.rfind(_MARK)
    if at < 0 or not tail.endswith(_END):
        return None
    key = tail[at + len(_MARK) : -len(_END)]
    return key if len(key) == 64 and all(c in "0123456789abcdef" for c in key) else None


def is_current(path: Path, key: str) -> bool:
    """Whether the page at ``path`` was rendered from inputs with digest ``key``."""
    return stored_key(path) == key


def read_keyed(path: Path, key: str) -> str | None:
    """The page at ``path`` without its key line, when it was rendered with ``key``."""
    if not is_current(path, key):
        return None
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    at = text.rfind(_MARK)
    return text[:at] if at >= 0 else None


#: ``run.json`` top-level keys about the scan's own run, not its results.
RUN_ACTIVITY = frozenset({"created", "incremental"})
#: ``run.json["summary"]`` counters of the work a scan did: a log reused from its part did
#: none of it in this scan (:func:`logscan.pipeline.incremental.reused_stats` zeroes them).
WORK_COUNTERS = (
    "describe_computations",
    "detector_computations",
    "detector_cache_hits",
    "llm_requests",
    "llm_retried",
    "llm_failed",
    "llm_cache_hits",
    "llm_prompt_tokens",
    "llm_completion_tokens",
    "llm_cached_prompt_tokens",
    "llm_request_ms",
    "llm_ttft_ms",
    "llm_server_ms",
    "llm_abandoned",
)
#: The summary's work counters, incremental counters and time: not shown in the report,
#: not part of its keys.
SUMMARY_ACTIVITY = frozenset(
    {*WORK_COUNTERS, "wall_s", "logs_reused", "logs_rescanned", "logs_removed"}
)


def steady_meta(meta: Mapping[str, Any]) -> dict[str, Any]:
    """``run.json`` without what says how the scan ran rather than what it found: the input
    of the report's keys, so that rescanning an unchanged tree keeps the report."""
    summary = {k: v for k, v in (meta.get("summary") or {}).items() if k not in SUMMARY_ACTIVITY}
    return {**{k: v for k, v in meta.items() if k not in RUN_ACTIVITY}, "summary": summary}


#: The scan's time in the index: the one part of a page its key leaves out.
_CREATED = re.compile(r'<span class="created">[^<]*</span>')


def stamp_created(text: str, created: str) -> str:
    """``text`` (an index page) with its scan time replaced by ``created``."""
    return _CREATED.sub(lambda _: f'<span class="created">{html.escape(created)}</span>', text, 1)


def write_keyed(path: Path, text: str, key: str) -> None:
    """Write a page atomically with its key at the end."""
    if not text.endswith("\n"):
        text += "\n"
    atomic_write_text(path, f"{text}{_MARK}{key}{_END}")


__all__ = [
    "RENDERERS",
    "RUN_ACTIVITY",
    "SUMMARY_ACTIVITY",
    "WORK_COUNTERS",
    "Rows",
    "code_digest",
    "is_current",
    "page_key",
    "read_keyed",
    "row_hashes",
    "stamp_created",
    "steady_meta",
    "stored_key",
    "write_keyed",
]
