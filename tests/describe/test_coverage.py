"""Coverage planned without scanning, and ``logscan info``'s perception section."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import perception_logs as pl
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from typer.testing import CliRunner

from logscan.cli import app
from logscan.describe import AnnotationsDescriber, context_for
from logscan.describe.coverage import plan_coverage, vision_infos
from logscan.logs import open_log, select_sample_indices
from logscan.logs.typestore import VISION_MSGS

FRONT = "/camera/front/image_raw/compressed"
REAR = "/camera/rear/image_raw/compressed"

runner = CliRunner()


def _typestore() -> Any:
    """ROS 2 Humble + vision_msgs incl. VisionInfo (a private store: the shared one stays as is)."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    defs = {
        **VISION_MSGS,
        "vision_msgs/msg/VisionInfo": (
            "std_msgs/Header header\nstring method\nstring database_location\nint32 database_version\n"
        ),
    }
    for name, text in defs.items():
        types.update(get_types_from_msg(text, name))
    ts.register(types)
    return ts


def _log(tmp: Path) -> Path:
    """Front: per-detection stamped perception for the first 4 s of 10; rear: no perception."""
    ts = _typestore()
    times = pl.camera_times()
    msgs = pl.camera(ts, FRONT, times, "camera_front_optical_frame")
    msgs += pl.camera(ts, REAR, times, "camera_rear_optical_frame")
    for t in times[:40]:
        arr = pl.detections(ts, t, "camera_front_optical_frame", [("1", 0.9, "t1", (5, 5, 2, 2))])
        msgs.append(
            (
                "/perception/front/detections",
                "vision_msgs/msg/Detection2DArray",
                t + 55_000_000,
                arr,
            )
        )
    vi = ts.types["vision_msgs/msg/VisionInfo"](
        header=pl.header(ts, times[0], "camera_front_optical_frame"),
        method="yolov8n-coco",
        database_location="/detector/class_labels",
        database_version=3,
    )
    msgs.append(("/perception/vision_info", "vision_msgs/msg/VisionInfo", times[0], vi))
    return pl.write_mcap_cdr(tmp / "drive.mcap", ts, msgs)


def test_plan_coverage_per_camera(tmp_path: Path) -> None:
    path = _log(tmp_path)
    describer = AnnotationsDescriber()
    with open_log(path) as lg:
        ctx = context_for(lg, describer)
        plans = {
            p.camera: p
            for p in plan_coverage(
                lg, describer, select=lambda t: select_sample_indices(t, 2.0), context=ctx
            )
        }
        lines = vision_infos(ctx)
    front, rear = plans[FRONT], plans[REAR]
    assert front.link.topic == "/perception/front/detections"
    assert front.link.association == "pattern" and front.link.match_by == "stamp"
    assert front.link.lag_ns is not None and abs(front.link.lag_ns - 55_000_000) < 1_000_000
    assert front.sampled == 21 and front.described == 8 and front.unmatched == 13
    assert front.coverage is not None and abs(front.coverage - 8 / 21) < 1e-9
    assert rear.link.topic is None and rear.no_source == rear.sampled == 21 and rear.coverage == 0
    (line,) = lines
    assert (
        "yolov8n-coco" in line and "database version 3" in line and "/detector/class_labels" in line
    )


def test_info_shows_perception_per_camera(tmp_path: Path) -> None:
    path = _log(tmp_path)
    res = runner.invoke(app, ["info", str(path)])
    assert res.exit_code == 0, res.output
    out = res.stdout
    assert "perception per camera" in out
    section = out.split("perception per camera")[1].splitlines()
    front = next(ln for ln in section if ln.startswith(FRONT))
    assert "/perception/front/detections" in front and "pattern" in front and "stamp" in front
    assert "8/21 38 %" in front and " 55 " in front
    rear = next(ln for ln in section if ln.startswith(REAR))
    assert "none" in rear and "0/21 0 %" in rear
    assert "yolov8n-coco" in out
    # class id "1" has no name: one warning line, naming the log and what to set
    notes = [ln for ln in res.stderr.splitlines() if "numeric class ids" in ln]
    assert len(notes) == 1 and "drive.mcap" in notes[0] and "labels" in notes[0]


def test_info_json_has_the_plan_and_labels_apply(tmp_path: Path) -> None:
    path = _log(tmp_path)
    labels = tmp_path / "labels.txt"
    labels.write_text("person\nbicycle\n")
    res = runner.invoke(app, ["info", str(path), "--json", "--labels", str(labels)])
    assert res.exit_code == 0, res.output
    (log,) = json.loads(res.stdout)["logs"]
    plan = {c["camera"]: c for c in log["perception_plan"]["cameras"]}
    front = plan[FRONT]
    assert front["perception_topic"] == "/perception/front/detections"
    assert (front["sampled"], front["described"], front["unmatched"]) == (21, 8, 13)
    assert abs(front["lag_ms"] - 55) < 1 and front["match_by"] == "stamp"
    assert not [w for w in front["warnings"] if "numeric class ids" in w]
    assert plan[REAR]["association"] == "none" and plan[REAR]["coverage"] == 0
    assert "numeric class ids" not in res.stderr


def test_scan_names_the_perception_pipeline_and_takes_a_labels_file(tmp_path: Path) -> None:
    """``logscan scan --labels`` names numeric class ids; a logged VisionInfo reaches the run."""
    (tmp_path / "logs").mkdir()
    path = _log(tmp_path / "logs")
    labels = tmp_path / "labels.txt"
    labels.write_text("0 person\n1 stop sign\n")
    out = tmp_path / "run"
    args = ["scan", str(path.parent), "--out", str(out), "--llm", "none", "--json"]
    res = runner.invoke(app, [*args, "--labels", str(labels), "--cache", str(tmp_path / "c.db")])
    assert res.exit_code == 0, res.output
    meta = json.loads((out / "run.json").read_text())
    (line,) = meta["logs"]["drive.mcap"]["vision_info"]
    assert "yolov8n-coco" in line and "database version 3" in line
    assert any("perception pipeline" in n and "yolov8n-coco" in n for n in meta["summary"]["notes"])
    assert "numeric class ids" not in res.output
    import pandas as pd

    frames = pd.read_parquet(out / "results.parquet")
    described = frames[frames["description_state"] == "described"]
    assert len(described) == 8 and described["description"].str.contains("stop sign").all()
    html = next((out / "logs").glob("drive*.html")).read_text()
    assert "yolov8n-coco" in html
