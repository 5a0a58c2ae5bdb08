"""Find logs under a directory and open any of them with the right reader.

``FORMATS`` (:mod:`logscan.logs.formats`) is the reader registry: ``"dir"`` for
ROS 2 bag folders, otherwise keyed by file suffix. Tests and plugins may swap entries.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from logscan.errors import LogReadError
from logscan.logs.formats import BAG_DIR, FORMATS, format_key
from logscan.logs.split import split_parts

if TYPE_CHECKING:
    from logscan.logs.base import LogReader


def open_bag_dir(path: Path) -> LogReader:
    """The reader for a ROS 2 bag folder, chosen by its storage.

    MCAP storage goes to logscan's own MCAP reader (:class:`McapBag`); sqlite3 and
    compressed bags to rosbags. A folder of split files without a usable
    ``metadata.yaml`` is read as one bag (with a warning).
    """
    from logscan.logs.bag_mcap import McapBag, read_metadata
    from logscan.logs.bag_reader import RosbagLog

    if (path / "metadata.yaml").is_file():
        try:
            meta = read_metadata(path)
        except LogReadError:
            parts = split_parts(path) or sorted(path.glob("*.mcap"))
            if parts and all(p.suffix == ".mcap" for p in parts):
                return McapBag(path, parts)
            raise
        if meta.storage == "mcap" and not meta.compression_mode:
            return McapBag(path)
        return RosbagLog(path)
    parts = split_parts(path)
    if parts and parts[0].suffix == ".mcap":
        return McapBag(path, parts)
    if parts:
        return RosbagLog(path, parts)
    raise LogReadError(f"{str(path)!r}: folder without metadata.yaml is not a ROS 2 bag")


def is_bag_dir(path: Path) -> bool:
    """A ROS 2 bag folder: a directory with a ``metadata.yaml``, or split files without one."""
    return path.is_dir() and ((path / "metadata.yaml").is_file() or bool(split_parts(path)))


def find_logs(root: Path | str) -> list[Path]:
    """Every log under ``root`` (files and ROS 2 bag folders), sorted.

    Files inside a bag folder belong to that bag and are not listed apart;
    hidden files (such as logscan's own temporary files) are skipped.
    """
    root = Path(root)
    if not root.exists():
        raise LogReadError(f"{str(root)!r}: no such file or directory")
    if root.is_file() or is_bag_dir(root):
        return [root]
    found: list[Path] = []
    for dirpath, dirnames, filenames in os.walk(root):
        here = Path(dirpath)
        keep = []
        for d in sorted(dirnames):
            if d.startswith("."):
                continue
            if is_bag_dir(here / d):
                found.append(here / d)
            else:
                keep.append(d)
        dirnames[:] = keep
        found.extend(
            here / f
            for f in filenames
            if not f.startswith(".")
            and Path(f).suffix.lower() in FORMATS
            and Path(f).suffix != BAG_DIR
        )
    return sorted(found)


def open_log(path: Path | str) -> LogReader:
    """A lazy reader for ``path``; use it as a context manager (``with open_log(p) as log``)."""
    p = Path(path)
    if not p.exists():
        raise LogReadError(f"{str(p)!r}: no such file or directory")
    key = format_key(p)
    if key not in FORMATS:
        known = ", ".join(k for k in FORMATS.names() if k != BAG_DIR)
        raise LogReadError(
            f"{str(p)!r}: unknown log format (suffix {p.suffix!r}; logscan reads {known} "
            "and ROS 2 bag folders)"
        )
    return FORMATS[key](p)


__all__ = ["FORMATS", "find_logs", "is_bag_dir", "open_bag_dir", "open_log"]
