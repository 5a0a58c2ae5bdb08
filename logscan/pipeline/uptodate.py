"""A rescan of an unchanged tree keeps the run's tables and report as they are.

When a scan reuses every log from its part (none scanned, none removed, none
failed) and the run's inputs -- the settings key, each log's part digest, the
run's metadata without what says how this scan ran (its time, its work counters:
:func:`~logscan.outputs.page_keys.steady_meta`), the review verdicts, and the code
and templates that render the report -- equal those the run directory's outputs
were last written from, the scan writes only ``run.json`` (this scan's time and
summary) and the index page's time stamp. No table is read or joined and no page
is rendered (neither pandas nor numpy is imported): the rescan costs the logs'
fingerprints and the parts' checks. ``run.json["incremental"]["outputs_kept"]`` says
whether a scan took this path, and ``logscan scan`` says so in one note.

The key, with the size and mtime of every table and page it vouches for, is
committed to ``parts/run-key`` after a scan's outputs are written, and removed
before any output is rewritten: an interrupted write never leaves a key behind, and
a file rewritten by anyone else since (a table edited by hand) no longer matches.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from logscan._io import atomic_write_text
from logscan.pipeline.incremental import PARTS_DIR

KEY_FILE = "run-key"
#: The run's tables (``run.json`` is written by every scan; ``report_pages`` name the report's).
TABLES = ("results.parquet", "intervals.parquet")


def run_key(
    run_dir: Path, settings: str, parts: Sequence[tuple[str, str]], meta: Mapping[str, Any]
) -> str:
    """The digest of every input of the run's tables and report (see the module doc)."""
    from logscan.outputs.page_keys import code_digest, steady_meta
    from logscan.review import REVIEWS_FILE

    reviews = Path(run_dir) / REVIEWS_FILE
    try:
        verdicts: str | None = hashlib.sha256(reviews.read_bytes()).hexdigest()
    except FileNotFoundError:
        verdicts = None
    doc = [settings, [list(p) for p in parts], steady_meta(meta), verdicts, code_digest()]
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def _key_path(run_dir: Path) -> Path:
    return Path(run_dir) / PARTS_DIR / KEY_FILE


def _stats(run_dir: Path, files: Sequence[str]) -> dict[str, list[int]] | None:
    """Size and mtime of each output (``None`` where one is missing): a file rewritten by
    anyone since the key was committed no longer matches."""
    out = {}
    for rel in files:
        try:
            st = (Path(run_dir) / rel).stat()
        except OSError:
            return None
        out[rel] = [st.st_size, st.st_mtime_ns]
    return out


def is_current(run_dir: Path, key: str, pages: Sequence[str]) -> bool:
    """Whether the run's tables and report ``pages`` are, untouched, those written from ``key``."""
    try:
        doc = json.loads(_key_path(run_dir).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    files = [*TABLES, *pages]
    return (
        isinstance(doc, dict)
        and doc.get("key") == key
        and doc.get("files") == _stats(run_dir, files)
    )


def invalidate(run_dir: Path) -> None:
    """Before outputs are rewritten: no key vouches for them until :func:`commit`."""
    _key_path(run_dir).unlink(missing_ok=True)


def commit(run_dir: Path, key: str, pages: Sequence[str]) -> None:
    """The tables and ``pages`` are written from ``key``: a rescan with its inputs keeps them."""
    stats = _stats(run_dir, [*TABLES, *pages])
    if stats is None:  # an output is missing: nothing to vouch for
        invalidate(run_dir)
        return
    path = _key_path(run_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps({"key": key, "files": stats}, indent=1))


def restamp(run_dir: Path, key: str, pages: Sequence[str], meta: Mapping[str, Any]) -> None:
    """Keep the outputs: write ``run.json`` (this scan's time and summary) and the index's time."""
    from logscan.outputs.page_keys import stamp_created
    from logscan.outputs.sinks import write_run_json

    run_dir = Path(run_dir)
    write_run_json(run_dir, meta)
    if "index.html" in pages:
        index = run_dir / "index.html"
        text = index.read_text(encoding="utf-8")
        atomic_write_text(index, stamp_created(text, str(meta.get("created") or "")))
    commit(run_dir, key, pages)


__all__ = ["KEY_FILE", "TABLES", "commit", "invalidate", "is_current", "restamp", "run_key"]
