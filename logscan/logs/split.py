"""Split ROS 2 bags: the files of one bag in a folder without ``metadata.yaml``.

Apart from the readers so that finding logs imports no reader.
"""

from __future__ import annotations

import re
from pathlib import Path

_PART = re.compile(r"^(?P<stem>.+)_(?P<k>\d+)\.(?P<ext>mcap|db3)$")


def split_parts(folder: Path) -> list[Path]:
    """The files of a split bag in a folder without ``metadata.yaml``, else ``[]``.

    rosbag2 names them ``<folder name>_<k>.<ext>`` with ``k`` from 0; the folder
    counts as one bag when it holds two or more such files of one kind and no
    other log files.
    """
    if not folder.is_dir():
        return []
    parts: dict[int, Path] = {}
    exts = set()
    for p in folder.iterdir():
        if p.name.startswith(".") or not p.is_file():
            continue
        m = _PART.match(p.name)
        if m is None or m["stem"] != folder.name:
            if p.suffix in (".mcap", ".db3", ".bag"):
                return []  # another log beside them: not one bag
            continue
        parts[int(m["k"])] = p
        exts.add(m["ext"])
    if len(parts) < 2 or len(exts) != 1 or sorted(parts) != list(range(len(parts))):
        return []
    return [parts[k] for k in sorted(parts)]


__all__ = ["split_parts"]
