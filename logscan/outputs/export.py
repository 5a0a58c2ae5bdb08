"""``logscan export RUN --format csv|json|parquet``: the run's tables in other formats.

CSV keeps nested values as the JSON strings of the parquet tables; JSON
decodes them into nested arrays/objects (one JSON array of records per table)
so that a reader needs no second parse.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

import pandas as pd

from logscan._io import atomic_path, atomic_write_text
from logscan.errors import OutputError
from logscan.outputs.interval_records import is_na
from logscan.outputs.tables import JSON_COLUMNS, read_parquet, write_parquet

TABLES = ("results", "intervals")
FORMATS = ("csv", "json", "parquet")


def _plain(value: Any, column: str) -> Any:
    if is_na(value):
        return None
    if column in JSON_COLUMNS and isinstance(value, str):
        return json.loads(value)
    if hasattr(value, "item"):  # numpy scalars
        return value.item()
    return value


def _records(df: pd.DataFrame) -> list[dict[str, Any]]:
    cols = list(df.columns)
    return [
        {c: _plain(v, c) for c, v in zip(cols, row, strict=True)}
        for row in df.itertuples(index=False, name=None)
    ]


def export_tables(
    run_dir: Path, fmt: Literal["csv", "json", "parquet"], out: Path | None = None
) -> list[Path]:
    """Write ``results.<fmt>`` and ``intervals.<fmt>`` of ``run_dir`` into ``out`` (default: ``run_dir``)."""
    if fmt not in FORMATS:
        raise OutputError(f"export format {fmt!r} is not one of {', '.join(FORMATS)}")
    run_dir = Path(run_dir)
    out = run_dir if out is None else Path(out)
    written: list[Path] = []
    for name in TABLES:
        src = run_dir / f"{name}.parquet"
        if not src.is_file():
            raise OutputError(f"{str(src)!r}: no such table; is {str(run_dir)!r} a logscan run?")
        dst = out / f"{name}.{fmt}"
        if fmt == "parquet" and dst.resolve() == src.resolve():
            written.append(dst)
            continue
        df = read_parquet(src)
        try:
            if fmt == "parquet":
                write_parquet(df, dst)
            elif fmt == "csv":
                with atomic_path(dst) as tmp:
                    df.to_csv(tmp, index=False)
            else:
                atomic_write_text(dst, json.dumps(_records(df), ensure_ascii=False, indent=1))
        except (OSError, ValueError, TypeError) as err:
            raise OutputError(f"{str(dst)!r}: cannot export {name} as {fmt}: {err}") from err
        written.append(dst)
    return written


__all__ = ["FORMATS", "TABLES", "export_tables"]
