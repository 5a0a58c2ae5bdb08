"""Video cameras (issue 32): every container and message type decodes as a whole-stream
decode does, on the image cameras' grid, reading only what the samples need; damage is
counted in one line, never raised.

Streams are encoded at test time with PyAV (libx264 / libx265, 64x48) and written with
the real writers (``videofiles.py``).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from videofiles import KINDS, VCAM, encode, reference, write_video_log

from logscan.coverage import corrupt_warning
from logscan.logs import open_log, sample_encoded, sample_frames, select_sample_indices
from logscan.logs.export import corrupt_summary, export_frames
from logscan.logs.sampling import SampleStats
from logscan.logs.video import codec_of, names_video, video_topic

T0 = 1_700_000_000_000_000_000


def _times(n: int, fps: float = 30.0, start: int = T0) -> list[int]:
    return [start + round(k * 1e9 / fps) for k in range(n)]


def _floor(sel: np.ndarray, keys: list[int]) -> int:
    """Packets a decoder must decode for the chosen positions: from each chosen frame's
    keyframe to the last chosen frame of that GOP."""
    last: dict[int, int] = {}
    for s in sel:
        k = max(k for k in keys if k <= s)
        last[k] = max(last.get(k, k), int(s))
    return sum(e - k + 1 for k, e in last.items())


@pytest.fixture(scope="module")
def stream() -> list[tuple[bytes, bool]]:
    return encode(120, gop=20)


@pytest.mark.parametrize("kind", KINDS)
def test_video_frames_equal_a_whole_stream_decode(
    kind: str, stream: list[tuple[bytes, bool]], tmp_path: Path
) -> None:
    times = _times(len(stream))
    path = write_video_log(kind, tmp_path, stream, times)
    ref = reference([p for p, _ in stream])
    sel = select_sample_indices(np.array(times), 2.0)
    st = SampleStats()
    with open_log(path) as lg:
        assert [t.name for t in lg.info.topics_with_role("camera")] == [VCAM]
        frames = list(sample_frames(lg, VCAM, 2.0, stats=st))
    assert [f.t_ns for f in frames] == [times[i] for i in sel]  # the image cameras' grid
    for f, i in zip(frames, sel, strict=True):
        assert np.array_equal(f.image, ref[i]), (kind, i)
        assert f.encoded_format == "h264" and f.stamp_ns == times[i]
    assert st.corrupt == [] and st.sampled == len(sel)
    keys = [i for i, (_, k) in enumerate(stream) if k]
    assert st.packets_decoded == _floor(sel, keys)
    assert len({f.digest for f in frames}) == len(frames)


@pytest.mark.parametrize("kind", ["fox-protobuf", "ffmpeg-mcap", "fox-ros2-bag"])
def test_h265_frames_equal_a_whole_stream_decode(kind: str, tmp_path: Path) -> None:
    stream = encode(60, gop=15, codec="libx265")
    times = _times(len(stream))
    path = write_video_log(kind, tmp_path, stream, times, fmt="h265")
    ref = reference([p for p, _ in stream], "hevc")
    sel = select_sample_indices(np.array(times), 2.0)
    with open_log(path) as lg:
        frames = list(sample_frames(lg, VCAM, 2.0))
    assert [f.t_ns for f in frames] == [times[i] for i in sel]
    assert all(np.array_equal(f.image, ref[i]) for f, i in zip(frames, sel, strict=True))


@pytest.mark.parametrize("gop", [30, 60])
def test_decodes_only_from_the_keyframe_to_the_last_sample_of_each_gop(
    gop: int, tmp_path: Path
) -> None:
    stream = encode(300, gop=gop)
    times = _times(len(stream))
    path = write_video_log("fox-ros2-mcap", tmp_path, stream, times)
    sel = select_sample_indices(np.array(times), 2.0)
    st = SampleStats()
    with open_log(path) as lg:
        frames = list(sample_frames(lg, VCAM, 2.0, stats=st))
    keys = [i for i, (_, k) in enumerate(stream) if k]
    assert len(frames) == len(sel)
    assert st.packets_decoded == _floor(sel, keys)
    # once the first two keyframes give the GOP length, each read starts at a keyframe
    assert st.packets_decoded <= st.packets_read <= st.packets_decoded + 8


def test_a_window_and_header_time_use_the_same_frames(
    stream: list[tuple[bytes, bool]], tmp_path: Path
) -> None:
    times = _times(len(stream))
    path = write_video_log("fox-ros2-mcap", tmp_path, stream, times)
    with open_log(path) as lg:
        whole = list(sample_frames(lg, VCAM, 2.0))
        mid = times[60]
        parts = [*sample_frames(lg, VCAM, 2.0, window=(0, mid)), *sample_frames(lg, VCAM, 2.0, window=(mid, 1 << 63))]  # fmt: skip
        header = list(sample_frames(lg, VCAM, 2.0, time_source="header"))
    assert [f.digest for f in parts] == [f.digest for f in whole]
    assert [f.t_ns for f in header] == [f.t_ns for f in whole]
    assert all(np.array_equal(a.image, b.image) for a, b in zip(header, whole, strict=True))


def test_an_unindexed_log_decodes_in_one_pass(
    stream: list[tuple[bytes, bool]], tmp_path: Path
) -> None:
    times = _times(len(stream))
    path = write_video_log("fox-ros2-mcap", tmp_path, stream, times)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) - 200])  # no summary: the reader scans linearly
    ref = reference([p for p, _ in stream])
    with open_log(path) as lg:
        whole = list(sample_frames(lg, VCAM, 2.0))
    with open_log(cut) as lg:
        frames = list(sample_frames(lg, VCAM, 2.0))
    n = min(len(whole), len(frames))
    assert n >= len(whole) - 1
    assert [f.digest for f in frames[:n]] == [f.digest for f in whole[:n]]
    sel = select_sample_indices(np.array(times), 2.0)
    assert all(np.array_equal(f.image, ref[i]) for f, i in zip(frames, sel, strict=False))


def test_sample_encoded_gives_jpeg_bytes_of_the_decoded_frame(
    stream: list[tuple[bytes, bool]], tmp_path: Path
) -> None:
    times = _times(len(stream))
    path = write_video_log("ffmpeg-mcap", tmp_path, stream, times)
    with open_log(path) as lg:
        frames = list(sample_frames(lg, VCAM, 2.0))
        files = list(sample_encoded(lg, VCAM, 2.0))
    assert [f.t_ns for f in files] == [f.t_ns for f in frames]
    for f, e in zip(frames, files, strict=True):
        assert e.format == "jpeg" and e.data[:2] == b"\xff\xd8" and e.digest == f.digest
        rgb = cv2.cvtColor(cv2.imdecode(np.frombuffer(e.data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)  # fmt: skip
        assert np.abs(rgb.astype(int) - f.image.astype(int)).mean() < 4


def _damaged(tmp_path: Path, name: str, stream: list[tuple[bytes, bool]], how: str) -> Path:
    pk = list(stream)
    times = _times(len(pk))
    if how == "cut":  # the recording starts mid-GOP
        pk, times = pk[7:], times[7:]
    elif how == "drop":  # a reference frame of the second GOP is lost
        del pk[23], times[23]
    elif how == "corrupt":  # a packet's slice data is scrambled
        data = bytearray(pk[23][0])
        for j in range(6, len(data)):
            data[j] ^= 0x5A
        pk[23] = (bytes(data), False)
    d = tmp_path / name
    d.mkdir()
    return write_video_log("fox-ros2-mcap", d, pk, times)


@pytest.mark.parametrize(
    ("how", "first", "count"),
    [("cut", "no keyframe yet", 1), ("drop", "reference frame(s) lost", 1), ("corrupt", "packet at", 1)],
)  # fmt: skip
def test_damage_is_counted_in_one_line_never_raised(
    how: str, first: str, count: int, stream: list[tuple[bytes, bool]], tmp_path: Path
) -> None:
    path = _damaged(tmp_path, how, stream, how)
    st = SampleStats()
    with open_log(path) as lg:
        frames = list(sample_frames(lg, VCAM, 2.0, stats=st))
        n_sel = len(select_sample_indices(lg.message_times(VCAM), 2.0))
    assert len(st.corrupt) == count, st.corrupt
    assert first in st.corrupt[0][1] and str(path) in st.corrupt[0][1]
    assert len(frames) == n_sel - count  # the later GOPs decode
    line = corrupt_warning("drive/x", VCAM, st.corrupt)
    assert line is not None and "\n" not in line and first in line
    summary = corrupt_summary(path, [st])
    assert summary is not None and "\n" not in summary


def test_a_batch_with_damaged_video_logs_exports_every_log(
    stream: list[tuple[bytes, bool]], tmp_path: Path
) -> None:
    logs = [_damaged(tmp_path, h, stream, h) for h in ("cut", "drop", "corrupt", "good")]
    lines = []
    for k, path in enumerate(logs):
        res = export_frames(path, tmp_path / f"out{k}")
        assert res.errors == [] and res.files >= 7
        lines.append(corrupt_summary(path, res.stats))
    assert [x is not None for x in lines] == [True, True, True, False]


def test_unsupported_codec_is_one_line_and_unobserved(tmp_path: Path) -> None:
    stream = encode(30, gop=10)
    times = _times(len(stream))
    path = write_video_log("fox-protobuf", tmp_path, stream, times, fmt="mpeg4")
    st = SampleStats()
    with open_log(path) as lg:
        assert [t.name for t in lg.info.topics_with_role("camera")] == [VCAM]
        assert list(sample_frames(lg, VCAM, 2.0, stats=st)) == []
    assert len(st.corrupt) == 3 and "unsupported video codec 'mpeg4'" in st.corrupt[0][1]
    line = corrupt_warning("x", VCAM, st.corrupt)
    assert line is not None and "mpeg4" in line and VCAM in line


def test_a_resolution_change_at_a_keyframe_decodes_with_a_note(tmp_path: Path) -> None:
    a = encode(30, gop=15)
    b = encode(30, gop=15, w=80, h=60, start=30)
    times = _times(60)
    path = write_video_log("fox-ros2-mcap", tmp_path, a + b, times)
    st = SampleStats()
    with open_log(path) as lg:
        frames = list(sample_frames(lg, VCAM, 2.0, stats=st))
    assert [f.image.shape[:2] for f in frames] == [(48, 64)] * 2 + [(60, 80)] * 3
    assert st.corrupt == []
    assert len(st.notes) == 1 and "64x48 to 80x60" in st.notes[0]


def test_jpeg_compressed_images_are_not_video(tmp_path: Path) -> None:
    from logfiles import make_log, times_at

    path = make_log("mcap-ros2", tmp_path, times_at(10, 2))
    with open_log(path) as lg:
        cam = lg.info.topics_with_role("camera")[0].name
        assert video_topic(lg, cam) is None


def test_codec_names() -> None:
    names = ("h264", "H.264", "libx264", "h264_nvenc", "hevc_nvenc", "h265", "vp9", "av1", "jpeg")
    want = ["h264", "h264", "h264", "h264", "h265", "h265", "vp9", "av1", None]
    assert [codec_of(x) for x in names] == want
    assert names_video("mpeg4") and names_video("h264") and not names_video("jpeg")


def test_info_shows_codec_size_rate_and_gop(tmp_path: Path) -> None:
    import json

    from typer.testing import CliRunner

    from logscan.cli import app

    stream = encode(120, gop=30)
    path = write_video_log("ffmpeg-mcap", tmp_path, stream, _times(120))
    res = CliRunner().invoke(app, ["info", str(path), "--json"])
    assert res.exit_code == 0, res.output
    (video,) = json.loads(res.stdout)["logs"][0]["video"]
    assert (video["codec"], video["width"], video["height"]) == ("h264", 64, 48)
    assert round(video["rate_hz"]) == 30 and video["gop_frames"] == 30
    assert abs(video["gop_s"] - 1.0) < 1e-6 and video["keyframes"] == 4
    table = CliRunner().invoke(app, ["info", str(path)]).output
    assert "30 frames / 1.00 s" in table and "64x48" in table


def test_a_clip_starts_at_the_keyframe_before_the_window(tmp_path: Path) -> None:
    from logscan.logs import write_clip

    stream = encode(120, gop=30)
    times = _times(120)
    path = write_video_log("fox-ros2-mcap", tmp_path, stream, times)
    clip = write_clip(path, tmp_path / "clip.mcap", times[40], times[80])
    assert clip == 80 - 30 + 1
    ref = reference([p for p, _ in stream])
    st = SampleStats()
    with open_log(tmp_path / "clip.mcap") as lg:
        frames = list(sample_frames(lg, VCAM, 2.0, stats=st))
    assert st.corrupt == [] and frames[0].t_ns == times[30]
    assert all(np.array_equal(f.image, ref[times.index(f.t_ns)]) for f in frames)


@pytest.mark.parametrize(
    ("encoder", "fmt", "decoder"), [("libvpx-vp9", "vp9", "vp9"), ("libsvtav1", "av1", "libdav1d")]
)
def test_vp9_and_av1_frames_equal_a_whole_stream_decode(
    encoder: str, fmt: str, decoder: str, tmp_path: Path
) -> None:
    import av

    if not {encoder, decoder} <= av.codecs_available:
        pytest.skip(f"this PyAV build lacks {encoder} or {decoder}")
    stream = encode(45, gop=15, codec=encoder)
    times = _times(len(stream))
    path = write_video_log("fox-protobuf", tmp_path, stream, times, fmt=fmt)
    ref = reference([p for p, _ in stream], decoder)
    sel = select_sample_indices(np.array(times), 2.0)
    st = SampleStats()
    with open_log(path) as lg:
        frames = list(sample_frames(lg, VCAM, 2.0, stats=st))
    assert st.corrupt == [] and [f.t_ns for f in frames] == [times[i] for i in sel]
    assert all(np.array_equal(f.image, ref[i]) for f, i in zip(frames, sel, strict=True))


def test_a_stream_with_b_frames_decodes_as_the_reference(tmp_path: Path) -> None:
    """x264's defaults (as ffmpeg_image_transport may leave them) reorder frames: a packet's
    frame still comes back for the packet's time, equal to a whole-stream decode."""
    from fractions import Fraction

    import av
    from logfiles import times_at
    from videofiles import pattern

    cc = av.CodecContext.create("libx264", "w")
    cc.width, cc.height, cc.pix_fmt = 64, 48, "yuv420p"
    cc.time_base, cc.framerate, cc.gop_size, cc.max_b_frames = Fraction(1, 30), 30, 30, 2
    cc.options = {"preset": "veryfast", "x264-params": "keyint=30:min-keyint=30:scenecut=0:bframes=2:threads=1"}  # fmt: skip
    packets: list[tuple[bytes, bool]] = []
    for i in range(90):
        frame = av.VideoFrame.from_ndarray(pattern(i, 64, 48), format="rgb24").reformat(format="yuv420p")  # fmt: skip
        frame.pts = i
        packets.extend((bytes(p), bool(p.is_keyframe)) for p in cc.encode(frame))
    packets.extend((bytes(p), bool(p.is_keyframe)) for p in cc.encode(None))
    times = times_at(30, 3)[: len(packets)]
    log = write_video_log("fox-protobuf", tmp_path, packets, times)
    ref = reference([p for p, _ in packets])
    stats = SampleStats()
    with open_log(log) as lg:
        frames = list(sample_frames(lg, VCAM, 2.0, stats=stats))
    pos = {t: i for i, t in enumerate(times)}
    assert len(frames) == len(select_sample_indices(np.asarray(times), 2.0)) and not stats.corrupt
    for f in frames:
        assert np.array_equal(f.image, ref[pos[f.t_ns]])
