"""``logscan info`` and ``logscan frames`` through typer's CliRunner."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import typer
from logfiles import CAM, T0, level, times_at, write_mcap_ros2, write_ros1_bag
from typer.testing import CliRunner

from logscan.cli import frames, info

app = typer.Typer()
info.register(app)
frames.register(app)
runner = CliRunner()


def _logs(tmp_path: Path) -> Path:
    root = tmp_path / "logs"
    root.mkdir()
    write_mcap_ros2(root / "drive.mcap", times_at(30, 2))
    write_ros1_bag(root / "arm.bag", times_at(15, 2))
    return root


def test_info_prints_a_table_per_log_and_exits_zero(tmp_path: Path) -> None:
    res = runner.invoke(app, ["info", str(_logs(tmp_path))])
    assert res.exit_code == 0, res.output
    assert "drive.mcap" in res.output and "arm.bag" in res.output
    assert "mcap-ros2" in res.output and "ros1-bag" in res.output
    assert "30.00" in res.output and "camera" in res.output and "task" in res.output


def test_info_json_lists_topics_roles_and_rates(tmp_path: Path) -> None:
    res = runner.invoke(app, ["info", str(_logs(tmp_path)), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["errors"] == []
    by_name = {Path(d["path"]).name: d for d in doc["logs"]}
    drive = by_name["drive.mcap"]
    assert drive["format"] == "mcap-ros2" and drive["cameras"] == [CAM]
    cam = next(t for t in drive["topics"] if t["name"] == CAM)
    assert cam["count"] == 60 and abs(cam["rate_hz"] - 30.0) < 1e-6 and cam["role"] == "camera"
    assert abs(by_name["arm.bag"]["duration_s"] - 29 / 15) < 1e-9


def test_info_reports_one_line_per_broken_file_and_exits_one(tmp_path: Path) -> None:
    root = _logs(tmp_path)
    (root / "broken.mcap").write_bytes(b"not an mcap")
    (root / "zero.db3").write_bytes(b"")
    res = runner.invoke(app, ["info", str(root), "--json"])
    assert res.exit_code == 1
    doc = json.loads(res.stdout)
    assert len(doc["logs"]) == 2
    errors = {Path(e["path"]).name: e["error"] for e in doc["errors"]}
    assert set(errors) == {"broken.mcap", "zero.db3"}
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 2 and any("broken.mcap" in ln and "not an MCAP" in ln for ln in lines)


def test_frames_exports_images_and_index_csv(tmp_path: Path) -> None:
    log = write_mcap_ros2(tmp_path / "drive.mcap", times_at(30, 3))
    out = tmp_path / "frames"
    res = runner.invoke(app, ["frames", str(log), "--topic", CAM, "--rate", "2", "--out", str(out)])
    assert res.exit_code == 0, res.output
    with open(out / "index.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["t_ns"]) - T0 for r in rows][:3] == [0, 500_000_000, 1_000_000_000]
    assert len(rows) == 7 and {r["topic"] for r in rows} == {CAM}
    for r, i in zip(rows, [0, 15, 30], strict=False):
        assert r["file"] == f"camera_front_image_compressed/{r['t_ns']}.jpg"
        img = cv2.imread(str(out / r["file"]))
        assert img is not None and abs(int(img.mean()) - level(i)) <= 2
    assert "7 frames of 90 messages" in res.output


def test_frames_unknown_topic_fails_with_one_line(tmp_path: Path) -> None:
    log = write_mcap_ros2(tmp_path / "drive.mcap", times_at(30, 1))
    res = runner.invoke(app, ["frames", str(log), "--topic", "/nope", "--out", str(tmp_path / "o")])
    assert res.exit_code == 1
    assert "no topic '/nope'" in res.stderr and "drive.mcap" in res.stderr
