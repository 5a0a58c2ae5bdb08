"""``logscan frames`` on damaged logs: corrupt frames counted and reported once, exit codes."""

from __future__ import annotations

import base64
import csv
import json
import struct
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "logs"))

from logfiles import T0, times_at, write_mcap_cdr

from logscan.cli import app

runner = CliRunner()


def _jpeg(seed: int) -> bytes:
    img = np.random.default_rng(seed).integers(0, 255, (96, 128, 3), dtype=np.uint8)
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    return buf.tobytes()


def _damaged(seed: int) -> bytes:
    """A JPEG with restart markers spliced into its entropy data: libjpeg warns, returns pixels."""
    b = bytearray(_jpeg(seed))
    mid = len(b) // 2
    b[mid : mid + 20] = b"\xff\xd0" * 10
    return bytes(b)


def _cams(path: Path, cams: dict[str, list[bytes]], rate_hz: float = 4.0) -> Path:
    """foxglove JSON MCAP with one CompressedImage channel per topic."""
    with open(path, "wb") as fh:
        w = McapWriter(fh, compression=CompressionType.NONE)
        w.start(profile="", library="logscan-tests")
        sid = w.register_schema("foxglove.CompressedImage", "jsonschema", b"{}")
        for topic, frames in cams.items():
            cid = w.register_channel(topic, "json", sid)
            for i, data in enumerate(frames):
                t = T0 + round(i * 1e9 / rate_hz)
                body = {"format": "jpeg", "data": base64.b64encode(data).decode()}
                w.add_message(cid, t, json.dumps(body).encode(), t)
        w.finish()
    return path


def _errors(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith("error:")]


def test_frames_damaged_jpegs_are_counted_once_and_libjpeg_stays_quiet(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    frames = [_jpeg(i) if i % 2 else _damaged(i) for i in range(8)]  # 4 Hz: every other sampled
    log = _cams(tmp_path / "cam.mcap", {"/cam": frames}, rate_hz=2.0)
    res = runner.invoke(app, ["frames", str(log), "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    warnings = [ln for ln in res.stderr.splitlines() if ln.startswith("warning:")]
    assert len(warnings) == 1, res.stderr  # once per log, not once per frame
    w = warnings[0]
    assert "cam.mcap" in w and "skipped 4 corrupt frame(s)" in w and "/cam: 4 at t_ns" in w
    assert str(T0) in w and "Corrupt JPEG data" in w and ", ..." in w
    assert "/cam: 4 frames of 8 messages" in res.stdout and "4 corrupt" in res.stdout
    assert "Corrupt JPEG" not in capfd.readouterr().err  # libjpeg's own print was captured
    with open(tmp_path / "out" / "index.csv") as fh:
        assert len(list(csv.DictReader(fh))) == 4


def test_frames_camera_with_no_good_frame_exits_one_and_the_other_camera_is_written(
    tmp_path: Path,
) -> None:
    log = _cams(
        tmp_path / "two.mcap",
        {"/good": [_jpeg(i) for i in range(4)], "/bad": [b"\xff\xd8 not a jpeg"] * 4},
    )
    out = tmp_path / "out"
    res = runner.invoke(app, ["frames", str(log), "--out", str(out)])
    assert res.exit_code == 1 and isinstance(res.exception, SystemExit)
    (error,) = _errors(res.stderr)
    assert "two.mcap" in error and "'/bad'" in error and "no good frame" in error
    with open(out / "index.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["topic"] for r in rows} == {"/good"} and len(rows) == 3
    assert all((out / r["file"]).is_file() for r in rows)


def test_frames_damaged_chunk_counts_its_frames_and_keeps_the_rest(tmp_path: Path) -> None:
    log = write_mcap_cdr(
        tmp_path / "chunks.mcap", times_at(10, 3), compression=CompressionType.ZSTD
    )
    blob = bytearray(log.read_bytes())
    pos, chunks = 8, []
    while True:  # find the chunk records (opcode 6)
        op, n = struct.unpack_from("<BQ", blob, pos)
        if op == 6:
            chunks.append((pos, n))
        if op in (15, 2):
            break
        pos += 9 + n
    start, n = chunks[len(chunks) // 2]
    blob[start + 9 + 60 : start + 9 + n] = b"\x00" * (n - 60)  # its zstd stream destroyed
    log.write_bytes(bytes(blob))
    res = runner.invoke(app, ["frames", str(log), "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    (w,) = [ln for ln in res.stderr.splitlines() if ln.startswith("warning:")]
    assert "chunks.mcap" in w and "corrupt frame(s)" in w and "zstd" in w
    assert "Traceback" not in res.output


def test_frames_unreadable_log_is_one_line_and_exit_one(tmp_path: Path) -> None:
    log = tmp_path / "junk.bag"
    log.write_bytes(b"#ROSBAG V2.0\n" + b"\xff" * 200)
    res = runner.invoke(app, ["frames", str(log), "--out", str(tmp_path / "out")])
    assert res.exit_code == 1 and isinstance(res.exception, SystemExit)
    (line,) = res.stderr.splitlines()
    assert line.startswith("error:") and "junk.bag" in line


def test_frames_topic_names_become_safe_unique_directories(tmp_path: Path) -> None:
    long_topic = "/cam/" + "x" * 400
    topics = ["/a/b", "/a_b", "/nul\x00cam", long_topic, "/../../escape", "/[bold]cam"]
    log = _cams(tmp_path / "names.mcap", {t: [_jpeg(0), _jpeg(1)] for t in topics})
    out = tmp_path / "out"
    res = runner.invoke(app, ["frames", str(log), "--out", str(out)])
    assert res.exit_code == 0, res.output
    with open(out / "index.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    dirs = {r["topic"]: r["file"].split("/")[0] for r in rows}
    assert set(dirs) == set(topics) and len(set(dirs.values())) == len(topics)
    for d in dirs.values():
        assert "\x00" not in d and len(d) <= 100 and not d.startswith(".")
        assert (out / d).resolve().parent == out.resolve()
    assert dirs["/a/b"] == "a_b" and dirs["/a_b"].startswith("a_b-")
    assert all((out / r["file"]).is_file() for r in rows)


def test_frames_prints_topic_and_path_names_as_they_are(tmp_path: Path) -> None:
    """Markup, a stray closing tag and emoji codes in a topic name or a path are text."""
    topic = "/cam/[bold]x[/bold]/:smile:/[/i]"
    out = tmp_path / "out[red]:thumbs_up:"
    log = _cams(tmp_path / "odd.mcap", {topic: [_jpeg(i) for i in range(4)]}, rate_hz=2.0)
    res = runner.invoke(app, ["frames", str(log), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert f"{topic}: 4 frames of 4 messages" in res.stdout
    assert f"wrote 4 images and {out / 'index.csv'}" in res.stdout
    assert "😄" not in res.stdout and "\\[" not in res.stdout
