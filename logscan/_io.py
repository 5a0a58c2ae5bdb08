"""Atomic file writes: a reader sees the old file or the new one, never half of one."""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from logscan.errors import OutputError

#: Characters of the target's name kept in the temporary file's name (255 is the usual limit).
_TMP_NAME = 64


@contextmanager
def atomic_path(path: Path | str) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it over ``path`` on success.

    On an exception the temporary file is removed and ``path`` is untouched. A path
    that cannot exist (NUL byte, a name too long) or a folder that cannot be made is
    an :class:`OutputError` naming the path, before anything is written.
    """
    target = Path(path)
    if "\x00" in str(target):
        raise OutputError(f"{str(target)!r}: path contains a NUL byte")
    if any(len(os.fsencode(part)) > 255 for part in target.parts):
        raise OutputError(f"{str(target)[:200]!r}...: a path component is over 255 bytes")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(
            prefix=f".{target.name[:_TMP_NAME]}.", suffix=".tmp", dir=target.parent
        )
    except (OSError, ValueError) as err:
        cause = getattr(err, "strerror", None) or err
        raise OutputError(f"{str(target)!r}: cannot write here: {cause}") from err
    os.close(fd)
    tmp_path = Path(tmp)
    # mkstemp creates 0600; give the file the mode a plain open() would (0666 & ~umask),
    # so reports stay readable by a web server running as another user.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def atomic_write_bytes(path: Path | str, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: Path | str, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def sha256_file(path: Path | str) -> str:
    """The sha256 of a file's bytes (hex), read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


__all__ = ["atomic_path", "atomic_write_bytes", "atomic_write_text", "sha256_file"]
