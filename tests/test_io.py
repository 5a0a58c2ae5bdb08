from __future__ import annotations

from pathlib import Path

import pytest

from logscan._io import atomic_path, atomic_write_bytes, atomic_write_text


def test_atomic_write_replaces_whole_file(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "out.txt"
    atomic_write_text(target, "first")
    atomic_write_bytes(target, b"second")
    assert target.read_bytes() == b"second"
    assert [p.name for p in target.parent.iterdir()] == ["out.txt"]  # no temp left behind


def test_atomic_path_keeps_old_file_when_writer_fails(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half written")
        raise RuntimeError("crash mid-write")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_atomic_write_gives_the_usual_file_mode(tmp_path: Path) -> None:
    import os

    umask = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "report.html", "x")
    finally:
        os.umask(umask)
    assert (tmp_path / "report.html").stat().st_mode & 0o777 == 0o644


def test_atomic_write_leaves_the_umask_alone(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Reading the umask means setting it: a writer thread doing that would let the main
    thread create files world-writable meanwhile. The kernel applies it instead."""
    import os

    from logscan import _io

    def touched(mask: int) -> int:
        raise AssertionError("os.umask called")

    umask = os.umask(0o027)
    try:
        monkeypatch.setattr(_io.os, "umask", touched)
        atomic_write_bytes(tmp_path / "deep" / "er" / "a.jpg", b"x")
        with _io.background_writes() as write:
            write(tmp_path / "b.jpg", b"y")
    finally:
        monkeypatch.undo()
        os.umask(umask)
    assert (tmp_path / "deep" / "er" / "a.jpg").stat().st_mode & 0o777 == 0o640
    assert (tmp_path / "b.jpg").stat().st_mode & 0o777 == 0o640


def test_atomic_path_rejects_impossible_paths_with_one_line(tmp_path: Path) -> None:
    from logscan.errors import OutputError

    with pytest.raises(OutputError, match="NUL byte"), atomic_path(tmp_path / "a\x00b"):
        pass
    with pytest.raises(OutputError, match="over 255 bytes"), atomic_path(tmp_path / ("x" * 300)):
        pass
    (tmp_path / "file").write_text("x")
    with (
        pytest.raises(OutputError, match="cannot write here"),
        atomic_path(tmp_path / "file" / "y"),
    ):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_atomic_write_keeps_a_long_but_valid_name(tmp_path: Path) -> None:
    name = "n" * 250 + ".jpg"  # the temporary file's name must not overflow 255 bytes
    atomic_write_bytes(tmp_path / name, b"data")
    assert [p.name for p in tmp_path.iterdir()] == [name]


def test_background_writes_land_every_file_and_hold_few_in_memory(tmp_path: Path) -> None:
    import threading

    from logscan import _io

    started: list[str] = []
    waiting: list[int] = []
    real = _io._Staged.add

    def spy(self: _io._Staged, path: Path | str, data: bytes) -> None:
        started.append(threading.current_thread().name)
        real(self, path, data)

    _io._Staged.add, saved = spy, _io._Staged.add  # type: ignore[method-assign]
    try:
        with _io.background_writes() as write:
            writer = write.__self__  # type: ignore[attr-defined]
            for i in range(100):
                write(tmp_path / "d" / f"{i}.bin", bytes([i]) * 1000)
                waiting.append(len(writer._pending))
    finally:
        _io._Staged.add = saved  # type: ignore[method-assign]
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == sorted(
        f"{i}.bin" for i in range(100)
    )
    assert all((tmp_path / "d" / f"{i}.bin").read_bytes() == bytes([i]) * 1000 for i in range(100))
    assert len(started) == 100 and all(n.startswith("logscan-write") for n in started)
    assert max(waiting) <= _io._PENDING  # the caller waits rather than queue every file


def test_background_writes_land_a_full_batch_before_the_flush_in_call_order(
    tmp_path: Path,
) -> None:
    from logscan._io import _BATCH, BackgroundWriter

    writer = BackgroundWriter()
    try:
        for i in range(_BATCH + 3):
            writer.write(tmp_path / "same.bin", str(i).encode())  # the later write wins
            writer.write(tmp_path / f"{i}.bin", b"x")
        while writer._pending:
            writer._pending.popleft().result()
        # 2 * (_BATCH + 3) files written: the first two batches have landed, the rest
        # wait for the flush under temporary names (never a partial file under its own)
        landed = sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith("."))
        assert len(landed) == _BATCH + 1 and (tmp_path / "same.bin").exists()
        assert len(list(tmp_path.glob(".*.tmp"))) == 2 * (_BATCH + 3) - 2 * _BATCH
    finally:
        writer.close()
    assert (tmp_path / "same.bin").read_bytes() == str(_BATCH + 2).encode()
    assert len(list(tmp_path.glob("*.bin"))) == _BATCH + 4
    assert not list(tmp_path.glob(".*.tmp"))


def test_background_writes_raise_the_first_failure_from_the_next_write_or_on_exit(
    tmp_path: Path,
) -> None:
    from logscan._io import background_writes
    from logscan.errors import OutputError

    with pytest.raises(OutputError, match="NUL byte"), background_writes() as write:
        writer = write.__self__  # type: ignore[attr-defined]
        write(tmp_path / "a.bin", b"a")
        write(tmp_path / "b\x00.bin", b"b")  # fails on the writer thread
        write(tmp_path / "c.bin", b"c")
        writer._pending[-1].exception(timeout=10)  # c is written (its rename waits)
        write(tmp_path / "later.bin", b"x")  # raises before it is queued
    # a and c were written in full before the failure was seen: they land
    assert (tmp_path / "a.bin").read_bytes() == b"a" and (tmp_path / "c.bin").read_bytes() == b"c"
    assert not (tmp_path / "later.bin").exists()
    with pytest.raises(OutputError, match="NUL byte"), background_writes() as write:
        write(tmp_path / "d\x00.bin", b"d")  # nothing after it: raised on exit
    assert not list(tmp_path.glob(".*.tmp"))


def test_background_writes_that_cannot_be_made_durable_leave_the_old_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from logscan import _io

    (tmp_path / "keep.bin").write_bytes(b"old")

    def broken(fd: int) -> None:
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(_io.os, "fsync", broken)
    with pytest.raises(OSError, match="Input/output"), _io.background_writes() as write:
        write(tmp_path / "keep.bin", b"new")
        write(tmp_path / "other.bin", b"x")
    assert (tmp_path / "keep.bin").read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.bin"]  # no temporary file


def test_atomic_write_bytes_leaves_no_temporary_file_when_the_write_fails(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import os

    from logscan import _io

    (tmp_path / "keep.txt").write_text("old")

    def full(fd: int, data: object) -> int:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(_io.os, "write", full)
    with pytest.raises(OSError, match="No space"):
        _io.atomic_write_bytes(tmp_path / "keep.txt", b"new")
    monkeypatch.setattr(_io.os, "write", os.write)
    assert (tmp_path / "keep.txt").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]


def test_the_first_write_into_a_folder_removes_the_orphans_of_a_killed_writer(
    tmp_path: Path,
) -> None:
    import os
    import time

    from logscan._io import ORPHAN_AGE_S, background_writes

    old = time.time() - ORPHAN_AGE_S - 60
    orphans = [".1700.jpg.0123456789ab.tmp", ".1800.jpg.k2_x9qzt.tmp"]  # ours, mkstemp's
    kept = [
        ".1900.jpg.fedcba987654.tmp",  # fresh: a live writer may still rename it
        ".notes.tmp",  # hidden, but not a name these writers make
        "1600.jpg",
    ]
    for name in orphans + kept:
        (tmp_path / name).write_bytes(b"x")
    for name in orphans + kept[1:]:
        os.utime(tmp_path / name, (old, old))
    with background_writes() as write:
        write(tmp_path / "2000.jpg", b"new")
        write(tmp_path / "sub" / "2100.jpg", b"new")  # a folder without orphans
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["2000.jpg", "sub", *kept])
