"""Tiny video camera logs for the tests, encoded at test time with PyAV (libx264/libx265).

``encode`` writes a moving pattern (each frame differs) as one Annex B packet per
frame with a fixed GOP, no B-frames and one thread, so the bytes are the same every
run. ``write_video_log(kind, dir, packets, times)`` puts the packets into one container
and message type each (``KINDS``), with the real writers: ``mcap_protobuf`` and JSON for
``foxglove.CompressedVideo``, the sample generator's ROS writers (MCAP, ROS 1 bag, ROS 2
bag folders with sqlite3 and mcap storage) for ``foxglove_msgs/msg/CompressedVideo``,
``ffmpeg_image_transport_msgs/msg/FFMPEGPacket`` and a ``sensor_msgs/msg/CompressedImage``
whose format is ``h264``. ``reference`` decodes a packet list whole, as a naive reader
would: the frames every test compares against.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Callable, Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from logscan.logs.typestore import ros1_typestore, ros2_typestore
from logscan_samplegen.rosio import write_bag1, write_bag2, write_ros_mcap

VCAM = "/camera/front/video"
W, H = 64, 48
FOX = "foxglove_msgs/msg/CompressedVideo"
FFMPEG = "ffmpeg_image_transport_msgs/msg/FFMPEGPacket"
CIMG = "sensor_msgs/msg/CompressedImage"
KINDS = (
    "fox-protobuf",
    "fox-json",
    "fox-ros2-mcap",
    "fox-ros1-bag",
    "fox-ros2-bag",
    "fox-ros2-bag-mcap",
    "ffmpeg-mcap",
    "ffmpeg-ros2-bag",
    "cimg-mcap",
)


def pattern(i: int, w: int = W, h: int = H) -> np.ndarray:
    """Frame ``i``: a colour ramp that shifts, a moving bar and a moving column."""
    img = np.zeros((h, w, 3), np.uint8)
    img[:, :, 0] = (np.arange(w, dtype=np.int64)[None, :] * 4 + i * 9) % 256
    img[(i * 2) % h, :, 1] = 255
    img[:, (i * 3) % w, 2] = 220
    return img


def encode(
    n: int, gop: int, codec: str = "libx264", fps: int = 30, w: int = W, h: int = H, start: int = 0
) -> list[tuple[bytes, bool]]:
    """``n`` frames as ``(packet, keyframe)``: fixed GOP, no B-frames, one thread."""
    cc: Any = av.CodecContext.create(codec, "w")
    cc.width, cc.height, cc.pix_fmt = w, h, "yuv420p"
    cc.time_base, cc.framerate, cc.gop_size, cc.max_b_frames = Fraction(1, fps), fps, gop, 0
    cc.thread_count = 1
    params = f"keyint={gop}:min-keyint={gop}:scenecut=0:bframes=0"
    if codec == "libx264":
        cc.options = {"preset": "veryfast", "tune": "zerolatency", "x264-params": f"{params}:threads=1"}  # fmt: skip
    elif codec == "libsvtav1":  # low delay, closed GOP: one shown frame per packet
        cc.options = {"svtav1-params": "pred-struct=1:irefresh-type=2", "preset": "12"}
    elif codec == "libx265":
        cc.options = {"preset": "ultrafast", "x265-params": f"{params}:pools=1:frame-threads=1:log-level=error:repeat-headers=1"}  # fmt: skip
    out: list[tuple[bytes, bool]] = []
    for i in range(n):
        frame = av.VideoFrame.from_ndarray(pattern(start + i, w, h), format="rgb24")
        frame = frame.reformat(format="yuv420p")
        frame.pts = i
        out.extend((bytes(p), bool(p.is_keyframe)) for p in cc.encode(frame))
    out.extend((bytes(p), bool(p.is_keyframe)) for p in cc.encode(None))
    assert len(out) == n
    return out


def reference(packets: Sequence[bytes], codec: str = "h264") -> list[np.ndarray | None]:
    """Every packet decoded in order from the start (None where the decoder gives no frame)."""
    cc: Any = av.CodecContext.create(codec, "r")
    out: list[np.ndarray | None] = [None] * len(packets)
    for i, data in enumerate(packets):
        p = av.Packet(data)
        p.pts = i
        try:
            for f in cc.decode(p):
                out[int(f.pts)] = f.to_ndarray(format="rgb24")
        except av.error.FFmpegError:
            pass
    for f in cc.decode(None):  # a decoder that holds frames back (dav1d's threads)
        out[int(f.pts)] = f.to_ndarray(format="rgb24")
    return out


def _fox_ros(store: Any, t: int, data: bytes, fmt: str) -> Any:
    cls = store.types[FOX]
    time = store.types["builtin_interfaces/msg/Time"]
    return cls(
        timestamp=time(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000),
        frame_id="cam",
        data=np.frombuffer(data, dtype=np.uint8),
        format=fmt,
    )


def _header(store: Any, t: int, seq: int = 0) -> Any:
    time = store.types["builtin_interfaces/msg/Time"]
    hdr = store.types["std_msgs/msg/Header"]
    stamp = time(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000)
    if "seq" in hdr.__dataclass_fields__:
        return hdr(seq=seq, stamp=stamp, frame_id="cam")
    return hdr(stamp=stamp, frame_id="cam")


def _ffmpeg(store: Any, t: int, data: bytes, key: bool, i: int, encoder: str) -> Any:
    return store.types[FFMPEG](
        header=_header(store, t, i),
        width=W,
        height=H,
        encoding=encoder,
        pts=i,
        flags=int(key),
        is_bigendian=False,
        data=np.frombuffer(data, dtype=np.uint8),
    )


def _cimg(store: Any, t: int, data: bytes, fmt: str) -> Any:
    return store.types[CIMG](
        header=_header(store, t), format=fmt, data=np.frombuffer(data, dtype=np.uint8)
    )


def _ros_msgs(
    store: Any, typ: str, packets: Sequence[tuple[bytes, bool]], times: Sequence[int], fmt: str
) -> list[tuple[str, str, int, Any]]:
    out = []
    for i, ((data, key), t) in enumerate(zip(packets, times, strict=True)):
        if typ == FOX:
            msg = _fox_ros(store, t, data, fmt)
        elif typ == FFMPEG:
            msg = _ffmpeg(store, t, data, key, i, {"h264": "libx264", "h265": "hevc_nvenc"}[fmt])
        else:
            msg = _cimg(store, t, data, fmt)
        out.append((VCAM, typ, t, msg))
    return out


def _protobuf(path: Path, packets: Sequence[tuple[bytes, bool]], times: Sequence[int], fmt: str) -> Path:  # fmt: skip
    from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo
    from mcap_protobuf.writer import Writer

    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=4096)
        for (data, _), t in zip(packets, times, strict=True):
            m = CompressedVideo(frame_id="cam", data=data, format=fmt)
            m.timestamp.FromNanoseconds(t)
            w.write_message(VCAM, m, log_time=t, publish_time=t)
        w.finish()
    return path


def _json(path: Path, packets: Sequence[tuple[bytes, bool]], times: Sequence[int], fmt: str) -> Path:  # fmt: skip
    with open(path, "wb") as fh:
        w = McapWriter(fh, chunk_size=4096, compression=CompressionType.NONE)
        w.start(profile="", library="logscan-tests")
        sid = w.register_schema("foxglove.CompressedVideo", "jsonschema", b'{"type": "object"}')
        cid = w.register_channel(VCAM, "json", sid)
        for (data, _), t in zip(packets, times, strict=True):
            body = {
                "timestamp": {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000},
                "frame_id": "cam",
                "format": fmt,
                "data": base64.b64encode(data).decode(),
            }
            w.add_message(cid, t, json.dumps(body).encode(), t)
        w.finish()
    return path


def write_video_log(
    kind: str,
    directory: Path,
    packets: Sequence[tuple[bytes, bool]],
    times: Sequence[int],
    fmt: str = "h264",
) -> Path:
    """Write ``packets`` at ``times`` as a log of ``kind`` (see ``KINDS``) into ``directory``."""
    r2, r1 = ros2_typestore(), ros1_typestore()

    def ros2(typ: str) -> list[tuple[str, str, int, Any]]:
        return _ros_msgs(r2, typ, packets, times, fmt)

    makers: dict[str, Callable[[], Path]] = {
        "fox-protobuf": lambda: _protobuf(directory / "v.mcap", packets, times, fmt),
        "fox-json": lambda: _json(directory / "v.mcap", packets, times, fmt),
        "fox-ros2-mcap": lambda: write_ros_mcap(
            directory / "v.mcap", r2, ros2(FOX), chunk_size=4096
        ),
        "fox-ros1-bag": lambda: write_bag1(
            directory / "v.bag", r1, _ros_msgs(r1, FOX, packets, times, fmt)
        ),
        "fox-ros2-bag": lambda: write_bag2(directory / "bag", r2, ros2(FOX)),
        "fox-ros2-bag-mcap": lambda: write_bag2(directory / "bag", r2, ros2(FOX), storage="mcap"),
        "ffmpeg-mcap": lambda: write_ros_mcap(
            directory / "v.mcap", r2, ros2(FFMPEG), chunk_size=4096
        ),
        "ffmpeg-ros2-bag": lambda: write_bag2(directory / "bag", r2, ros2(FFMPEG)),
        "cimg-mcap": lambda: write_ros_mcap(directory / "v.mcap", r2, ros2(CIMG), chunk_size=4096),
    }
    return makers[kind]()


__all__ = ["FFMPEG", "FOX", "KINDS", "VCAM", "encode", "pattern", "reference", "write_video_log"]
