"""Discovery: which paths are logs, and that every format reaches its reader."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from logfiles import CAM, times_at, write_db3, write_mcap_ros2, write_ros1_bag, write_ros2_bag

from logscan.errors import LogReadError
from logscan.logs import FORMATS, find_logs, open_log, topic_role
from logscan.logs.export import read_infos


def test_find_logs_walks_tree_and_keeps_bag_folders_whole(tmp_path: Path) -> None:
    (tmp_path / "a" / "b").mkdir(parents=True)
    write_mcap_ros2(tmp_path / "a" / "one.mcap", times_at(5, 1))
    write_ros1_bag(tmp_path / "a" / "b" / "two.bag", times_at(5, 1))
    write_ros2_bag(tmp_path / "a" / "bag3", times_at(5, 1))
    write_ros2_bag(tmp_path / "mcapbag", times_at(5, 1), storage="mcap")
    write_db3(tmp_path / "bare.db3", times_at(5, 1))
    (tmp_path / ".hidden.mcap").write_bytes(b"")
    (tmp_path / "notes.txt").write_text("x")
    found = [p.relative_to(tmp_path).as_posix() for p in find_logs(tmp_path)]
    assert found == ["a/b/two.bag", "a/bag3", "a/one.mcap", "bare.db3", "mcapbag"]
    assert find_logs(tmp_path / "a" / "bag3") == [tmp_path / "a" / "bag3"]
    with pytest.raises(LogReadError, match="no such file"):
        find_logs(tmp_path / "nope")


def test_split_ros2_bag_reads_as_one_log(tmp_path: Path) -> None:
    first, second = times_at(10, 1), times_at(10, 1, start=times_at(10, 2)[10])
    write_ros2_bag(tmp_path / "p1", first)
    write_ros2_bag(tmp_path / "p2", second)
    split = tmp_path / "split"
    split.mkdir()
    (tmp_path / "p1" / "p1.db3").rename(split / "split_0.db3")
    (tmp_path / "p2" / "p2.db3").rename(split / "split_1.db3")
    meta = yaml.safe_load((tmp_path / "p1" / "metadata.yaml").read_text())
    m2 = yaml.safe_load((tmp_path / "p2" / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    info2 = m2["rosbag2_bagfile_information"]
    info["relative_file_paths"] = ["split_0.db3", "split_1.db3"]
    info["files"] = [
        dict(info["files"][0], path="split_0.db3"),
        dict(info2["files"][0], path="split_1.db3"),
    ]
    info["message_count"] += info2["message_count"]
    info["duration"]["nanoseconds"] = second[-1] - first[0]
    for t, t2 in zip(
        info["topics_with_message_count"], info2["topics_with_message_count"], strict=True
    ):
        t["message_count"] += t2["message_count"]
    (split / "metadata.yaml").write_text(yaml.safe_dump(meta))
    assert find_logs(tmp_path / "split") == [split]
    with open_log(split) as log:
        cam = next(t for t in log.info.topics if t.name == CAM)
        assert log.info.format == "ros2-bag" and cam.count == 20
        assert log.message_times(CAM).tolist() == first + second


def test_open_log_dispatches_by_registry_and_rejects_unknown(tmp_path: Path) -> None:
    assert set(FORMATS) == {".mcap", ".bag", ".db3", "dir"}
    (tmp_path / "x.txt").write_text("x")
    with pytest.raises(LogReadError, match=r"x\.txt.*unknown log format"):
        open_log(tmp_path / "x.txt")
    (tmp_path / "plain").mkdir()
    with pytest.raises(LogReadError, match=r"metadata\.yaml"):
        open_log(tmp_path / "plain")


@pytest.mark.parametrize("name", ["junk.bag", "junk.db3", "empty.bag", "empty.db3"])
def test_open_log_fails_clearly_on_non_logs_with_log_suffix(name: str, tmp_path: Path) -> None:
    path = tmp_path / name
    path.write_bytes(b"" if name.startswith("empty") else b"this is not a robot log at all\n" * 10)
    with pytest.raises(
        LogReadError, match=rf"{name.replace('.', '[.]')}.*(empty file|not a readable)"
    ) as exc:
        open_log(path).open()
    assert "\n" not in str(exc.value)


def test_read_infos_reports_broken_files_and_goes_on(tmp_path: Path) -> None:
    write_mcap_ros2(tmp_path / "good.mcap", times_at(5, 1))
    (tmp_path / "bad.mcap").write_bytes(b"\x00" * 100)
    (tmp_path / "zero.bag").write_bytes(b"")
    results = {r.path.name: r for r in read_infos(tmp_path)}
    assert results["good.mcap"].info is not None and results["good.mcap"].error is None
    assert "bad.mcap" in str(results["bad.mcap"].error) and "not an MCAP" in str(
        results["bad.mcap"].error
    )
    assert "zero.bag" in str(results["zero.bag"].error) and "empty" in str(
        results["zero.bag"].error
    )


@pytest.mark.parametrize(
    ("topic", "msgtype", "role"),
    [
        ("/camera/front/image/compressed", "sensor_msgs/msg/CompressedImage", "camera"),
        ("/camera/front/image_raw", "sensor_msgs/Image", "camera"),
        ("/cam", "foxglove.RawImage", "camera"),
        ("/perception/detections", "vision_msgs/msg/Detection2DArray", "perception"),
        ("/perception/objects", "std_msgs/msg/String", "perception"),
        ("/perception/noisy/objects", "std_msgs/msg/String", "perception"),
        ("/annotations", "foxglove.ImageAnnotations", "perception"),
        ("/task", "std_msgs/msg/String", "task"),
        ("/scene/objects", "std_msgs/msg/String", "scene"),
        ("/groundtruth/anomaly", "std_msgs/msg/String", "groundtruth"),
        ("/episode/outcome", "std_msgs/msg/String", "outcome"),
        ("/vehicle/speed", "std_msgs/msg/Float32", "other"),
    ],
)
def test_topic_role_follows_architecture_conventions(topic: str, msgtype: str, role: str) -> None:
    assert topic_role(topic, msgtype) == role


def test_logs_package_all_matches_its_exports() -> None:
    import logscan.logs as pkg

    assert len(set(pkg.__all__)) == len(pkg.__all__)  # order: ruff RUF022 (isort-style)
    assert all(hasattr(pkg, name) for name in pkg.__all__)
    helpers = ("annotations", "lazy_getattr", "TYPE_CHECKING")  # of the lazy loader
    public = {n for n in vars(pkg) if not n.startswith("_") and n not in helpers}
    submodules = {
        "annexb",
        "bag1",
        "bag_mcap",
        "base",
        "bag_reader",
        "cdr_image",
        "clip",
        "discover",
        "export",
        "formats",
        "grid",
        "images",
        "mcap_index",
        "mcap_reader",
        "mcap_records",
        "policy",
        "sampling",
        "split",
        "typestore",
        "video",
        "video_codecs",
        "video_stream",
    }
    assert public - submodules <= set(pkg.__all__)  # names load on first use (lazy)


def test_split_db3_files_without_metadata_read_as_one_log_with_a_warning(tmp_path: Path) -> None:
    first, second = times_at(10, 1), times_at(10, 1, start=times_at(10, 2)[10])
    run = tmp_path / "run"
    run.mkdir()
    write_db3(run / "run_1.db3", second)
    write_db3(run / "run_0.db3", first)
    assert find_logs(tmp_path) == [run]
    with open_log(run) as log:
        (warning,) = log.info.warnings
        cam = next(t for t in log.info.topics if t.name == CAM)
        assert cam.count == 20 and log.message_times(CAM).tolist() == first + second
    assert "no metadata.yaml" in warning and "2 split files" in warning


def test_sqlite_bag_read_short_of_its_metadata_count_is_a_warning(tmp_path: Path) -> None:
    bag = write_ros2_bag(tmp_path / "bag", times_at(10, 1))
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]:
        t["message_count"] += 5
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    with open_log(bag) as log:
        warnings = log.info.warnings
    assert len(warnings) == 2 and all("metadata.yaml says" in w for w in warnings)
    assert any(f"on {CAM!r}, read 10" in w for w in warnings)
