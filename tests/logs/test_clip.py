"""write_clip: an MCAP of every topic in a window, readable by mcap and rosbags."""

from __future__ import annotations

from pathlib import Path

import pytest
from logfiles import CAM, T0, TASK, make_log, times_at
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as PbFactory
from mcap_ros1.decoder import DecoderFactory as Ros1Factory
from mcap_ros2.decoder import DecoderFactory as Ros2Factory
from rosbags.highlevel import AnyReader

from logscan.errors import LogReadError
from logscan.logs import open_log, write_clip

MS = 1_000_000
ROS2_SOURCES = {"mcap-ros2", "ros2-bag", "ros2-bag-mcap", "ros2-db3"}


def test_write_clip_keeps_every_topic_in_window_and_nothing_else(kind: str, tmp_path: Path) -> None:
    src = make_log(kind, tmp_path, times_at(30, 2))
    dst = tmp_path / "out" / "clip.mcap"
    start, end = T0, T0 + 500 * MS
    n = write_clip(src, dst, start, end)
    with open_log(src) as log:
        expected = [(r.topic, r.log_time_ns, r.data) for r in log.raw_messages(None, start, end)]
    assert n == len(expected) == 17  # 16 camera frames (0 .. 500 ms inclusive) + the task
    with open(dst, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[Ros2Factory(), Ros1Factory(), PbFactory()])
        got = []
        for _schema, channel, message, decoded in (
            reader.iter_decoded_messages()
            if kind != "mcap-json"
            else ((None, c, m, None) for s, c, m in reader.iter_messages())
        ):
            got.append((channel.topic, message.log_time, message.data))
            if decoded is not None and channel.topic == CAM:
                assert bytes(decoded.data)[:2] == b"\xff\xd8"
    assert got == expected
    assert {t for t, _, _ in got} == {CAM, TASK}
    assert all(start <= t <= end for _, t, _ in got)
    with open_log(dst) as clip:
        assert {t.name: t.count for t in clip.info.topics} == {CAM: 16, TASK: 1}
        assert clip.info.format == (
            "mcap-ros2" if kind in ROS2_SOURCES else "mcap-ros1" if "ros1" in kind else kind
        )


@pytest.mark.parametrize("kind", sorted(ROS2_SOURCES))
def test_write_clip_of_ros2_sources_opens_with_rosbags(kind: str, tmp_path: Path) -> None:
    src = make_log(kind, tmp_path, times_at(30, 2))
    dst = tmp_path / "clip.mcap"
    write_clip(src, dst, T0 + 1000 * MS, T0 + 1500 * MS)
    with AnyReader([dst]) as reader:
        topics = {c.topic for c in reader.connections}
        msgs = [(c.topic, t, reader.deserialize(d, c.msgtype)) for c, t, d in reader.messages()]
    assert topics == {CAM}  # the task message lies outside this window
    assert len(msgs) == 16 and all(T0 + 1000 * MS <= t <= T0 + 1500 * MS for _, t, _ in msgs)
    assert msgs[0][2].format == "jpeg" and msgs[0][2].header.stamp.sec == (T0 + 1000 * MS) // 10**9


def test_write_clip_rejects_reversed_window_and_leaves_no_file(tmp_path: Path) -> None:
    src = make_log("mcap-ros2", tmp_path, times_at(30, 1))
    with pytest.raises(LogReadError, match=r"ends .* before it starts"):
        write_clip(src, tmp_path / "c.mcap", T0 + 10, T0)
    assert not (tmp_path / "c.mcap").exists()
