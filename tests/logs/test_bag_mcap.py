"""ROS 2 bag folders with MCAP storage, written the way rosbag2 writes them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from logfiles import CAM, T0, TASK, level, times_at
from ros2bags import SERVICE_EVENT_TYPE, SERVICE_TOPIC, write_rosbag2_mcap

from logscan.errors import LogReadError
from logscan.logs import SampleStats, find_logs, open_log, sample_frames
from logscan.logs.bag_mcap import McapBag, read_metadata


def _claimed(folder: Path) -> dict[str, int]:
    return read_metadata(folder).topic_counts


@pytest.mark.parametrize("definitions", [True, False], ids=["stored-defs", "no-defs"])
@pytest.mark.parametrize("splits", [1, 3])
def test_rosbag2_mcap_folder_reads_every_message_through_the_index(
    tmp_path: Path, definitions: bool, splits: int
) -> None:
    times = times_at(10, 3)
    bag = write_rosbag2_mcap(tmp_path / "talker", times, splits=splits, definitions=definitions)
    assert len(list(bag.glob("*.mcap"))) == splits
    assert find_logs(tmp_path) == [bag]
    with open_log(bag) as log:
        assert isinstance(log, McapBag) and log.indexed
        info = log.info
        assert info.format == "ros2-bag" and info.warnings == ()
        counts = {t.name: t.count for t in info.topics}
        assert counts == _claimed(bag) == {CAM: 30, TASK: 1}
        cam = next(t for t in info.topics if t.name == CAM)
        assert cam.msgtype == "sensor_msgs/msg/CompressedImage" and cam.role == "camera"
        assert log.message_times(CAM).tolist() == times
        stats = SampleStats()
        frames = list(sample_frames(log, CAM, 2.0, stats=stats))
        task = [m.data.data for m in log.messages([TASK])]
    assert [f.t_ns - T0 for f in frames] == [k * 500_000_000 for k in range(6)] + [2_900_000_000]
    for f, i in zip(frames, [0, 5, 10, 15, 20, 25, 29], strict=True):
        assert abs(int(f.image.mean()) - level(i)) <= 2
    assert stats.skipped == 0 and task == ["put the purple blocks in a green bowl"]


def test_rosbag2_mcap_service_event_topic_rosbags_cannot_parse_is_read(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    bag = write_rosbag2_mcap(tmp_path / "rewriter_a", times_at(10, 1), service_events=10)
    with pytest.raises(Exception, match=r"(?i)pars"), AnyReader([bag]) as reader:
        list(reader.messages())  # the reason logscan does not read these bags through rosbags
    with open_log(bag) as log:
        counts = {t.name: t.count for t in log.info.topics}
        svc = next(t for t in log.info.topics if t.name == SERVICE_TOPIC)
        assert log.info.warnings == ()
        frames = list(sample_frames(log, CAM))
    assert counts == {CAM: 10, TASK: 1, SERVICE_TOPIC: 10} == _claimed(bag)
    assert svc.msgtype == SERVICE_EVENT_TYPE and len(frames) == 3


def test_rosbag2_mcap_metadata_count_mismatch_is_a_warning(tmp_path: Path) -> None:
    bag = write_rosbag2_mcap(tmp_path / "convert_a", times_at(10, 2))
    doc = yaml.safe_load((bag / "metadata.yaml").read_text())
    for t in doc["rosbag2_bagfile_information"]["topics_with_message_count"]:
        if t["topic_metadata"]["name"] == CAM:
            t["message_count"] = 150
    (bag / "metadata.yaml").write_text(yaml.safe_dump(doc))
    with open_log(bag) as log:
        (warning,) = log.info.warnings
        assert next(t.count for t in log.info.topics if t.name == CAM) == 20
    assert "convert_a" in warning and "says 150 messages on" in warning and "read 20" in warning


def test_rosbag2_mcap_missing_part_is_a_warning_and_the_rest_is_read(tmp_path: Path) -> None:
    bag = write_rosbag2_mcap(tmp_path / "bag", times_at(10, 3), splits=3)
    (bag / "bag_1.mcap").unlink()
    with open_log(bag) as log:
        warnings = log.info.warnings
        n = next(t.count for t in log.info.topics if t.name == CAM)
    assert 0 < n < 30
    assert any("bag_1.mcap" in w and "missing" in w for w in warnings)
    assert any("metadata.yaml says 30 messages" in w for w in warnings)
    (bag / "bag_0.mcap").unlink()
    (bag / "bag_2.mcap").unlink()
    with pytest.raises(LogReadError, match=r"'.*bag': no readable bag file"):
        open_log(bag).open()


def test_split_mcap_files_without_metadata_are_one_log_in_start_time_order(
    tmp_path: Path,
) -> None:
    times = times_at(10, 3)
    bag = write_rosbag2_mcap(tmp_path / "run", times, splits=3, metadata=False)
    # rosbag2's numbering is lost: the file named _0 holds the last third
    (bag / "run_0.mcap").rename(bag / "tmp.mcap")
    (bag / "run_2.mcap").rename(bag / "run_0.mcap")
    (bag / "tmp.mcap").rename(bag / "run_2.mcap")
    assert find_logs(tmp_path) == [bag]  # one log, not three
    with open_log(bag) as log:
        (warning,) = log.info.warnings
        assert log.message_times(CAM).tolist() == times
        got = [r.log_time_ns for r in log.raw_messages([CAM])]
        frames = list(sample_frames(log, CAM))
    assert "no metadata.yaml" in warning and "3 split files" in warning and "run" in warning
    assert got == times and len(frames) == 7


def test_split_files_beside_other_logs_are_not_merged(tmp_path: Path) -> None:
    bag = write_rosbag2_mcap(tmp_path / "run", times_at(10, 2), splits=2, metadata=False)
    write_rosbag2_mcap(tmp_path / "other", times_at(10, 1), metadata=False)
    (tmp_path / "other" / "other_0.mcap").rename(bag / "strange_object_01.mcap")
    found = [p.relative_to(tmp_path).as_posix() for p in find_logs(tmp_path)]
    assert found == ["run/run_0.mcap", "run/run_1.mcap", "run/strange_object_01.mcap"]


def test_unreadable_metadata_falls_back_to_the_mcap_files_with_a_warning(tmp_path: Path) -> None:
    bag = write_rosbag2_mcap(tmp_path / "bag", times_at(10, 2), splits=2)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    with open_log(bag) as log:
        (warning,) = log.info.warnings
        assert next(t.count for t in log.info.topics if t.name == CAM) == 20
    assert "unreadable metadata.yaml" in warning and "2 split files" in warning


def test_rosbag2_mcap_times_are_uint64_and_fetch_crosses_parts(tmp_path: Path) -> None:
    bag = write_rosbag2_mcap(tmp_path / "bag", times_at(10, 2), splits=2)
    with open_log(bag) as log:
        times = log.message_times(CAM)
        got = [(i, m.log_time_ns) for i, m in log.fetch(CAM, [19, 0, 10, 9])]
    assert times.dtype == np.uint64
    assert got == [(i, int(times[i])) for i in (0, 9, 10, 19)]


def test_rosbag2_mcap_metadata_cannot_point_outside_the_folder(tmp_path: Path) -> None:
    bag = write_rosbag2_mcap(tmp_path / "bag", times_at(10, 1))
    elsewhere = write_rosbag2_mcap(tmp_path / "other", times_at(10, 1)) / "other_0.mcap"
    doc = yaml.safe_load((bag / "metadata.yaml").read_text())
    doc["rosbag2_bagfile_information"]["relative_file_paths"] += [
        "../other/other_0.mcap",
        str(elsewhere),
    ]
    (bag / "metadata.yaml").write_text(yaml.safe_dump(doc))
    with open_log(bag) as log:
        outside = [w for w in log.info.warnings if "outside the bag folder" in w]
        assert next(t.count for t in log.info.topics if t.name == CAM) == 10
    assert len(outside) == 2
