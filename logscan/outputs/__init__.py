"""Outputs of a scan: results tables, rerun recordings, thumbnails, the HTML report, exports, sinks.

``RecordingWriter`` is imported lazily (it pulls in the rerun SDK).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from logscan.outputs.export import export_tables
from logscan.outputs.html import log_page_relpath, write_report
from logscan.outputs.sinks import (
    OutputSink,
    RecordingSink,
    ReportSink,
    TablesSink,
    ThumbnailSink,
)
from logscan.outputs.tables import (
    detector_names,
    intervals_frame,
    intervals_from_frame,
    read_parquet,
    results_frame,
    results_from_frame,
    write_parquet,
)
from logscan.outputs.thumbs import write_thumbnail

if TYPE_CHECKING:
    from logscan.outputs.rerun import RecordingWriter


def __getattr__(name: str) -> Any:
    if name == "RecordingWriter":
        from logscan.outputs.rerun import RecordingWriter

        return RecordingWriter
    raise AttributeError(f"module 'logscan.outputs' has no attribute {name!r}")


__all__ = [
    "OutputSink",
    "RecordingSink",
    "RecordingWriter",
    "ReportSink",
    "TablesSink",
    "ThumbnailSink",
    "detector_names",
    "export_tables",
    "intervals_frame",
    "intervals_from_frame",
    "log_page_relpath",
    "read_parquet",
    "results_frame",
    "results_from_frame",
    "write_parquet",
    "write_report",
    "write_thumbnail",
]
