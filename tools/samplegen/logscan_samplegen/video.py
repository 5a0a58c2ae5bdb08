"""H.264 camera streams for the sample logs, written with PyAV's libx264.

Every setting that changes the bytes is fixed: one thread (x264's own and FFmpeg's),
a fixed GOP of one second with no scene-cut keyframes, no B-frames, ``veryfast`` with
``zerolatency`` (each packet is one frame, out as soon as it is in), SPS/PPS repeated
before each keyframe (Annex B, as foxglove's CompressedVideo asks). The same PyAV
build (its bundled libx264 writes its version into the first packet) gives the same
bytes on every run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from fractions import Fraction
from typing import Any

import numpy as np

from logscan_samplegen.writers import Rec, SampleWriteError


def encode_h264(frames: Sequence[np.ndarray], fps: float, gop: int) -> list[bytes]:
    """One Annex B packet per RGB frame (even width and height)."""
    import av

    h, w = frames[0].shape[:2]
    cc: Any = av.CodecContext.create("libx264", "w")
    cc.width, cc.height, cc.pix_fmt = w, h, "yuv420p"
    rate = Fraction(round(fps * 1000), 1000)
    cc.time_base, cc.framerate, cc.gop_size, cc.max_b_frames = 1 / rate, rate, gop, 0
    cc.thread_count = 1
    cc.options = {
        "preset": "veryfast",
        "tune": "zerolatency",
        "crf": "26",
        "x264-params": (
            f"keyint={gop}:min-keyint={gop}:scenecut=0:bframes=0:threads=1:"
            "sliced-threads=0:repeat-headers=1"
        ),
    }
    out: list[bytes] = []
    for i, img in enumerate(frames):
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
        frame = frame.reformat(format="yuv420p")
        frame.pts = i
        out.extend(bytes(p) for p in cc.encode(frame))
    out.extend(bytes(p) for p in cc.encode(None))
    if len(out) != len(frames):
        raise SampleWriteError(f"libx264 gave {len(out)} packets for {len(frames)} frames")
    return out


def as_video(recs: list[Rec], fps: float) -> list[Rec]:
    """``recs`` with each ``h264`` record's RGB frame replaced by its packet (in order)."""
    at = [k for k, r in enumerate(recs) if r.kind == "h264"]
    if not at:
        return recs
    packets = encode_h264([recs[k].value for k in at], fps, gop=max(1, round(fps)))
    out = list(recs)
    for k, data in zip(at, packets, strict=True):
        out[k] = dataclasses.replace(recs[k], value=data)
    return out


__all__ = ["as_video", "encode_h264"]
