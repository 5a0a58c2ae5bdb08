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
