"""Whole-stream reads of a video camera: what ``logscan info`` shows, the recording's packets.

Both read every packet of the topic (no decoding, except one keyframe for the size),
unlike :class:`~logscan.logs.video.VideoTopic`, which reads only what samples need.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from logscan.logs.annexb import parameter_sets
from logscan.logs.base import LogReader
from logscan.logs.video import video_topic
from logscan.logs.video_codecs import DECODERS


@dataclass(frozen=True, slots=True)
class StreamInfo:
    """What ``logscan info`` shows of a video camera: codec, size, rate and GOP."""

    topic: str
    codec: str  # logscan's name, or the format text with "(unsupported)"
    width: int | None
    height: int | None
    rate_hz: float | None
    gop_frames: float | None  # median keyframe interval in frames
    gop_s: float | None  # ... and in seconds
    keyframes: int  # among the packets read
    packets_read: int  # the first ``limit`` packets of the topic (all of a short one)

    def as_dict(self) -> dict[str, Any]:
        return {f: getattr(self, f) for f in self.__slots__}


def stream_info(log: LogReader, topic: str, limit: int = 1800) -> StreamInfo | None:
    """The :class:`StreamInfo` of a video camera, or None for an image camera.

    The GOP is measured on the first ``limit`` packets (a minute at 30 Hz: ``logscan info``
    stays quick on long logs), the size by decoding the first keyframe; the rate comes
    from the index's times of all of them."""
    video = video_topic(log, topic)
    if video is None:
        return None
    times = log.message_times(topic)
    n = int(times.size)
    rate = (n - 1) * 1e9 / float(int(times[-1]) - int(times[0])) if n > 1 and times[-1] > times[0] else None  # fmt: skip
    why = video.unsupported
    if why is not None:
        return StreamInfo(topic, f"{video.format or '?'} (unsupported)", None, None, rate, None, None, 0, 0)  # fmt: skip
    m = min(n, limit)
    pairs = log.fetch(topic, range(m)) if log.indexed else enumerate(log.raw_messages([topic]))
    keys: list[int] = []
    first: bytes | None = None
    for i, raw in pairs:
        if i >= m:
            break
        pk = video.packet(raw)
        if pk.key:
            keys.append(int(i))
            first = first if first is not None else b"".join(video.params) + pk.data
    size = _size_of(first, video.codec or "") if first is not None else None
    gaps = np.diff(np.asarray(keys, dtype=np.int64))
    tgaps = np.diff(times[keys].astype(np.float64)) if len(keys) > 1 else np.empty(0)
    return StreamInfo(
        topic,
        video.codec or "",
        None if size is None else size[0],
        None if size is None else size[1],
        rate,
        float(np.median(gaps)) if gaps.size else None,
        float(np.median(tgaps)) / 1e9 if tgaps.size else None,
        len(keys),
        m,
    )


def _size_of(data: bytes, codec: str) -> tuple[int, int] | None:
    import av

    ctx: Any = av.CodecContext.create(DECODERS[codec], "r")
    try:
        frames = [*ctx.decode(av.Packet(data)), *ctx.decode(None)]
    except av.error.FFmpegError:
        return None
    return (frames[0].width, frames[0].height) if frames else None


@dataclass(frozen=True, slots=True)
class PacketBlock:
    """Consecutive packets of a video topic as they were logged (a recording's video)."""

    times: list[int]
    packets: list[bytes]
    keyframes: list[bool]


def stream_packets(path: str | Path, topic: str, block: int = 256) -> Iterator[PacketBlock]:
    """Every readable packet of a video topic of the log at ``path``, in log order, in
    blocks; a keyframe without its parameter sets gets the last ones seen before it (a
    player starts there). Unreadable messages are left out."""
    from logscan.logs.discover import open_log

    with open_log(path) as log:
        video = video_topic(log, topic)
        if video is None or video.codec is None:
            return
        if log.indexed:
            n = int(log.message_times(topic).size)
            pairs: Iterator[tuple[int, Any]] = (
                pair for lo in range(0, n, block) for pair in log.fetch(topic, range(lo, min(n, lo + block)))
            )  # fmt: skip
        else:
            pairs = enumerate(log.raw_messages([topic]))
        out = PacketBlock([], [], [])
        for _, raw in pairs:
            pk = video.packet(raw)
            if pk.raw is None or pk.error is not None:
                continue
            data = pk.data
            if pk.key and video.params and not parameter_sets(data, video.codec):
                data = b"".join(video.params) + data
            out.times.append(pk.t_ns)
            out.packets.append(data)
            out.keyframes.append(pk.key)
            if len(out.times) >= block:
                yield out
                out = PacketBlock([], [], [])
        if out.times:
            yield out


__all__ = ["PacketBlock", "StreamInfo", "stream_info", "stream_packets"]
