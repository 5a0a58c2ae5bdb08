"""Atomic file writes: a reader sees the old file or the new one, never half of one."""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

from logscan.errors import OutputError

#: Characters of the target's name kept in the temporary file's name (255 is the usual limit).
_TMP_NAME = 64


def _temp_beside(target: Path) -> tuple[int, Path]:
    """An open, empty temporary file in ``target``'s folder (made if missing), with the
    mode a plain ``open()`` would give it; an :class:`OutputError` for a path that cannot be."""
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
    # mkstemp creates 0600; give the file the mode a plain open() would (0666 & ~umask),
    # so reports stay readable by a web server running as another user.
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.fchmod(fd, 0o666 & ~umask)
    except OSError:
        os.close(fd)
        os.unlink(tmp)
        raise
    return fd, Path(tmp)


@contextmanager
def atomic_path(path: Path | str) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it over ``path`` on success.

    On an exception the temporary file is removed and ``path`` is untouched. A path
    that cannot exist (NUL byte, a name too long) or a folder that cannot be made is
    an :class:`OutputError` naming the path, before anything is written.
    """
    target = Path(path)
    fd, tmp_path = _temp_beside(target)
    os.close(fd)
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def atomic_write_bytes(path: Path | str, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (as :func:`atomic_path`), through one open file."""
    target = Path(path)
    fd, tmp_path = _temp_beside(target)
    try:
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


#: Writes a :func:`background_writes` writer lets wait before the caller waits for one.
_PENDING = 16


@contextmanager
def background_writes() -> Iterator[Callable[[Path | str, bytes], None]]:
    """Yield ``write(path, data)``: :func:`atomic_write_bytes` on one background thread.

    The file system's time (open, write, fsync, rename: about 1.5 ms a file on this
    machine's overlay disk) overlaps the caller's work, and files land in call order.
    At most 16 writes wait (the caller then blocks on the oldest), so memory stays
    bounded. The first write that failed is raised from a later ``write`` or on exit;
    the writes not started by then are cancelled.
    """
    pending: deque[Future[None]] = deque()
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="logscan-write") as pool:

        def write(path: Path | str, data: bytes) -> None:
            while pending and (len(pending) >= _PENDING or pending[0].done()):
                pending.popleft().result()
            pending.append(pool.submit(atomic_write_bytes, path, data))

        try:
            yield write
            while pending:
                pending.popleft().result()
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise


def atomic_write_text(path: Path | str, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def sha256_file(path: Path | str) -> str:
    """The sha256 of a file's bytes (hex), read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


__all__ = [
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "background_writes",
    "sha256_file",
]
