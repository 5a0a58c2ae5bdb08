"""Atomic file writes: a reader sees the old file or the new one, never half of one."""

from __future__ import annotations

import hashlib
import os
import re
import time
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

from logscan.errors import OutputError

#: Characters of the target's name kept in the temporary file's name (255 is the usual limit).
_TMP_NAME = 64

#: A new file, never an existing one or a link (as ``tempfile.mkstemp`` opens it).
_CREATE = (
    os.O_WRONLY
    | os.O_CREAT
    | os.O_EXCL
    | getattr(os, "O_NOFOLLOW", 0)
    | getattr(os, "O_CLOEXEC", 0)
)


def _temp_beside(target: Path) -> tuple[int, Path]:
    """An open, empty temporary file in ``target``'s folder (made if missing), with the
    mode a plain ``open()`` would give it; an :class:`OutputError` for a path that cannot be.

    The file is created with mode 0o666, so the kernel applies the process's umask as for
    ``open()``: no ``umask``/``fchmod`` round trip (``os.umask`` reads by writing, which a
    writer thread must not race with the main thread's file creation).
    """
    if "\x00" in str(target):
        raise OutputError(f"{str(target)!r}: path contains a NUL byte")
    if any(len(os.fsencode(part)) > 255 for part in target.parts):
        raise OutputError(f"{str(target)[:200]!r}...: a path component is over 255 bytes")
    prefix = f".{target.name[:_TMP_NAME]}."
    made = False
    while True:
        tmp = target.parent / f"{prefix}{os.urandom(6).hex()}.tmp"
        try:
            return os.open(tmp, _CREATE, 0o666), tmp
        except FileExistsError:
            continue
        except FileNotFoundError as err:
            if made:
                raise _cannot_write(target, err) from err
        except OSError as err:
            raise _cannot_write(target, err) from err
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise _cannot_write(target, err) from err
        made = True


def _cannot_write(target: Path, err: OSError) -> OutputError:
    return OutputError(f"{str(target)!r}: cannot write here: {err.strerror or err}")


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
    staged = _Staged()
    staged.add(path, data)
    staged.commit()


#: Writes a :class:`BackgroundWriter` lets wait before the caller waits for one.
_PENDING = 16

#: Files a :class:`BackgroundWriter` writes before it makes them durable and renames them.
_BATCH = 32


#: A temporary file of these writers (``.<name>.<random>.tmp``; ``tempfile.mkstemp`` named
#: them with 8 characters before this module did with 12 hex digits).
_OUR_TEMP = re.compile(r"\..+\.(?:[a-z0-9_]{8}|[0-9a-f]{12})\.tmp")

#: A temporary file untouched this long was left by a process that died before renaming it.
ORPHAN_AGE_S = 600.0


def sweep_orphans(folder: Path, older_than_s: float = ORPHAN_AGE_S) -> int:
    """Remove the temporary files of these writers in ``folder`` that no live write can own
    (untouched for ``older_than_s``): a process killed while it staged frames leaves up to
    32 behind. Returns how many were removed; a folder that cannot be listed is left alone."""
    cutoff = time.time() - older_than_s
    removed = 0
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return 0
    for entry in entries:
        if not _OUR_TEMP.fullmatch(entry.name):
            continue
        try:
            if entry.is_file(follow_symlinks=False) and entry.stat().st_mtime < cutoff:
                os.unlink(entry.path)
                removed += 1
        except OSError:
            continue
    return removed


class _Staged:
    """Files written in full to temporary names beside their targets, not yet durable."""

    def __init__(self) -> None:
        self.files: list[tuple[int, Path, Path]] = []  # (open fd, temporary, target)

    def add(self, path: Path | str, data: bytes) -> None:
        target = Path(path)
        fd, tmp = _temp_beside(target)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
        except BaseException:
            os.close(fd)
            tmp.unlink(missing_ok=True)
            raise
        self.files.append((fd, tmp, target))

    def commit(self) -> None:
        """fsync every staged file, then rename each over its target, in the order written.

        One fsync after another costs about a third of interleaving each with its write
        (ext4 commits its journal once for the files written since the last one). A
        failure removes the temporary files not renamed yet and is raised.
        """
        files, self.files = self.files, []
        renamed = 0
        try:
            try:
                for fd, _, _ in files:
                    os.fsync(fd)
            finally:
                for fd, _, _ in files:
                    os.close(fd)
            for _, tmp, target in files:
                os.replace(tmp, target)
                renamed += 1
        finally:
            for _, tmp, _ in files[renamed:]:
                tmp.unlink(missing_ok=True)


class BackgroundWriter:
    """Atomic file writes on one background thread: ``write(path, data)`` returns at once.

    Each file is written to a temporary name beside its target; every 32 files (and on
    :meth:`flush`) the thread fsyncs them one after another and renames each over its
    target, so a reader, or the disk after a crash, sees the old file or the whole new
    one, as with :func:`atomic_write_bytes`, at a fraction of its cost a file (the fsyncs
    run back to back instead of between the caller's writes). The file system's time
    overlaps the caller's work, files land in call order, and at most 16 writes wait
    (the caller then blocks on the oldest), so memory stays bounded. :meth:`flush`
    returns when every write so far has landed; the first write that failed is raised
    from a later :meth:`write` or :meth:`flush`, and the writes not started by then are
    cancelled (those written in full still land). :meth:`close` flushes and stops the
    thread. The first write into a folder removes the temporary files a killed process
    left there (:func:`sweep_orphans`).
    """

    def __init__(self) -> None:
        self._pool: ThreadPoolExecutor | None = None
        self._pending: deque[Future[None]] = deque()
        self._staged = _Staged()  # touched only on the writer thread
        self._swept: set[Path] = set()  # folders swept of orphans (writer thread)

    def _write(self, path: Path | str, data: bytes) -> None:
        folder = Path(path).parent
        if folder not in self._swept:  # once per folder: one listing
            self._swept.add(folder)
            sweep_orphans(folder)
        self._staged.add(path, data)
        if len(self._staged.files) >= _BATCH:
            self._staged.commit()

    def write(self, path: Path | str, data: bytes) -> None:
        pending = self._pending
        while pending and (len(pending) >= _PENDING or pending[0].done()):
            self._settle(pending.popleft())
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="logscan-write")
        pending.append(self._pool.submit(self._write, path, data))

    def flush(self) -> None:
        while self._pending:
            self._settle(self._pending.popleft())
        if self._pool is not None:
            self._pool.submit(self._staged.commit).result()

    def _settle(self, fut: Future[None]) -> None:
        try:
            fut.result()
        except BaseException:
            self.cancel()
            raise

    def cancel(self) -> None:
        """Drop the writes not started yet (the one running finishes)."""
        for fut in self._pending:
            fut.cancel()
        self._pending.clear()

    def close(self) -> None:
        try:
            self.flush()
        finally:
            if self._pool is not None:
                self._pool.shutdown(wait=True)
                self._pool = None
            self._staged.commit()  # a flush that raised on a write: land the rest


@contextmanager
def background_writes() -> Iterator[Callable[[Path | str, bytes], None]]:
    """Yield the ``write`` of a :class:`BackgroundWriter`, closed (every write landed, the
    first failure raised) when the block ends; on an exception the waiting writes are dropped."""
    writer = BackgroundWriter()
    try:
        yield writer.write
    except BaseException:
        writer.cancel()
        writer.close()
        raise
    writer.close()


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
    "BackgroundWriter",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "background_writes",
    "sha256_file",
    "sweep_orphans",
]
