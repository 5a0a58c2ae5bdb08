"""How a scan ends each log: scanned, skipped for a stated reason, or failed.

A skipped log is not a failure: it holds nothing to scan (an empty log, no camera topic,
no camera the scan selected), which fleets' folders are full of (lidar-only logs,
diagnostics bags). :func:`skip_of` says why a log without a camera to scan is skipped;
:func:`not_scanned` lists every log that was not scanned for ``run.json`` and the report.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from logscan.pipeline.records import LogOutcome, LogSkipped
from logscan.records import LogInfo, TopicInfo


def _topic_list(topics: Sequence[TopicInfo], limit: int = 4) -> str:
    """``/imu (sensor_msgs/msg/Imu), /tf (...) and 3 more``: what a skipped log holds."""
    names = [f"{t.name} ({t.msgtype})" for t in topics[:limit]]
    more = len(topics) - limit
    return ", ".join(names) + (f" and {more} more" if more > 0 else "")


def skip_of(info: LogInfo, wanted: Sequence[str] = ()) -> LogSkipped:
    """Why a log with no camera to scan is skipped: empty, no camera topic, or none selected."""
    if not info.topics or not any(t.count for t in info.topics):
        return LogSkipped("empty log", "empty log: no messages")
    cams = info.topics_with_role("camera")
    if cams:
        return LogSkipped(
            "no selected camera",
            f"no selected camera: scan.cameras = {list(wanted)!r}, the log's cameras are "
            + ", ".join(t.name for t in cams),
        )
    n = len(info.topics)
    return LogSkipped(
        "no camera topic",
        f"no camera topic: {n} topic{'s' if n != 1 else ''}, {_topic_list(info.topics)}",
    )


def not_scanned(outcomes: Sequence[LogOutcome], paths: Mapping[str, Path]) -> list[dict[str, Any]]:
    """``run.json["not_scanned"]``: every log that was not scanned, failed ones first, each with
    its path, state (``failed`` / ``skipped``), reason group and one-line reason."""
    rows = []
    for o in outcomes:
        if o.state == "scanned":
            continue
        path = paths.get(o.name)
        rows.append(
            {
                "log": o.name,
                "path": str(path) if path is not None else o.name,
                "state": o.state,
                "group": "failed" if o.state == "failed" else str(o.skip_kind),
                "reason": str(o.error if o.state == "failed" else o.skip_reason),
            }
        )
    rows.sort(key=lambda r: (r["state"] != "failed", r["group"], r["log"]))
    return rows


__all__ = ["not_scanned", "skip_of"]
