"""Event clips: for every flagged interval, an MCAP of all the source log's topics."""

from __future__ import annotations

import re
from pathlib import Path

from logscan.errors import ConfigError, LogscanError
from logscan.outputs._names import slug
from logscan.pipeline.run import Run

_UNITS = {
    "ns": 1,
    "us": 1_000,
    "ms": 1_000_000,
    "s": 1_000_000_000,
    "m": 60_000_000_000,
    "min": 60_000_000_000,
}


def parse_duration(text: str) -> int:
    """``10s``, ``500ms``, ``1.5m``, or a bare number of seconds -> nanoseconds."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*(ns|us|ms|s|min|m)?\s*", text)
    if not m:
        raise ConfigError(f"invalid duration {text!r} (use e.g. 10s, 500ms, 2m)")
    return int(float(m.group(1)) * _UNITS[m.group(2) or "s"])


def export_clips(run_dir: Path, *, pad_ns: int, out: Path | None = None) -> list[Path]:
    """Write ``clips/<log>_interval<N>.mcap`` for every interval of the run."""
    from logscan.logs import write_clip

    run = Run.load(run_dir)
    root = Path(run.meta["root"])
    dest = out or run_dir / "clips"
    written: list[Path] = []
    for row in run.intervals.itertuples(index=False):
        src = root / str(row.log) if root.is_dir() else root
        if not src.exists():
            raise LogscanError(f"{str(src)!r}: source log of interval {row.id} is gone")
        path = dest / f"{slug(str(row.log))}_interval{int(row.id)}.mcap"
        write_clip(src, path, max(0, int(row.start_ns) - pad_ns), int(row.end_ns) + pad_ns)
        written.append(path)
    return written


__all__ = ["export_clips", "parse_duration"]
