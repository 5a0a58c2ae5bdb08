"""logscan.logs: find robot logs, read them, and sample their cameras at a fixed rate.

Formats: MCAP of any profile, ROS 1 ``.bag``, ROS 2 bag folders and bare ``.db3``.
See docs/architecture.md (``logs/``) for the contract other stages rely on.
"""

from __future__ import annotations

from logscan.logs.base import LogReader, RawMessage, topic_role
from logscan.logs.clip import write_clip
from logscan.logs.discover import find_logs, open_log
from logscan.logs.formats import FORMATS
from logscan.logs.images import DecodedImage, decode_image
from logscan.logs.sampling import SampleStats, sample_frames, select_sample_indices

__all__ = [
    "FORMATS",
    "DecodedImage",
    "LogReader",
    "RawMessage",
    "SampleStats",
    "decode_image",
    "find_logs",
    "open_log",
    "sample_frames",
    "select_sample_indices",
    "topic_role",
    "write_clip",
]
