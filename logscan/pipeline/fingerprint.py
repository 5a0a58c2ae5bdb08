"""A log's cheap content fingerprint: what decides that a log is unchanged without reading it.

Apart from the part store (:mod:`logscan.pipeline.incremental`) so that the stages key
cached descriptions by it without importing the store.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

#: Bytes hashed at each end of each file of a log.
EDGE_BYTES = 64 * 1024


def files_of(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    return sorted(p for p in path.rglob("*") if p.is_file())


def log_fingerprint(path: Path) -> str:
    """A cheap content fingerprint of a log file or ROS 2 bag folder (no full read).

    Per file: its name within the log, size, mtime in ns, and the first and last
    :data:`EDGE_BYTES` (an MCAP's footer and summary, a ROS 1 bag's header and
    index, a ROS 2 bag's ``metadata.yaml`` whole).
    """
    path = Path(path)
    h = hashlib.sha256()
    for f in files_of(path):
        st = f.stat()
        rel = f.name if f == path else f.relative_to(path).as_posix()
        h.update(f"{rel}\0{st.st_size}\0{st.st_mtime_ns}\0".encode())
        with open(f, "rb") as fh:
            h.update(fh.read(EDGE_BYTES))
            if st.st_size > EDGE_BYTES:
                fh.seek(max(EDGE_BYTES, st.st_size - EDGE_BYTES))
                h.update(fh.read(EDGE_BYTES))
    return h.hexdigest()


__all__ = ["EDGE_BYTES", "files_of", "log_fingerprint"]
