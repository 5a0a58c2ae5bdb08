"""logscan.logs: find robot logs, read them, and sample their cameras at a fixed rate.

Formats: MCAP of any profile, ROS 1 ``.bag``, ROS 2 bag folders and bare ``.db3``.
See docs/architecture.md (``logs/``) for the contract other stages rely on.
Importing this package is light: the names below are loaded on first use (a
rescan that reuses every log never imports the image decoder or the writers).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from logscan._lazy import lazy_getattr

if TYPE_CHECKING:
    from logscan.logs.base import LogReader, RawMessage, topic_role
    from logscan.logs.clip import write_clip
    from logscan.logs.discover import find_logs, open_log
    from logscan.logs.formats import FORMATS
    from logscan.logs.grid import select_sample_indices
    from logscan.logs.images import DecodedImage, decode_image
    from logscan.logs.policy import SamplingPolicy
    from logscan.logs.sampling import SampleStats, sample_encoded, sample_frames

_LAZY = {
    "FORMATS": "logscan.logs.formats",
    "DecodedImage": "logscan.logs.images",
    "LogReader": "logscan.logs.base",
    "RawMessage": "logscan.logs.base",
    "SampleStats": "logscan.logs.sampling",
    "SamplingPolicy": "logscan.logs.policy",
    "decode_image": "logscan.logs.images",
    "find_logs": "logscan.logs.discover",
    "open_log": "logscan.logs.discover",
    "sample_encoded": "logscan.logs.sampling",
    "sample_frames": "logscan.logs.sampling",
    "select_sample_indices": "logscan.logs.grid",
    "topic_role": "logscan.logs.base",
    "write_clip": "logscan.logs.clip",
}


__getattr__ = lazy_getattr(__name__, globals(), _LAZY)


__all__ = [
    "FORMATS",
    "DecodedImage",
    "LogReader",
    "RawMessage",
    "SampleStats",
    "SamplingPolicy",
    "decode_image",
    "find_logs",
    "open_log",
    "sample_encoded",
    "sample_frames",
    "select_sample_indices",
    "topic_role",
    "write_clip",
]
