"""The frame index's layout: where it lives in a run, its columns, and its manifest.

A run's index is a LanceDB database in ``RUN/index/`` holding one table, ``frames``: a
row per sampled frame with its description embedding (MiniLM, 384-d) and its image
features (the backbone's pooled 1280-d vector), both unit length, as float32,
beside the frame's log, camera, time, description, flags and interval. ``manifest.json``
beside it names the models the vectors come from and, per log, the digest of the
stored part its rows were written from (what a rescan compares: :func:`indexed_logs`,
which reads JSON only, no LanceDB).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from logscan._io import atomic_write_text
from logscan.errors import LogscanError

#: The index's folder inside a run directory, and its table.
INDEX_DIR = "index"
TABLE = "frames"
MANIFEST = "manifest.json"
#: What marks a ``logscan find`` result folder (its query and hits).
FIND_FILE = "find.json"
#: Bumped when the columns change (an index of another format is rebuilt by a rescan).
INDEX_FORMAT = 1

TEXT_DIM = 384
IMAGE_DIM = 1280
TEXT_COLUMN = "text_vec"
IMAGE_COLUMN = "image_vec"

#: Scalar columns, in the table's order (the two vector columns follow).
COLUMNS: tuple[tuple[str, str], ...] = (
    ("log", "string"),
    ("topic", "string"),
    ("t_ns", "int64"),
    ("t_s", "float64"),  # seconds from the log's first sampled frame
    ("digest", "string"),
    ("profile", "string"),
    ("description", "string"),
    ("observed", "bool"),  # its description was observed (a text vector exists)
    ("flagged", "bool"),  # fused flag True
    ("judged", "bool"),  # some fused detector observed it (fused flag not null)
    ("detectors", "string"),  # the detectors that flagged it, comma-separated
    ("interval", "int64"),  # the run's interval id, -1 outside every interval
    ("interval_key", "string"),  # its stable key, "" outside
    ("thumb", "string"),  # thumbnail, relative to the run directory
    ("has_image", "bool"),
)


class SearchError(LogscanError):
    """A frame index that is missing, unreadable, or cannot answer a query."""


def index_dir(run_dir: Path | str) -> Path:
    return Path(run_dir) / INDEX_DIR


def schema() -> Any:
    """The ``frames`` table's Arrow schema."""
    import pyarrow as pa

    types = {
        "string": pa.string(),
        "int64": pa.int64(),
        "float64": pa.float64(),
        "bool": pa.bool_(),
    }
    fields = [pa.field(n, types[t]) for n, t in COLUMNS]
    fields.append(pa.field(TEXT_COLUMN, pa.list_(pa.float32(), TEXT_DIM)))
    fields.append(pa.field(IMAGE_COLUMN, pa.list_(pa.float32(), IMAGE_DIM)))
    return pa.schema(fields)


def read_manifest(run_dir: Path | str) -> dict[str, Any] | None:
    """The index's manifest, or ``None`` where the run has no (readable) index."""
    path = index_dir(run_dir) / MANIFEST
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != INDEX_FORMAT:
        return None
    return doc


def write_manifest(run_dir: Path | str, doc: Mapping[str, Any]) -> None:
    atomic_write_text(
        index_dir(run_dir) / MANIFEST, json.dumps(dict(doc), indent=1, sort_keys=True)
    )


def indexed_logs(run_dir: Path | str) -> dict[str, str]:
    """Log -> the digest of the stored part its rows were written from (``{}``: no index)."""
    doc = read_manifest(run_dir)
    logs = doc.get("logs") if doc else None
    return {str(k): str(v) for k, v in logs.items()} if isinstance(logs, dict) else {}


__all__ = [
    "COLUMNS",
    "FIND_FILE",
    "IMAGE_COLUMN",
    "IMAGE_DIM",
    "INDEX_DIR",
    "INDEX_FORMAT",
    "MANIFEST",
    "TABLE",
    "TEXT_COLUMN",
    "TEXT_DIM",
    "SearchError",
    "index_dir",
    "indexed_logs",
    "read_manifest",
    "schema",
    "write_manifest",
]
