"""Outputs of a scan: results tables, rerun recordings, thumbnails, the HTML report, exports, sinks.

Importing this package is light: the names below are loaded on first use
(``RecordingWriter`` pulls in the rerun SDK, the thumbnails OpenCV).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from logscan._lazy import lazy_getattr

if TYPE_CHECKING:
    from logscan.outputs.export import export_tables
    from logscan.outputs.html import log_page_relpath, write_report
    from logscan.outputs.rerun import RecordingWriter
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

_LAZY = {
    "OutputSink": "logscan.outputs.sinks",
    "RecordingSink": "logscan.outputs.sinks",
    "RecordingWriter": "logscan.outputs.rerun",
    "ReportSink": "logscan.outputs.sinks",
    "TablesSink": "logscan.outputs.sinks",
    "ThumbnailSink": "logscan.outputs.sinks",
    "detector_names": "logscan.outputs.tables",
    "export_tables": "logscan.outputs.export",
    "intervals_frame": "logscan.outputs.tables",
    "intervals_from_frame": "logscan.outputs.tables",
    "log_page_relpath": "logscan.outputs.html",
    "read_parquet": "logscan.outputs.tables",
    "results_frame": "logscan.outputs.tables",
    "results_from_frame": "logscan.outputs.tables",
    "write_parquet": "logscan.outputs.tables",
    "write_report": "logscan.outputs.html",
    "write_thumbnail": "logscan.outputs.thumbs",
}


__getattr__ = lazy_getattr(__name__, globals(), _LAZY)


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
