"""``logscan info`` on damaged logs: one line per bad log naming it, exit 1, the batch goes on."""

from __future__ import annotations

import json
import sqlite3
import struct
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "logs"))

from logfiles import (
    CAM,
    T0,
    times_at,
    write_db3,
    write_example_mcap,
    write_mcap_cdr,
    write_mcap_ros2,
    write_ros1_bag,
)
from mcap.writer import CompressionType
from ros2bags import write_rosbag2_mcap

from logscan.cli import app

runner = CliRunner()


def _flip(path: Path, pos: int, data: bytes) -> Path:
    blob = bytearray(path.read_bytes())
    blob[pos : pos + len(data)] = data
    path.write_bytes(bytes(blob))
    return path


def _bag_lengths(path: Path) -> list[int]:
    """Offsets of the header-length fields of a ROS 1 bag's records."""
    data = path.read_bytes()
    pos, out = data.index(b"\n") + 1, []
    while pos + 4 <= len(data):
        (hlen,) = struct.unpack_from("<I", data, pos)
        (dlen,) = struct.unpack_from("<I", data, pos + 4 + hlen)
        out.append(pos)
        pos += 8 + hlen + dlen
    return out


def _bad_not_mcap(d: Path) -> Path:
    p = d / "text.mcap"
    p.write_text("hello, not a log\n")
    return p


def _bad_truncated_header(d: Path) -> Path:
    p = write_mcap_cdr(d / "cut.mcap", times_at(10, 1))
    p.write_bytes(p.read_bytes()[:12])
    return p


def _bad_ros1_huge_header(d: Path) -> Path:
    p = write_ros1_bag(d / "huge.bag", times_at(10, 1))
    return _flip(p, _bag_lengths(p)[0], struct.pack("<I", 0xFFFFFFF0))  # a 4 GiB bag header


def _bad_ros1_garbage(d: Path) -> Path:
    p = write_ros1_bag(d / "junk.bag", times_at(10, 1))
    return _flip(p, 13, b"\x00" * 64)


def _bad_db3_pages(d: Path) -> Path:
    p = write_db3(d / "pages.db3", times_at(10, 1))
    blob = bytearray(p.read_bytes())
    blob[4096:] = b"\xa5" * (len(blob) - 4096)  # every page after the first scrambled
    p.write_bytes(bytes(blob))
    return p


def _bad_zero(d: Path) -> Path:
    p = d / "zero.bag"
    p.write_bytes(b"")
    return p


def _bad_bag_folder_no_files(d: Path) -> Path:
    bag = write_rosbag2_mcap(d / "gone", times_at(10, 1))
    (bag / "gone_0.mcap").unlink()
    return bag


def _bad_bag_folder_metadata(d: Path) -> Path:
    bag = d / "onlymeta"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    return bag


BAD: dict[str, tuple[Callable[[Path], Path], str]] = {
    "not-mcap": (_bad_not_mcap, "not an MCAP"),
    "truncated-header": (_bad_truncated_header, "no header record"),
    "ros1-huge-header": (_bad_ros1_huge_header, "not a readable ros1-bag"),
    "ros1-garbage": (_bad_ros1_garbage, "not a readable ros1-bag"),
    "db3-pages": (_bad_db3_pages, "ros2-db3"),
    "zero-bytes": (_bad_zero, "empty file"),
    "bag-folder-no-files": (_bad_bag_folder_no_files, "no readable bag file"),
    "bag-folder-bad-metadata": (_bad_bag_folder_metadata, "unreadable metadata.yaml"),
}


def _good(root: Path) -> None:
    write_mcap_ros2(root / "drive.mcap", times_at(30, 1))
    write_ros1_bag(root / "arm.bag", times_at(15, 1))


@pytest.mark.parametrize("case", sorted(BAD))
def test_info_bad_log_is_one_line_naming_it_and_the_batch_goes_on(
    case: str, tmp_path: Path
) -> None:
    root = tmp_path / "logs"
    root.mkdir()
    _good(root)
    make, cause = BAD[case]
    bad = make(root)
    res = runner.invoke(app, ["info", str(root), "--json"])
    assert res.exit_code == 1, res.output
    assert isinstance(res.exception, SystemExit) and "Traceback" not in res.output
    lines = res.stderr.splitlines()
    errors = [ln for ln in lines if ln.startswith("error:")]
    assert len(errors) == 1 and bad.name in errors[0] and cause in errors[0], res.stderr
    assert "unexpected" not in errors[0]
    assert all(ln.startswith(("error:", "warning:")) for ln in lines), res.stderr
    doc = json.loads(res.stdout)
    assert sorted(Path(d["path"]).name for d in doc["logs"]) == ["arm.bag", "drive.mcap"]


def test_info_damaged_summary_falls_back_to_the_scan_with_a_warning(tmp_path: Path) -> None:
    p = write_mcap_cdr(tmp_path / "sum.mcap", times_at(30, 1), compression=CompressionType.ZSTD)
    size = p.stat().st_size
    (summary_start,) = struct.unpack_from("<Q", p.read_bytes(), size - 8 - 29 + 9)
    _flip(p, summary_start + 9 + 2, b"\xff\xff\xff\x7f")  # a schema name length past the end
    res = runner.invoke(app, ["info", str(p), "--json"])
    assert res.exit_code == 0, res.output
    (line,) = res.stderr.splitlines()
    assert line.startswith("warning:") and "sum.mcap" in line and "linear scan" in line
    cam = next(t for t in json.loads(res.stdout)["logs"][0]["topics"] if t["name"] == CAM)
    assert cam["count"] == 30


def test_info_rosbag2_mcap_folder_counts_match_its_metadata(tmp_path: Path) -> None:
    bag = write_rosbag2_mcap(tmp_path / "talker", times_at(20, 1), splits=2)
    res = runner.invoke(app, ["info", str(bag), "--json"])
    assert res.exit_code == 0 and res.stderr == "", res.output
    (log,) = json.loads(res.stdout)["logs"]
    assert log["format"] == "ros2-bag" and {t["name"]: t["count"] for t in log["topics"]}[CAM] == 20


def test_info_prints_names_with_markup_characters_literally(tmp_path: Path) -> None:
    p = tmp_path / "odd[bold].mcap"
    p.write_text("not a log")
    res = runner.invoke(app, ["info", str(tmp_path)])
    assert res.exit_code == 1
    (line,) = res.stderr.splitlines()
    assert "odd[bold].mcap" in line


def test_info_sqlite_message_with_text_payload_is_not_a_crash(tmp_path: Path) -> None:
    p = write_db3(tmp_path / "text.db3", times_at(10, 1))
    con = sqlite3.connect(p)
    con.execute("UPDATE messages SET data = 'text'")
    con.commit()
    con.close()
    res = runner.invoke(app, ["frames", str(p), "--out", str(tmp_path / "out")])
    assert res.exit_code == 1 and "Traceback" not in res.output
    errors = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
    assert errors and all("text.db3" in ln for ln in errors), res.stderr


def test_info_prints_a_camera_named_with_markup_emoji_codes_and_escapes_as_it_is(
    tmp_path: Path,
) -> None:
    """Both tables (topics, and perception per camera) show the name from the log."""
    import base64

    import cv2
    import numpy as np
    from mcap.writer import Writer as McapWriter

    topic = "/cam/[bold]x[/bold]/:smile:/[/i]\x1b[2J"  # and an ESC: shown, never sent
    ok, jpeg = cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))
    assert ok
    body = json.dumps({"format": "jpeg", "data": base64.b64encode(jpeg.tobytes()).decode()})
    path = tmp_path / "odd.mcap"
    with open(path, "wb") as fh:
        w = McapWriter(fh, compression=CompressionType.NONE)
        w.start(profile="", library="logscan-tests")
        cid = w.register_channel(
            topic, "json", w.register_schema("foxglove.CompressedImage", "jsonschema", b"{}")
        )
        for i in range(4):
            w.add_message(cid, T0 + i * 250_000_000, body.encode(), T0 + i * 250_000_000)
        w.finish()
    res = runner.invoke(app, ["info", str(path)])
    assert res.exit_code == 0, res.output
    shown = topic.replace("\x1b", "\\x1b")
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith(shown)]
    assert len(lines) == 2, res.stdout  # the topic table's row and the camera's row
    assert "😄" not in res.stdout and "\\[" not in res.stdout and "\x1b" not in res.stdout


def test_info_json_names_the_schema_a_summary_leaves_out_and_errors_on_an_unknown_encoding(
    tmp_path: Path,
) -> None:
    write_example_mcap(tmp_path / "json.mcap")
    write_example_mcap(tmp_path / "wrong.mcap", encoding="wrong_format")
    res = runner.invoke(app, ["info", str(tmp_path), "--json"])
    assert res.exit_code == 1  # the unknown encoding is an error ...
    doc = json.loads(res.stdout[res.stdout.index("{") :])
    logs = {Path(d["path"]).name: d for d in doc["logs"]}  # ... and both logs are listed
    for name in ("json.mcap", "wrong.mcap"):
        topics = {t["name"]: (t["msgtype"], t["count"]) for t in logs[name]["topics"]}
        assert topics == {"/a": ("Example", 10), "/b": ("Example", 10), "/c": ("Other", 5)}
    assert logs["json.mcap"]["errors"] == []
    assert "'wrong_format'" in logs["wrong.mcap"]["errors"][0]
    assert "error:" in res.stderr and "wrong_format" in res.stderr


def test_info_says_in_one_line_that_a_log_has_no_camera(tmp_path: Path) -> None:
    write_example_mcap(tmp_path / "x.mcap")
    res = runner.invoke(app, ["info", str(tmp_path / "x.mcap")])
    assert res.exit_code == 0, res.output
    assert "no camera topic: a scan skips this log" in res.stdout
    assert "perception per camera" not in res.stdout


@pytest.mark.parametrize("columns", [40, 200])
def test_piped_info_and_scan_cut_no_path(tmp_path: Path, columns: int) -> None:
    """Output that goes to a pipe keeps every path whole, whatever ``$COLUMNS`` says."""
    import os
    import subprocess

    deep = tmp_path / ("fleet_" + "x" * 60) / "2026-12-24" / ("vehicle_" + "y" * 40)
    deep.mkdir(parents=True)
    log = write_mcap_ros2(deep / "drive_with_a_long_name_0001.mcap", times_at(5, 2))
    env = {**os.environ, "COLUMNS": str(columns)}
    env.pop("FORCE_COLOR", None)
    run = tmp_path / ("run_" + "z" * 70)
    for cmd in (["info", str(deep)],
                ["scan", str(deep), "--out", str(run), "--cache", str(tmp_path / "c.sqlite")]):  # fmt: skip
        done = subprocess.run([sys.executable, "-m", "logscan.cli", *cmd], capture_output=True,
                              text=True, env=env, timeout=300)  # fmt: skip
        assert done.returncode == 0, done.stderr[-2000:]
        assert "…" not in done.stdout and "..." not in done.stdout
        if cmd[0] == "info":
            assert str(log) in done.stdout
            assert CAM in done.stdout
        else:
            assert str(run / "index.html") in done.stdout
            assert "drive_with_a_long_name_0001.mcap" in done.stdout  # the coverage table's log
