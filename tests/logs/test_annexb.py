"""Keyframes and lost reference frames read from the bitstream (streams from PyAV's encoders)."""

from __future__ import annotations

import pytest
from videofiles import encode

from logscan.logs.annexb import FrameNumCheck, is_keyframe, nal_types, nal_units, parameter_sets


def test_h264_keyframes_are_idr_packets_with_sps_and_pps() -> None:
    stream = encode(40, gop=15)
    assert [i for i, (p, _) in enumerate(stream) if is_keyframe(p, "h264")] == [0, 15, 30]
    assert [k for _, k in stream] == [is_keyframe(p, "h264") for p, _ in stream]
    first = nal_types(stream[0][0], "h264")
    assert 5 in first and 7 in first and 8 in first
    assert 5 not in nal_types(stream[1][0], "h264")
    sets = parameter_sets(stream[15][0], "h264")
    assert [s[4] & 0x1F for s in sets] == [7, 8] and all(s[:4] == b"\0\0\0\1" for s in sets)


def test_h265_keyframes_are_irap_packets_with_vps_sps_pps() -> None:
    stream = encode(40, gop=15, codec="libx265")
    assert [i for i, (p, _) in enumerate(stream) if is_keyframe(p, "h265")] == [0, 15, 30]
    types = nal_types(stream[0][0], "h265")
    assert {32, 33, 34} <= set(types) and any(16 <= t <= 21 for t in types)
    assert len(parameter_sets(stream[0][0], "h265")) == 3


@pytest.mark.parametrize(("codec", "name"), [("libvpx-vp9", "vp9"), ("libsvtav1", "av1")])
def test_vp9_and_av1_keyframes_from_their_frame_headers(codec: str, name: str) -> None:
    try:
        stream = encode(20, gop=10, codec=codec)
    except Exception as err:  # an encoder this PyAV build lacks
        pytest.skip(f"{codec}: {err}")
    assert [is_keyframe(p, name) for p, _ in stream] == [k for _, k in stream]


def test_a_lost_h264_reference_frame_is_a_frame_num_gap() -> None:
    stream = encode(40, gop=20)
    check = FrameNumCheck()
    kept = [p for i, (p, _) in enumerate(stream) if i != 23]
    gaps = [(i, g) for i, p in enumerate(kept) if (g := check.gap(p)) is not None]
    assert [i for i, _ in gaps] == [23] and "1 reference frame(s) lost" in gaps[0][1]
    check = FrameNumCheck()
    assert all(check.gap(p) is None for p, _ in stream)  # an intact stream has no gap


def test_nal_units_split_three_and_four_byte_start_codes() -> None:
    data = b"\0\0\0\1\x67AB\0\0\1\x68C\0\0\0\1\x65DEF"
    assert [data[s:e] for s, e in nal_units(data)] == [b"\x67AB", b"\x68C", b"\x65DEF"]
    assert nal_types(data, "h264") == [7, 8, 5] and is_keyframe(data, "h264")
    assert not is_keyframe(b"", "h264") and not is_keyframe(b"\xff" * 8, "vp9")
