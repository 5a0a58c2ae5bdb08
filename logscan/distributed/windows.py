"""Long logs split into time-window Ray tasks (``RayOptions.window_s``).

A log longer than two windows gets one *window task* per ``window_s`` of log time before
its ordinary per-log task. Each window task runs the ordinary per-log scan on the frames
of its window only (``sample_frames(window=...)``: the grid of the whole topic, each
window keeping its slice, so the windows together hold exactly the one pass's frames)
and returns its cache shard: descriptions, detector scores and LLM answers of those
frames. The driver merges the shards; the log's own task then finds them in the run's
cache and computes only what the windows could not know (a relation that needs the frame
before a window's first one), and writes the log's intervals, thumbnails and recording
from the whole log. So the results equal a local scan's frame for frame, and the driver
still reads no frame.

Only logs with an index (MCAP with a summary, ROS 1 bags with an index, ROS 2 bags) on
log time are split: a window must find its frames without reading the others.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from logscan.errors import LogscanError
from logscan.pipeline.records import LogStats

#: The shortest window (1 s): shorter ones would be mostly task overhead.
MIN_WINDOW_NS = 1_000_000_000
#: The counters a window task's work is reported by (run.json ``executor.windows``).
WORK_COUNTERS = ("describe_computations", "detector_computations", "llm_requests")


def log_windows(path: Path, window_s: float, time_source: str) -> list[tuple[int, int]]:
    """The ``[lo, hi)`` log-time windows of ``path`` (none where it is not split: shorter
    than two windows, not indexed, header-time sampling, or unreadable, which its own
    task then reports)."""
    if window_s <= 0 or time_source != "log":
        return []
    from logscan.logs import open_log

    try:
        with open_log(path) as lg:
            info = lg.info
            if not lg.indexed:
                return []
    except LogscanError:
        return []
    spans = [
        (int(t.start_ns), int(t.end_ns))
        for t in info.topics_with_role("camera")
        if t.start_ns is not None and t.end_ns is not None
    ]
    if not spans:
        return []
    start, end = min(a for a, _ in spans), max(b for _, b in spans) + 1
    step = max(round(window_s * 1e9), MIN_WINDOW_NS)
    if end - start <= 2 * step:
        return []
    edges = list(range(start, end, step))[1:]
    return list(zip([start, *edges], [*edges, end], strict=True))


def plan(
    paths: Sequence[Path], names: Sequence[str], window_s: float, time_source: str
) -> list[tuple[Path, str, tuple[int, int]]]:
    """Every window task of the scan: (log, name, window), logs in order."""
    out: list[tuple[Path, str, tuple[int, int]]] = []
    for path, name in zip(paths, names, strict=True):
        out.extend((path, name, w) for w in log_windows(path, window_s, time_source))
    return out


def work_summary(
    planned: Sequence[Any], stats: Iterable[LogStats], failed: Mapping[str, str]
) -> dict:
    """``run.json["executor"]["windows"]``: tasks, logs split, the work they did, failures."""
    total = sum(stats, LogStats())
    return {
        "tasks": len(planned),
        "logs_split": len({name for _, name, _ in planned}),
        **{c: getattr(total, c) for c in WORK_COUNTERS},
        "failed_tasks": dict(failed),
    }


__all__ = ["MIN_WINDOW_NS", "WORK_COUNTERS", "log_windows", "plan", "work_summary"]
