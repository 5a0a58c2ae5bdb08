"""A folder of real logs as fleets keep it: scanned, skipped and failed logs, exit codes, the report.

Every log is written by a real writer (mcap's protobuf writer, mcap_ros2, rosbags' ROS 1 and
ROS 2 writers, rosbag2-style split MCAP), in conventions the sample logs do not use: a foxglove
protobuf camera, a split bag, a ROS 1 bag of diagnostics only.
"""

from __future__ import annotations

import json
import re
import sqlite3
from html.parser import HTMLParser
from pathlib import Path

import pytest
from browser_util import chromium, needs_chromium
from logfiles import T0, times_at, write_mcap_protobuf, write_ros2_bag
from mcap_ros2.writer import Writer as Ros2Writer
from ros2bags import write_rosbag2_mcap
from typer.testing import CliRunner

from logscan.cli import app
from logscan.logs.typestore import ros1_typestore
from logscan_samplegen.rosio import write_bag1


def _no_camera_mcap(path: Path) -> Path:
    """A ROS 2 MCAP of vehicle speed and diagnostics: no camera."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        w = Ros2Writer(fh)
        speed = w.register_msgdef("std_msgs/msg/Float64", "float64 data")
        diag = w.register_msgdef("std_msgs/msg/String", "string data")
        for i in range(20):
            t = T0 + i * 50_000_000
            w.write_message("/vehicle/speed", speed, {"data": 3.0}, log_time=t, publish_time=t)
            w.write_message("/diagnostics", diag, {"data": "ok"}, log_time=t, publish_time=t)
        w.finish()
    return path


def _diagnostics_bag(path: Path) -> Path:
    """A ROS 1 bag without images (rosbags' writer)."""
    store = ros1_typestore()
    string = store.types["std_msgs/msg/String"]
    msgs = [("/rosout_agg", "std_msgs/msg/String", T0 + i * 100_000_000, string(data=f"line {i}"))
            for i in range(10)]  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_bag1(path, store, msgs)


def _unknown_format_db3(folder: Path) -> Path:
    """A ROS 2 sqlite3 bag whose topics declare the serialisation format ``wrong_format``."""
    write_ros2_bag(folder, times_at(5, 2))
    meta = folder / "metadata.yaml"
    meta.write_text(meta.read_text().replace("serialization_format: cdr", "serialization_format: wrong_format"))  # fmt: skip
    with sqlite3.connect(next(folder.glob("*.db3"))) as con:
        con.execute("UPDATE topics SET serialization_format = 'wrong_format'")
    return folder


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Camera logs, logs without a camera and an empty file: all readable."""
    root = tmp_path_factory.mktemp("outcomes") / "fleet"
    (root / "cams").mkdir(parents=True)
    write_mcap_protobuf(root / "cams" / "front.mcap", times_at(5, 2))
    write_rosbag2_mcap(root / "cams" / "split", times_at(5, 3), splits=2)
    _no_camera_mcap(root / "vehicle" / "speed.mcap")
    _diagnostics_bag(root / "vehicle" / "diagnostics.bag")
    (root / "vehicle" / "crashed_at_start.mcap").write_bytes(b"")
    return root


def _scan(root: Path, out: Path, *flags: str) -> tuple[int, dict, str]:
    res = CliRunner().invoke(
        app,
        ["scan", str(root), "--out", str(out), "--cache", str(out.parent / f"{out.name}.sqlite"),
         "--json", *flags],
    )  # fmt: skip
    summary = json.loads(res.stdout[res.stdout.index("{") :]) if "{" in res.stdout else {}
    return res.exit_code, summary, res.output


def test_a_readable_folder_exits_0_with_skips_counted_not_failed(
    tree: Path, tmp_path: Path
) -> None:
    code, s, out = _scan(tree, tmp_path / "run")
    assert code == 0, out
    assert (s["logs"], s["logs_scanned"], s["logs_skipped"], s["logs_failed"]) == (5, 2, 3, 0)
    assert s["logs_skipped_by_reason"] == {"empty log": 1, "no camera topic": 2}
    assert s["errors"] == []
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    rows = {r["log"]: r for r in meta["not_scanned"]}
    assert set(rows) == {"vehicle/speed.mcap", "vehicle/diagnostics.bag", "vehicle/crashed_at_start.mcap"}  # fmt: skip
    assert rows["vehicle/speed.mcap"]["state"] == "skipped"
    assert rows["vehicle/speed.mcap"]["reason"].startswith(
        "no camera topic: 2 topics, /diagnostics"
    )
    assert rows["vehicle/crashed_at_start.mcap"]["reason"] == "empty log: the file has 0 bytes"
    assert set(meta["logs"]) == {"cams/front.mcap", "cams/split"}


def test_fail_on_skipped_and_a_bad_flag(tree: Path, tmp_path: Path) -> None:
    code, s, out = _scan(tree, tmp_path / "run", "--fail-on", "skipped")
    assert code == 1 and s["logs_skipped"] == 3
    assert "3 log(s) skipped (--fail-on skipped)" in out
    code, _, out = _scan(tree, tmp_path / "run2", "--fail-on", "never")
    assert code == 2, out  # a usage error
    code, _, out = _scan(tree, tmp_path / "run3", "--rate", "0")
    assert code == 2 and "rate_hz must be > 0" in out  # a configuration error


def test_a_rescan_skips_unchanged_logs_without_opening_them(tree: Path, tmp_path: Path) -> None:
    _scan(tree, tmp_path / "run")
    code, s, _ = _scan(tree, tmp_path / "run")
    assert code == 0 and s["logs_skipped"] == 3 and s["logs_rescanned"] == 0
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["incremental"]["logs_skipped_unchanged"] == 3
    assert meta["incremental"]["outputs_kept"] is True  # skipped logs do not force a new report


@pytest.fixture(scope="module")
def broken(tree: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int, dict, str]:
    import shutil

    root = tmp_path_factory.mktemp("broken") / "fleet"
    shutil.copytree(tree, root)
    (root / "vehicle" / "garbage.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x07" * 64)
    _unknown_format_db3(root / "old" / "wrong_rmw")
    run = root.parent / "run"
    code, s, out = _scan(root, run)
    return run, code, s, out


def test_broken_logs_fail_the_run_and_the_rest_is_scanned(
    broken: tuple[Path, int, dict, str],
) -> None:
    _, code, s, out = broken
    assert code == 1, out
    assert (s["logs"], s["logs_scanned"], s["logs_skipped"], s["logs_failed"]) == (7, 2, 3, 2)
    errors = sorted(s["errors"])
    assert len(errors) == 2 and all("\n" not in e for e in errors)
    assert errors[0].startswith("old/wrong_rmw:") and "wrong_format" in errors[0]
    assert errors[1].startswith("vehicle/garbage.mcap:")


class _Unscanned(HTMLParser):
    """The report's "What logscan did not scan" section: groups in order, rows per group."""

    def __init__(self) -> None:
        super().__init__()
        self.groups: list[str] = []
        self.rows: dict[str, list[list[str]]] = {}
        self.counts: dict[str, int] = {}
        self._cell: list[str] | None = None
        self._row: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "details" and "unscanned" in (a.get("class") or ""):
            self.groups.append(str(a["data-group"]))
            self.rows[self.groups[-1]] = []
        elif tag == "span" and "outcome" in (a.get("class") or "").split():
            self.counts[str(a["data-state"])] = int(str(a["data-n"]))
        elif tag == "tr" and "data-log" in a and self.groups:
            self._row = []
        elif tag == "td" and self._row is not None:
            self._cell = []

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)

    def handle_endtag(self, tag: str) -> None:
        if tag == "td" and self._cell is not None and self._row is not None:
            self._row.append("".join(self._cell).strip())
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self.rows[self.groups[-1]].append(self._row)
            self._row = None


@needs_chromium
def test_report_lists_every_unscanned_log_with_its_reason(
    broken: tuple[Path, int, dict, str], tmp_path: Path
) -> None:
    run, *_ = broken
    dom, console = chromium((run / "index.html").as_uri(), tmp_path, "--dump-dom")
    assert not [c for c in console if "Uncaught" in c]
    page = _Unscanned()
    page.feed(dom)
    assert page.counts == {"found": 7, "scanned": 2, "skipped": 3, "failed": 2}
    assert page.groups == ["failed", "empty log", "no camera topic"]  # failed logs first
    failed = {Path(p).name: reason for p, reason in page.rows["failed"]}
    assert set(failed) == {"garbage.mcap", "wrong_rmw"}
    assert "wrong_format" in failed["wrong_rmw"]
    paths = [p for rows in page.rows.values() for p, _ in rows]
    assert len(paths) == 5 and all(Path(p).is_absolute() or "/" in p for p in paths)
    names = {Path(p).name for p in paths}
    assert names == {"garbage.mcap", "wrong_rmw", "crashed_at_start.mcap", "speed.mcap", "diagnostics.bag"}  # fmt: skip
    reasons = dict((Path(p).name, r) for p, r in page.rows["no camera topic"])
    assert re.match(r"no camera topic: 1 topic, /rosout_agg \(std_msgs/msg/String\)", reasons["diagnostics.bag"])  # fmt: skip
