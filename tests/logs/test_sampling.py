"""Sampling on the rate grid: count, spacing, nearest choice, gaps, several cameras."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from logfiles import CAM, T0, times_at, write_mcap_cdr, write_ros2_bag
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from logscan.logs import SampleStats, open_log, sample_frames, select_sample_indices
from logscan.logs.sampling import _stream_select, period_ns
from logscan.logs.typestore import ros2_typestore

MS = 1_000_000


def test_select_sample_indices_count_and_spacing_at_two_hz() -> None:
    times = np.array(times_at(30, 60))
    idx = select_sample_indices(times, 2.0)
    assert len(idx) == 121  # grid 0 .. 60 s inclusive; the last frame (59.97 s) is nearest to 60 s
    assert np.all(np.diff(times[idx]) >= 466 * MS) and np.all(np.diff(times[idx]) <= 534 * MS)
    assert np.all(np.abs((times[idx] - T0) - np.arange(121) * 500 * MS) <= 34 * MS)


def test_select_sample_indices_chooses_nearest_within_half_period() -> None:
    t = np.array([0, 240, 260, 490, 760, 1010, 1249]) * MS + T0
    # grid 0, 500, 1000: windows [-250, 250), [250, 750), [750, 1250)
    assert select_sample_indices(t, 2.0).tolist() == [0, 3, 5]


def test_select_sample_indices_breaks_ties_to_the_earlier_message() -> None:
    t = np.array([0, 400, 600]) * MS
    assert select_sample_indices(t, 2.0).tolist() == [0, 1]


def test_select_sample_indices_invents_nothing_across_gaps() -> None:
    t = np.concatenate([np.arange(0, 1000, 100), np.arange(5000, 6000, 100)]) * MS
    idx = select_sample_indices(t, 2.0)
    assert (t[idx] // MS).tolist() == [0, 500, 900, 5000, 5500, 5900]


def test_select_sample_indices_never_repeats_a_message_when_rate_exceeds_stream() -> None:
    t = np.array(times_at(2, 5))
    idx = select_sample_indices(t, 10.0)
    assert idx.tolist() == list(range(10))


def test_select_sample_indices_handles_unsorted_and_empty_times() -> None:
    t = np.array([1000, 0, 500, 1500]) * MS
    assert select_sample_indices(t, 2.0).tolist() == [1, 2, 0, 3]
    assert select_sample_indices(np.array([], dtype=np.int64)).tolist() == []
    with pytest.raises(ValueError, match="positive"):
        period_ns(0)


def test_select_sample_indices_agrees_with_streaming_selection(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    gaps = rng.integers(1, 120, size=200) * MS
    gaps[50:53] = 2_000 * MS  # a few long gaps
    times = (T0 + np.cumsum(gaps)).tolist()
    bag = write_ros2_bag(tmp_path / "bag", times)
    stats = SampleStats()
    with open_log(bag) as log:
        streamed = [r.log_time_ns for r in _stream_select(log, CAM, period_ns(2.0), stats)]
    arr = np.array(times)
    assert streamed == arr[select_sample_indices(arr, 2.0)].tolist()
    assert stats.gaps >= 1 and stats.empty_slots >= 3


@pytest.mark.parametrize("fmt", ["mcap", "ros2-bag"])
def test_sample_frames_counts_gaps_in_stats(fmt: str, tmp_path: Path) -> None:
    times = times_at(10, 2) + times_at(10, 2, start=T0 + 5_000_000_000)
    path = (
        write_mcap_cdr(tmp_path / "g.mcap", times)
        if fmt == "mcap"
        else write_ros2_bag(tmp_path / "b", times)
    )
    stats = SampleStats()
    with open_log(path) as log:
        frames = list(sample_frames(log, CAM, 2.0, stats=stats))
    assert [(f.t_ns - T0) // MS for f in frames] == [
        0,
        500,
        1000,
        1500,
        1900,
        5000,
        5500,
        6000,
        6500,
        6900,
    ]
    assert (
        stats.gaps == 1 and stats.empty_slots == 5 and stats.sampled == 10 and stats.messages == 40
    )


def _two_camera_mcap(path: Path) -> Path:
    """Front camera at 30 Hz, rear camera at 12 Hz starting 0.3 s later; header stamps lag 40 ms."""
    ts = ros2_typestore()
    typ = "sensor_msgs/msg/CompressedImage"
    Img, Hdr, Time = (
        ts.types[n] for n in (typ, "std_msgs/msg/Header", "builtin_interfaces/msg/Time")
    )
    from logfiles import jpeg

    msgs = [("/cam/front", t, i) for i, t in enumerate(times_at(30, 3))]
    msgs += [("/cam/rear", t, i) for i, t in enumerate(times_at(12, 3, start=T0 + 300 * MS))]
    with open(path, "wb") as fh:
        w = McapWriter(fh, compression=CompressionType.ZSTD, chunk_size=8000)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(typ, "ros2msg", ts.generate_msgdef(typ, ros_version=2)[0].encode())
        chans = {name: w.register_channel(name, "cdr", sid) for name in ("/cam/front", "/cam/rear")}
        for topic, t, i in sorted(msgs, key=lambda m: m[1]):
            stamp = t - 40 * MS
            hdr = Hdr(stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="")
            msg = Img(header=hdr, format="jpeg", data=np.frombuffer(jpeg(i), np.uint8))
            w.add_message(chans[topic], t, bytes(ts.serialize_cdr(msg, typ)), t)
        w.finish()
    return path


def test_sample_frames_several_cameras_at_different_rates(tmp_path: Path) -> None:
    path = _two_camera_mcap(tmp_path / "two.mcap")
    with open_log(path) as log:
        front = list(sample_frames(log, "/cam/front", 2.0))
        rear = list(sample_frames(log, "/cam/rear", 2.0))
        rear_fast = list(sample_frames(log, "/cam/rear", 20.0))
    assert len(front) == 7 and {f.topic for f in front} == {"/cam/front"}
    assert [(f.t_ns - T0) // MS for f in rear] == [300, 800, 1300, 1800, 2300, 2800, 3216]
    assert len(rear_fast) == 36  # every message once, none twice
    assert len({f.digest for f in rear_fast}) == 36


def test_sample_frames_header_time_runs_the_grid_on_stamps(tmp_path: Path) -> None:
    path = _two_camera_mcap(tmp_path / "two.mcap")
    with open_log(path) as log:
        frames = list(sample_frames(log, "/cam/rear", 2.0, time_source="header"))
    assert [(f.stamp_ns - T0) // MS for f in frames if f.stamp_ns] == [
        260,
        760,
        1260,
        1760,
        2260,
        2760,
        3176,
    ]
    assert all(f.t_ns - f.stamp_ns == 40 * MS for f in frames if f.stamp_ns)


@pytest.mark.parametrize("fmt", ["mcap", "ros2-bag"])
def test_sample_frames_decodes_only_the_chosen_messages(
    fmt: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import logscan.logs.sampling as sampling

    times = times_at(30, 4)
    path = (
        write_mcap_cdr(tmp_path / "d.mcap", times)
        if fmt == "mcap"
        else write_ros2_bag(tmp_path / "b", times)
    )
    images: list[int] = []
    real_image = sampling.decode_image
    monkeypatch.setattr(
        sampling, "decode_image", lambda m, t="": images.append(1) or real_image(m, t)
    )
    with open_log(path) as log:
        payloads: list[int] = []
        real_decode = log.decode
        monkeypatch.setattr(
            log, "decode", lambda raw: payloads.append(raw.log_time_ns) or real_decode(raw)
        )
        frames = list(sample_frames(log, CAM, 2.0))
    assert len(frames) == 9 and len(images) == 9
    assert payloads == [f.t_ns for f in frames]


def _reference_choice(times: list[int], rate_hz: float) -> list[int]:
    """The grid rule in plain Python integers (no 64-bit arithmetic at all)."""
    period = round(1e9 / rate_hz)
    order = sorted(range(len(times)), key=lambda i: (times[i], i))
    t0 = times[order[0]]
    best: dict[int, tuple[int, int]] = {}
    for i in order:
        slot = (times[i] - (t0 - period // 2)) // period
        dist = abs(times[i] - (t0 + slot * period))
        if slot not in best or dist < best[slot][0]:
            best[slot] = (dist, i)
    return [best[s][1] for s in sorted(best)]


@pytest.mark.parametrize(
    ("start", "dtype"),
    [
        ((1 << 64) - 20_000_000_000, np.uint64),  # the last 20 s of MCAP's uint64 range
        ((1 << 63) - 10_000_000_000, np.uint64),  # across 2**63 (int64 would wrap)
        (-(1 << 63), np.int64),  # the start of a ROS 2 (int64) range
        ((1 << 63) - 20_000_000_000, np.int64),  # its end
    ],
)
def test_select_sample_indices_is_exact_at_the_ends_of_the_64_bit_range(
    start: int, dtype: type
) -> None:
    rng = np.random.default_rng(7)
    offsets = np.sort(rng.integers(0, 19_999_999_999, size=300)).tolist()
    times = [start + o for o in offsets]
    got = select_sample_indices(np.array(times, dtype=dtype), 2.0)
    assert got.tolist() == _reference_choice(times, 2.0)


def test_select_sample_indices_full_uint64_span_does_not_overflow() -> None:
    times = [0, 1, 10**18, (1 << 63), (1 << 64) - 1]
    assert select_sample_indices(np.array(times, dtype=np.uint64), 1e-9).tolist() == (
        _reference_choice(times, 1e-9)
    )


def test_time_windows_partition_the_one_pass_sample_exactly(tmp_path: Path) -> None:
    """Windows that partition the log yield the one pass's frames, none twice or missing,
    also where a window edge falls on a grid time or between a slot's candidates."""
    rng = np.random.default_rng(3)
    times = sorted(set(t + int(rng.integers(-20, 20)) * 1_000_000 for t in times_at(30.0, 12.0)))
    path = tmp_path / "w.mcap"
    write_mcap_cdr(path, times)
    with open_log(path) as lg:
        whole = [(f.t_ns, f.digest) for f in sample_frames(lg, CAM, 2.0)]
        # an edge on a chosen frame's time, one 1 ns after it, one 1 ns before a chosen
        # frame (after the other candidates of its slot), and the ends
        t3, t10 = whole[3][0], whole[10][0]
        edges = [times[0], t3, t3 + 1, t10 - 1, times[-1] + 1]
        parts = [
            [(f.t_ns, f.digest) for f in sample_frames(lg, CAM, 2.0, window=(a, b))]
            for a, b in itertools.pairwise(edges)
        ]
    assert [x for p in parts for x in p] == whole
    assert len(whole) == 25 and all(parts)
    assert parts[1] == [whole[3]]  # [t, t + 1 ns): exactly the frame chosen at t
    assert parts[3][0] == whole[10]
    with pytest.raises(ValueError, match="indexed"), open_log(path) as lg:
        lg.indexed = False  # type: ignore[misc]
        list(sample_frames(lg, CAM, 2.0, window=(edges[0], edges[1])))


def _damaged_even(path: Path, times: list[int]) -> Path:
    """foxglove JSON MCAP of noise JPEGs, every even one with restart markers spliced into
    its entropy data (libjpeg warns and still returns pixels)."""
    import base64
    import json

    import cv2

    rng = np.random.default_rng(2)
    with open(path, "wb") as fh:
        w = McapWriter(fh, chunk_size=4096, compression=CompressionType.NONE)
        w.start(profile="", library="logscan-tests")
        sid = w.register_schema("foxglove.CompressedImage", "jsonschema", b"{}")
        cid = w.register_channel(CAM, "json", sid)
        for i, t in enumerate(times):
            noise = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
            data = bytearray(cv2.imencode(".jpg", noise)[1].tobytes())
            if i % 2 == 0:
                mid = len(data) // 2
                data[mid : mid + 20] = b"\xff\xd0" * 10
            stamp = {"sec": (t - 7 * MS) // 10**9, "nsec": (t - 7 * MS) % 10**9}
            body = {"timestamp": stamp, "format": "jpeg", "data": base64.b64encode(data).decode()}
            w.add_message(cid, t, json.dumps(body).encode(), t)
        w.finish()
    return path


@pytest.mark.parametrize("mode", ["log", "header", "stream"])
def test_sample_encoded_is_the_frames_sample_as_file_bytes_with_the_same_corrupt_ones(
    mode: str, tmp_path: Path
) -> None:
    from logscan.logs import sample_encoded

    path = _damaged_even(tmp_path / "d.mcap", times_at(10, 3))
    source = "header" if mode == "header" else "log"
    out = []
    for sample in (sample_frames, sample_encoded):
        stats = SampleStats()
        with open_log(path) as lg:
            if mode == "stream":
                lg.indexed = False  # type: ignore[misc]
            got = list(sample(lg, CAM, 2.0, source, stats))  # type: ignore[operator]
        out.append((got, stats))
    (frames, fst), (encoded, est) = out
    assert [(e.t_ns, e.digest, e.stamp_ns) for e in encoded] == [
        (f.t_ns, f.digest, f.stamp_ns) for f in frames
    ]
    assert [e.data for e in encoded] == [f.encoded for f in frames]
    assert {e.format for e in encoded} == {"jpeg"}
    assert est.corrupt == fst.corrupt and est.sampled == fst.sampled
    assert (len(est.corrupt), len(frames)) == (3, 4)  # both kinds of frame were met


def test_sample_encoded_writes_a_raw_camera_as_png_of_the_same_pixels(tmp_path: Path) -> None:
    import cv2
    from logfiles import write_mcap_json

    from logscan.logs import sample_encoded

    path = write_mcap_json(tmp_path / "raw.mcap", times_at(10, 2), raw=True)
    with open_log(path) as lg:
        topic = lg.info.topics_with_role("camera")[0].name
        frames = list(sample_frames(lg, topic, 2.0))
        encoded = list(sample_encoded(lg, topic, 2.0))
    assert len(encoded) == len(frames) == 5
    for f, e in zip(frames, encoded, strict=True):
        assert e.format == "png"
        back = cv2.imdecode(np.frombuffer(e.data, np.uint8), cv2.IMREAD_COLOR)
        assert np.array_equal(back[:, :, ::-1], f.image)
