"""``FORMATS``: the log reader registry (rosbags-style).

Keyed by file suffix (``".mcap"``, ``".bag"``, ``".db3"``), plus ``"dir"`` for
ROS 2 bag folders. An entry is a callable ``(Path) -> LogReader`` (a reader
class, or a dispatcher such as the bag-folder one), loaded on first use; a
plugin adds a format with one line::

    FORMATS.register(".foo", "mypkg.foo:FooLog")

Every entry keeps the reader contract of :class:`~logscan.logs.base.LogReader`
(``tests/logs/test_formats_registry.py`` runs it over every entry).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from logscan.registry import Registry

if TYPE_CHECKING:
    from logscan.logs.base import LogReader

#: The key of ROS 2 bag folders (``metadata.yaml`` or split files) in :data:`FORMATS`.
BAG_DIR = "dir"

FORMATS: Registry[Callable[[Path], LogReader]] = Registry(
    "log format",
    {
        ".mcap": "logscan.logs.mcap_reader:McapLog",
        ".bag": "logscan.logs.bag_reader:RosbagLog",
        ".db3": "logscan.logs.bag_reader:RosbagLog",
        BAG_DIR: "logscan.logs.discover:open_bag_dir",
    },
)


def format_key(path: Path) -> str:
    """The :data:`FORMATS` key of ``path``: ``"dir"`` for a folder, else its lower-case suffix."""
    return BAG_DIR if path.is_dir() else path.suffix.lower()


__all__ = ["BAG_DIR", "FORMATS", "format_key"]
