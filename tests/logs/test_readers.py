"""Reader contract, parametrised over every format logscan reads."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from logfiles import (
    CAM,
    EXPECTED_FORMAT,
    RAW_CAM,
    T0,
    TASK,
    level,
    make_log,
    times_at,
    write_ros1_bag,
)

from logscan.errors import LogReadError
from logscan.logs import LogReader, SampleStats, open_log, sample_frames


def test_reader_info_reports_format_topics_counts_and_roles(kind: str, tmp_path: Path) -> None:
    path = make_log(kind, tmp_path, times_at(30, 2))
    with open_log(path) as log:
        assert isinstance(log, LogReader)
        assert log.indexed  # ROS 2 MCAP storage too: logscan's own MCAP reader, not rosbags
        info = log.info
    assert info.format == EXPECTED_FORMAT[kind]
    topics = {t.name: t for t in info.topics}
    assert set(topics) == {CAM, TASK}
    cam = topics[CAM]
    assert cam.role == "camera" and topics[TASK].role == "task"
    assert cam.count == 60
    assert cam.start_ns == T0 and cam.end_ns == T0 + round(59 * 1e9 / 30)
    assert cam.rate_hz == pytest.approx(30.0, rel=1e-6)
    assert info.start_ns == T0 and info.duration_s == pytest.approx(59 / 30)
    assert info.warnings == ()


def test_reader_messages_decode_with_attribute_access(kind: str, tmp_path: Path) -> None:
    path = make_log(kind, tmp_path, times_at(30, 1))
    with open_log(path) as log:
        msgs = list(log.messages([TASK]))
        cams = list(log.messages([CAM], start_ns=T0 + 100_000_000, end_ns=T0 + 200_000_000))
    assert len(msgs) == 1
    text = getattr(msgs[0].data, "data", None) or getattr(msgs[0].data, "message", None)
    assert isinstance(text, str) and text
    # inclusive window: frames at 100.0, 133.3, 166.7 and 200.0 ms
    assert [m.log_time_ns - T0 for m in cams] == [
        100_000_000,
        133_333_333,
        166_666_667,
        200_000_000,
    ]
    assert all(m.topic == CAM for m in cams)


def test_reader_raw_messages_carry_schema_and_encoding(kind: str, tmp_path: Path) -> None:
    path = make_log(kind, tmp_path, times_at(30, 1))
    with open_log(path) as log:
        raws = list(log.raw_messages())
    assert len(raws) == 31
    assert [r.log_time_ns for r in raws] == sorted(r.log_time_ns for r in raws)
    cam = next(r for r in raws if r.topic == CAM)
    assert cam.data and cam.message_encoding in ("cdr", "ros1", "protobuf", "json")
    assert cam.schema_name.endswith("CompressedImage") and cam.schema_encoding
    if cam.message_encoding != "json":
        assert cam.schema_data


def test_reader_samples_two_hz_with_decoded_images(kind: str, tmp_path: Path) -> None:
    path = make_log(kind, tmp_path, times_at(30, 3))
    stats = SampleStats()
    with open_log(path) as log:
        frames = list(sample_frames(log, CAM, 2.0, stats=stats))
    assert [f.t_ns - T0 for f in frames] == [
        0,
        500_000_000,
        1_000_000_000,
        1_500_000_000,
        2_000_000_000,
        2_500_000_000,
        2_966_666_667,
    ]
    for f, i in zip(frames, [0, 15, 30, 45, 60, 75, 89], strict=True):
        assert f.image.dtype == np.uint8 and f.image.shape == (24, 32, 3)
        assert abs(int(f.image.mean()) - level(i)) <= 2
        assert f.encoded is not None and f.encoded[:2] == b"\xff\xd8" and f.encoded_format == "jpeg"
        assert f.stamp_ns == f.t_ns and len(f.digest) == 64
    assert stats.sampled == 7 and stats.messages == 90 and stats.skipped == 0 and stats.gaps == 0


def test_reader_samples_raw_images_on_header_time(kind: str, tmp_path: Path) -> None:
    path = make_log(kind, tmp_path, times_at(10, 2), raw=True)
    with open_log(path) as log:
        frames = list(sample_frames(log, RAW_CAM, 1.0, time_source="header"))
    assert [f.stamp_ns - T0 for f in frames if f.stamp_ns is not None] == [
        0,
        1_000_000_000,
        1_900_000_000,
    ]
    assert frames[1].encoded is None
    assert np.array_equal(frames[1].image, np.full((24, 32, 3), level(10), np.uint8))


def test_reader_init_is_lazy_and_open_fails_clearly(kind: str, tmp_path: Path) -> None:
    path = make_log(kind, tmp_path, times_at(30, 1))
    reader = open_log(path)
    with pytest.raises(LogReadError, match="not open"):
        _ = reader.info if kind.startswith("mcap") else reader.message_times(CAM)
    with reader:
        assert len(reader.message_times(CAM)) == 30
    with pytest.raises(LogReadError, match="no such file"):
        open_log(tmp_path / "missing.mcap")


@pytest.mark.parametrize("compression", [None, "bz2", "lz4"])
def test_ros1_bag_unsorted_chunks_sample_in_time_order(
    compression: str | None, tmp_path: Path
) -> None:
    from logfiles import write_ros1_bag

    times = times_at(30, 2)
    shuffled = times[30:] + times[:30]  # second second written first: chunks out of time order
    path = write_ros1_bag(
        tmp_path / "u.bag", shuffled, compression=compression, chunk_threshold=2048
    )
    with open_log(path) as log:
        assert log.indexed
        assert log.message_times(CAM).tolist() == times
        frames = list(sample_frames(log, CAM, 2.0))
        raws = [r.log_time_ns for r in log.raw_messages([CAM])]
    assert raws == times
    assert [f.t_ns for f in frames] == [times[i] for i in (0, 15, 30, 45, 59)]
    # frame i of the shuffled write carries level(position written), so check by digest order instead
    assert len({f.digest for f in frames}) == 5


def _bag_chunks(blob: bytes) -> list[tuple[int, int, int]]:
    """``(header start, data start, data length)`` of each chunk record (op 5) of a ROS 1 bag."""
    pos, out = blob.index(b"\n") + 1, []
    while pos + 4 <= len(blob):
        (hlen,) = struct.unpack_from("<I", blob, pos)
        header = blob[pos + 4 : pos + 4 + hlen]
        (dlen,) = struct.unpack_from("<I", blob, pos + 4 + hlen)
        if b"op=\x05" in header:
            out.append((pos, pos + 8 + hlen, dlen))
        pos += 8 + hlen + dlen
    return out


@pytest.mark.parametrize("compression", [None, "lz4", "bz2"])
def test_ros1_damaged_chunk_frames_are_counted_not_raised(
    compression: str | None, tmp_path: Path
) -> None:
    path = write_ros1_bag(tmp_path / "d.bag", times_at(10, 3), False, compression, 2048)
    blob = bytearray(path.read_bytes())
    _, data, n = _bag_chunks(bytes(blob))[2]
    if compression is None:  # the first record's header length: 4 GiB
        struct.pack_into("<I", blob, data, 0xFFFFFFF0)
    else:
        blob[data + 16 : data + n] = b"\x5a" * (n - 16)
    path.write_bytes(bytes(blob))
    stats = SampleStats()
    with open_log(path) as log:
        assert log.indexed
        frames = list(sample_frames(log, CAM, 2.0, stats=stats))
    assert stats.skipped >= 1 and len(frames) + stats.skipped == 7
    assert all("d.bag" in text and "\n" not in text for _, text in stats.corrupt)
