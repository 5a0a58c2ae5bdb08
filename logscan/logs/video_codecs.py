"""What makes a camera topic video, and its codec: message types, ``format`` names.

``video_format`` reads a topic's first message (a CompressedImage's ``format`` straight
from its CDR or ROS 1 bytes, without decoding it) to tell a video camera from an image
one; ``codec_of`` maps foxglove ``format`` values and FFmpeg encoder names (FFMPEGPacket's
``encoding``: ``libx264``, ``hevc_nvenc``) to logscan's codec names.
"""

from __future__ import annotations

import struct
from functools import cache
from typing import Any

import numpy as np

from logscan.errors import DecodeError, LogReadError
from logscan.logs.base import LogReader, RawMessage, normalize_msgtype

#: Message types whose every message is one video packet.
VIDEO_TYPES = frozenset(
    {
        "foxglove.CompressedVideo",
        "foxglove_msgs/msg/CompressedVideo",
        "ffmpeg_image_transport_msgs/msg/FFMPEGPacket",
    }
)
#: Message types that are video when their ``format`` names a codec.
MAYBE_VIDEO_TYPES = frozenset({"sensor_msgs/msg/CompressedImage"})

#: logscan's codec name -> FFmpeg's decoder.
DECODERS = {"h264": "h264", "h265": "hevc", "vp9": "vp9", "av1": "libdav1d"}

_ALIASES = {
    "h264": "h264", "avc": "h264", "avc1": "h264", "x264": "h264", "libx264": "h264",
    "h265": "h265", "hevc": "h265", "hev1": "h265", "hvc1": "h265", "x265": "h265",
    "libx265": "h265", "vp9": "vp9", "libvpx-vp9": "vp9", "vp09": "vp9", "av1": "av1",
    "av01": "av1", "libaom-av1": "av1", "libsvtav1": "av1", "librav1e": "av1", "libdav1d": "av1",
}  # fmt: skip
#: Video codecs logscan names but does not decode (a ``format`` naming one is still video).
_OTHER_VIDEO = ("vp8", "libvpx", "mpeg4", "mpeg2", "mpeg1", "theora", "prores", "vc1", "h263")


def codec_of(fmt: str) -> str | None:
    """logscan's name (``h264``, ``h265``, ``vp9``, ``av1``) of a ``format`` / encoder
    string (``h264``, ``H.265``, ``hevc_nvenc``, ``libx264``...), or None."""
    f = fmt.strip().lower().replace(".", "")
    if f in _ALIASES:
        return _ALIASES[f]
    for suffix in ("_nvenc", "_vaapi", "_qsv", "_amf", "_videotoolbox", "_v4l2m2m", "_mf"):
        if f.endswith(suffix) and f[: -len(suffix)] in _ALIASES:
            return _ALIASES[f[: -len(suffix)]]
    return None


def names_video(fmt: str) -> bool:
    """Whether a ``format`` string names a video codec (decodable or not)."""
    f = fmt.strip().lower()
    return codec_of(f) is not None or any(f.startswith(v) for v in _OTHER_VIDEO)


@cache
def decodable(codec: str) -> bool:
    """Whether this PyAV build has a decoder for ``codec``."""
    import av

    return DECODERS.get(codec, "") in av.codecs_available


def _as_bytes(data: Any) -> bytes:
    if isinstance(data, str):  # foxglove JSON: base64 text
        import base64

        return base64.b64decode(data)
    if isinstance(data, np.ndarray):
        return data.tobytes()
    return bytes(data)


def packet_of(msg: Any) -> tuple[bytes, str, bool]:
    """A video message's packet bytes, its ``format``/``encoding`` text and whether its own
    fields mark it a keyframe (FFMPEGPacket ``flags`` bit 0)."""
    if hasattr(msg, "flags") and hasattr(msg, "encoding"):  # FFMPEGPacket
        return _as_bytes(msg.data), str(msg.encoding), bool(int(msg.flags) & 1)
    return _as_bytes(msg.data), str(getattr(msg, "format", "")), False


def video_format(log: LogReader, topic: str, msgtype: str) -> str | None:
    """The ``format`` text of a camera topic's first message when the topic is video, else None.

    Only a video type, or a CompressedImage whose format names a video codec, is video;
    reading that first message is the only cost (none for other camera types).
    """
    t = normalize_msgtype(msgtype)
    if t not in VIDEO_TYPES and t not in MAYBE_VIDEO_TYPES:
        return None
    raw = _first(log, topic)
    if raw is None:
        return "" if t in VIDEO_TYPES else None
    fmt = _image_format(raw) if t in MAYBE_VIDEO_TYPES else None
    if fmt is None:
        try:
            _, fmt, _ = packet_of(log.decode(raw))
        except (DecodeError, AttributeError, TypeError, ValueError):
            return "" if t in VIDEO_TYPES else None
    if t in VIDEO_TYPES or names_video(fmt):
        return fmt
    return None


def _image_format(raw: RawMessage) -> str | None:
    """A CompressedImage's ``format`` read from its CDR or ROS 1 bytes (header, then
    ``format``), without decoding the message; None where the bytes do not parse so."""
    data = raw.data
    try:
        if raw.message_encoding == "cdr":
            little = data[1] == 1
            order = "<" if little else ">"
            pos = 4 + 8  # encapsulation, stamp
            (n,) = struct.unpack_from(order + "I", data, pos)
            pos = (pos + 4 + n + 3) & ~3  # frame_id, aligned for the next length
            (n,) = struct.unpack_from(order + "I", data, pos)
            text = data[pos + 4 : pos + 4 + n]
            return bytes(text).rstrip(b"\0").decode("utf-8")
        if raw.message_encoding == "ros1":
            pos = 4 + 8  # seq, stamp
            (n,) = struct.unpack_from("<I", data, pos)
            pos += 4 + n
            (n,) = struct.unpack_from("<I", data, pos)
            return bytes(data[pos + 4 : pos + 4 + n]).decode("utf-8")
    except (struct.error, IndexError, UnicodeDecodeError):
        return None
    return None


def _first(log: LogReader, topic: str) -> RawMessage | None:
    try:
        if not log.indexed:
            return next(iter(log.raw_messages([topic])), None)
        if not log.message_times(topic).size:
            return None
        raw = next(iter(log.fetch(topic, [0])))[1]
        return raw if isinstance(raw, RawMessage) else None
    except LogReadError:
        return None


__all__ = [
    "DECODERS",
    "MAYBE_VIDEO_TYPES",
    "VIDEO_TYPES",
    "codec_of",
    "decodable",
    "names_video",
    "packet_of",
    "video_format",
]
