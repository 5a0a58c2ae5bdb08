"""Camera topics recorded as video: find the codec, decode only what the samples need.

A video camera is a topic of ``foxglove.CompressedVideo`` (protobuf, JSON, ROS 2),
``foxglove_msgs/msg/CompressedVideo`` (ROS 1 and 2), ``ffmpeg_image_transport_msgs/
msg/FFMPEGPacket``, or ``sensor_msgs/msg/CompressedImage`` whose ``format`` names a
video codec. Each message holds one frame's packet; one PyAV decoder per topic
decodes them in log order.

:class:`VideoTopic` decodes the frames a sample chose (positions in the topic, in
order) and nothing else: for each chosen frame it reads back from it to the keyframe
before it (keyframes come from the bitstream, :mod:`logscan.logs.annexb`, or
FFMPEGPacket's ``flags``), decodes from there, and goes on from that frame to the next
chosen one while it lies in the same GOP. A GOP that holds no chosen frame is never
read. Damage is counted, never raised: a frame before the stream's first keyframe is
``no keyframe yet``; a lost reference frame (H.264 ``frame_num`` gap), an unreadable
or undecodable packet, or a frame the decoder marks corrupt spoils the frames after it
until the next keyframe.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from logscan.errors import DecodeError, LogReadError
from logscan.logs.annexb import FrameNumCheck, is_keyframe, parameter_sets
from logscan.logs.base import LogReader, RawMessage, one_line
from logscan.logs.video_codecs import (
    DECODERS,
    MAYBE_VIDEO_TYPES,
    VIDEO_TYPES,
    codec_of,
    decodable,
    names_video,
    packet_of,
    video_format,
)


class SampleStats(Protocol):
    """What a sampling pass records of damage (:class:`logscan.logs.sampling.SampleStats`;
    named structurally here, so that this module and the sampler do not import each other)."""

    corrupt: list[tuple[int, str]]
    notes: list[str]


@dataclass(frozen=True, slots=True)
class VideoSample:
    """One decoded chosen frame: its message, the decoded message, RGB pixels, digest.

    ``digest`` is the SHA-256 of the packets from the keyframe up to this frame (what
    the pixels depend on), so two frames with equal packets but different references
    never share a cache entry.
    """

    raw: RawMessage
    msg: Any
    image: np.ndarray
    digest: str
    codec: str


@dataclass(slots=True)
class Packet:
    """One video message read: packet bytes and keyframe flag, or why it is unreadable."""

    raw: RawMessage | None
    msg: Any
    data: bytes
    key: bool
    t_ns: int
    error: str | None = None


class VideoTopic:
    """The decoder of one video camera topic of an open log (see the module docstring)."""

    def __init__(self, log: LogReader, topic: str, fmt: str) -> None:
        self.log, self.topic, self.format = log, topic, fmt
        self.codec = codec_of(fmt)
        self.packets_read = 0
        self.packets_decoded = 0
        self._ctx: Any = None
        self._gop: list[tuple[int, Packet]] = []  # packets of this GOP read, not yet fed
        self._fed = -1  # position of the last packet fed to the decoder (-1: none since the key)
        self._key_pos = -1  # position of the keyframe the decoder's chain starts at (-1: none)
        self._holds = False  # the decoder held a frame back once: keep the GOP to replay it
        self._damage: str | None = None
        self._hash = hashlib.sha256()
        self._fn = FrameNumCheck() if self.codec == "h264" else None
        self._params: list[bytes] = []
        self._size: tuple[int, int] | None = None
        self._last_key = -1  # position of the latest keyframe known
        self._gop_len = 0
        self._times: np.ndarray | None = None

    @property
    def params(self) -> list[bytes]:
        """The parameter sets (SPS/PPS, VPS) of the latest keyframe read that had them."""
        return self._params

    @property
    def unsupported(self) -> str | None:
        """Why this topic cannot be decoded, or None."""
        if self.codec is None:
            return f"unsupported video codec {self.format or '(none)'!r}"
        if not decodable(self.codec):
            return f"video codec {self.codec!r} has no decoder in this PyAV build"
        return None

    # -- entry points ---------------------------------------------------------------
    def samples(
        self, positions: Sequence[int], when: dict[int, int], stats: SampleStats
    ) -> Iterator[tuple[int, VideoSample | None]]:
        """``(position, sample)`` of each chosen position (ascending), None where it is damaged
        (recorded in ``stats.corrupt``)."""
        why = self.unsupported
        if why is not None:
            for i in positions:
                self._bad(stats, when[int(i)], why)
                yield int(i), None
            return
        if self.log.indexed:
            yield from self._indexed(positions, when, stats)
        else:
            yield from self._by_pass(positions, when, stats)

    def _indexed(
        self, positions: Sequence[int], when: dict[int, int], stats: SampleStats
    ) -> Iterator[tuple[int, VideoSample | None]]:
        prev = -1
        for s in (int(i) for i in positions):
            run = self._read_back(prev, s)
            prev = s
            keys = [j for j, (_, p) in enumerate(run) if p.key]
            if keys:  # the latest keyframe at or before s lies after prev
                self._start(run[keys[-1] :])
            elif self._key_pos >= 0:
                self._gop.extend(run)
            else:
                yield s, self._bad(stats, when[s], "no keyframe yet")
                continue
            yield s, self._decode_to(s, when[s], stats)

    def _by_pass(
        self, positions: Sequence[int], when: dict[int, int], stats: SampleStats
    ) -> Iterator[tuple[int, VideoSample | None]]:
        wanted = [int(i) for i in positions]
        if not wanted:
            return
        k = 0
        for pos, raw in enumerate(self.log.raw_messages([self.topic])):
            pk = self.packet(raw)
            if pk.key:
                self._start([(pos, pk)])
            elif self._key_pos >= 0:
                self._gop.append((pos, pk))
            if pos == wanted[k]:
                if self._key_pos >= 0:
                    yield pos, self._decode_to(pos, when[pos], stats)
                else:
                    yield pos, self._bad(stats, when[pos], "no keyframe yet")
                k += 1
                if k == len(wanted):
                    return

    # -- reading ------------------------------------------------------------------------
    def packet(self, raw: RawMessage | LogReadError, t_ns: int = 0) -> Packet:
        """One message as a packet: its bytes, whether it is a keyframe, or why it is unreadable."""
        self.packets_read += 1
        if isinstance(raw, LogReadError):
            return Packet(None, None, b"", False, t_ns, str(raw))
        try:
            msg = self.log.decode(raw)
            data, _, flag = packet_of(msg)
        except (DecodeError, AttributeError, TypeError, ValueError) as err:
            return Packet(raw, None, b"", False, raw.log_time_ns, one_line(err))
        key = flag or is_keyframe(data, self.codec or "")
        if key:
            found = parameter_sets(data, self.codec or "")
            if found:
                self._params = found
        return Packet(raw, msg, data, key, raw.log_time_ns)

    def _read_back(self, prev: int, s: int) -> list[tuple[int, Packet]]:
        """The packets from the latest keyframe in ``(prev, s]`` up to ``s``, or all of
        ``(prev, s]`` where it holds none; read backwards from ``s`` in blocks that start
        where the GOP length says a keyframe should be."""
        if self._times is None:
            self._times = self.log.message_times(self.topic)
        times = self._times
        out: list[tuple[int, Packet]] = []
        hi = s
        while hi > prev:
            lo = prev + 1
            if self._gop_len and self._last_key >= 0 and self._last_key <= hi:
                guess = self._last_key + ((hi - self._last_key) // self._gop_len) * self._gop_len
                lo = max(lo, guess)
            else:
                lo = max(lo, hi - max(self._gop_len, 8) + 1)
            block = [
                (int(i), self.packet(raw, int(times[int(i)])))
                for i, raw in self.log.fetch(self.topic, range(lo, hi + 1))
            ]
            out = block + out
            keys = [i for i, p in block if p.key]
            if keys:
                self._note_key(keys[-1])
                return out
            hi = lo - 1
        return out

    def keyframe_before(self, j: int) -> int | None:
        """Position of the latest keyframe at or before position ``j`` (None: there is none)."""
        if self.codec is None:
            return None
        if self._times is None:
            self._times = self.log.message_times(self.topic)
        hi = min(j, int(self._times.size) - 1)
        while hi >= 0:
            lo = max(0, hi - 63)
            block = list(self.log.fetch(self.topic, range(lo, hi + 1)))
            keys = [int(i) for i, raw in block if self.packet(raw).key]
            if keys:
                return keys[-1]
            hi = lo - 1
        return None

    def _note_key(self, pos: int) -> None:
        if 0 <= self._last_key < pos:
            self._gop_len = pos - self._last_key
        self._last_key = max(self._last_key, pos)

    # -- decoding ------------------------------------------------------------------------
    def _context(self) -> Any:
        if self._ctx is None:
            import av

            ctx = av.CodecContext.create(DECODERS[self.codec or ""], "r")
            ctx.thread_type = "SLICE"  # no frame threads: a frame comes out with its packet
            ctx.flags |= int(av.codec.context.Flags.low_delay)
            self._ctx = ctx
        return self._ctx

    def _start(self, run: list[tuple[int, Packet]]) -> None:
        """Begin a GOP at the keyframe ``run[0]`` (the decoder restarts there)."""
        self._gop = list(run)
        self._fed = -1
        self._key_pos = run[0][0]

    def _restart(self) -> None:
        """The decoder, damage, digest and frame_num state at the GOP's keyframe."""
        self._damage = None
        self._hash = hashlib.sha256()
        if self._fn is not None:
            self._fn.reset()
        if self._ctx is not None:
            self._ctx.flush_buffers()

    def _decode_to(self, s: int, t_ns: int, stats: SampleStats) -> VideoSample | None:
        """Feed the GOP's packets up to ``s`` (those not fed yet) and return frame ``s``;
        then drop the packets fed (memory stays one stretch between samples), unless the
        decoder holds frames back and a later frame of the GOP must replay from its keyframe."""
        out = self._decode(s, t_ns, stats)
        if self._fed >= 0 and not self._holds:
            self._gop = [x for x in self._gop if x[0] > self._fed]
        return out

    def _decode(self, s: int, t_ns: int, stats: SampleStats) -> VideoSample | None:
        import av

        ctx = self._context()
        if self._fed < 0:
            self._restart()
        got: Any = None
        for pos, pk in self._gop:
            if pos <= self._fed:
                continue
            if pos > s:
                break
            self._fed = pos
            frames = self._feed(ctx, av, pos, pk)
            if pos == s:
                got = next((f for f in frames if f.pts == s), None)
        if got is None and self._damage is None:
            try:  # a decoder that holds frames back: drain it (the GOP replays if needed)
                got = next((f for f in ctx.decode(None) if f.pts == s), None)
            except av.error.FFmpegError:
                got = None
            self._fed = -1  # drained: the next frame of this GOP decodes from its keyframe
            self._holds = True
            if got is None:
                return self._bad(stats, t_ns, "the decoder gave no frame")
        if self._damage is not None or got is None:
            return self._bad(stats, t_ns, self._damage or "the decoder gave no frame")
        pk = next(p for q, p in self._gop if q == s)
        image = got.to_ndarray(format="rgb24")
        size = (image.shape[1], image.shape[0])
        if self._size is not None and size != self._size:
            stats.notes.append(
                f"{str(self.log.path)!r}: camera {self.topic}: resolution changed from "
                f"{self._size[0]}x{self._size[1]} to {size[0]}x{size[1]} at {t_ns}"
            )
        self._size = size
        assert pk.raw is not None
        return VideoSample(pk.raw, pk.msg, image, self._hash.copy().hexdigest(), self.codec or "")

    def _feed(self, ctx: Any, av: Any, pos: int, pk: Packet) -> list[Any]:
        if pk.error is not None:
            self._damage = self._damage or f"packet at {pk.t_ns} unreadable: {pk.error}"
            return []
        if self._fn is not None:
            lost = self._fn.gap(pk.data)
            if lost:
                self._damage = self._damage or f"packet at {pk.t_ns}: {lost}"
        data = pk.data
        if pos == self._key_pos and self._params and not parameter_sets(data, self.codec or ""):
            data = b"".join(self._params) + data  # a keyframe without its parameter sets
        self._hash.update(pk.data)
        packet = av.Packet(data)
        packet.pts = pos
        self.packets_decoded += 1
        try:
            frames = list(ctx.decode(packet))
        except av.error.FFmpegError as err:
            self._damage = self._damage or f"packet at {pk.t_ns} undecodable: {one_line(err)}"
            return []
        for f in frames:
            if f.is_corrupt:
                self._damage = self._damage or f"packet at {pk.t_ns}: the decoder found damage"
        return frames

    def _bad(self, stats: SampleStats, t_ns: int, why: str) -> VideoSample | None:
        """Record a chosen frame as damaged (its sample is None)."""
        stats.corrupt.append((t_ns, f"{str(self.log.path)!r}: {self.topic} @ {t_ns}: {why}"))
        return None


def video_topic(log: LogReader, topic: str) -> VideoTopic | None:
    """The :class:`VideoTopic` of a camera topic recorded as video, else None (an image camera)."""
    info = next((t for t in log.info.topics if t.name == topic), None)
    if info is None:
        return None
    fmt = video_format(log, topic, info.msgtype)
    return None if fmt is None else VideoTopic(log, topic, fmt)


__all__ = [
    "DECODERS",
    "MAYBE_VIDEO_TYPES",
    "VIDEO_TYPES",
    "Packet",
    "VideoSample",
    "VideoTopic",
    "codec_of",
    "decodable",
    "names_video",
    "packet_of",
    "video_format",
    "video_topic",
]
