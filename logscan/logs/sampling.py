"""Sample camera frames on a fixed-rate grid and decode only the chosen ones.

The grid and its choice rule are in :mod:`logscan.logs.grid`; this module reads the
chosen messages (from a log's index, or in one streaming pass over an unindexed
log, by the same rule) and decodes them, skipping and counting corrupt frames.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, TypeVar

import numpy as np

from logscan._threads import ahead
from logscan.errors import DecodeError, LogReadError
from logscan.logs.base import LogReader, RawMessage
from logscan.logs.grid import as_times, gap_counts, period_ns, select_sample_indices, slots
from logscan.logs.images import DecodedImage, decode_image, image_file_bytes
from logscan.records import EncodedFrame, Frame

if TYPE_CHECKING:
    from logscan.logs.video import VideoSample

TimeSource = Literal["log", "header"]
T = TypeVar("T")
V = TypeVar("V")


@dataclass(slots=True)
class SampleStats:
    """What one sampling pass did: frames kept, corrupt frames skipped, gaps met."""

    topic: str = ""
    rate_hz: float = 2.0
    messages: int = 0
    sampled: int = 0
    empty_slots: int = 0
    gaps: int = 0
    corrupt: list[tuple[int, str]] = field(default_factory=list)
    #: Lines about the stream that are not damage (a video's resolution changing mid-stream).
    notes: list[str] = field(default_factory=list)
    #: Video cameras: packets read and decoded for the chosen frames (0 for image cameras).
    packets_read: int = 0
    packets_decoded: int = 0

    @property
    def skipped(self) -> int:
        return len(self.corrupt)


def _counted(stats: SampleStats, record: T) -> T:
    stats.sampled += 1
    return record


def _stamp_ns(msg: Any) -> int | None:
    """Header stamp of a decoded message (ROS 1/2, foxglove protobuf or JSON), if any."""
    header = getattr(msg, "header", None)
    stamp = (
        getattr(header, "stamp", None) if header is not None else getattr(msg, "timestamp", None)
    )
    if stamp is None:
        return None
    for s_name, ns_name in (
        ("sec", "nanosec"),
        ("secs", "nsecs"),
        ("seconds", "nanos"),
        ("sec", "nsec"),
    ):
        if hasattr(stamp, s_name) and hasattr(stamp, ns_name):
            return int(getattr(stamp, s_name)) * 1_000_000_000 + int(getattr(stamp, ns_name))
    return None


def _built(
    log: LogReader,
    raw: RawMessage,
    stats: SampleStats,
    convert: Callable[[Any, str], V],
    make: Callable[[LogReader, RawMessage, Any, V], T],
) -> T | None:
    """``make(log, raw, message, convert(message))`` for a frame that decodes (counted as
    sampled), or None with the frame recorded as corrupt."""
    try:
        msg = log.decode(raw)
        value = convert(msg, raw.msgtype)
    except DecodeError as err:
        text = str(err)
        if str(log.path) not in text:
            text = f"{str(log.path)!r}: {raw.topic} @ {raw.log_time_ns}: {text}"
        stats.corrupt.append((raw.log_time_ns, text))
        return None
    stats.sampled += 1
    return make(log, raw, msg, value)


def _frame(log: LogReader, raw: RawMessage, stats: SampleStats) -> Frame | None:
    return _built(log, raw, stats, decode_image, _frame_record)


def _frame_record(log: LogReader, raw: RawMessage, msg: Any, img: DecodedImage) -> Frame:
    return Frame(
        log=str(log.path),
        topic=raw.topic,
        t_ns=raw.log_time_ns,
        image=img.image,
        digest=hashlib.sha256(raw.data).hexdigest(),
        stamp_ns=_stamp_ns(msg),
        encoded=img.encoded,
        encoded_format=img.encoded_format,
    )


def _encoded(log: LogReader, raw: RawMessage, stats: SampleStats) -> EncodedFrame | None:
    return _built(log, raw, stats, image_file_bytes, _encoded_record)


def _encoded_record(
    log: LogReader, raw: RawMessage, msg: Any, file: tuple[bytes, str]
) -> EncodedFrame:
    return EncodedFrame(
        log=str(log.path),
        topic=raw.topic,
        t_ns=raw.log_time_ns,
        data=file[0],
        format=file[1],
        digest=hashlib.sha256(raw.data).hexdigest(),
        stamp_ns=_stamp_ns(msg),
    )


def _video_frame(log: LogReader, v: VideoSample) -> Frame:
    return Frame(
        log=str(log.path),
        topic=v.raw.topic,
        t_ns=v.raw.log_time_ns,
        image=v.image,
        digest=v.digest,
        stamp_ns=_stamp_ns(v.msg),
        encoded=None,
        encoded_format=v.codec,
    )


def _video_encoded(log: LogReader, v: VideoSample) -> EncodedFrame:
    """A decoded video frame as the bytes of a JPEG file (quality 95)."""
    import cv2

    ok, buf = cv2.imencode(
        ".jpg", cv2.cvtColor(v.image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95]
    )
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 RGB image
        raise DecodeError(f"{str(log.path)!r}: {v.raw.topic} @ {v.raw.log_time_ns}: no JPEG")
    return EncodedFrame(
        log=str(log.path),
        topic=v.raw.topic,
        t_ns=v.raw.log_time_ns,
        data=buf.tobytes(),
        format="jpeg",
        digest=v.digest,
        stamp_ns=_stamp_ns(v.msg),
    )


def _in_turn(items: Iterator[Any], fn: Callable[[Any], Any]) -> Iterator[Any]:
    """``fn`` of each item on this thread. Full decodes stay here: OpenCV already spreads
    their colour conversion over the cores, and a helper thread cost 10-15 % more CPU
    against the decode floor in ``bench/ingest.py`` for the same wall time."""
    return map(fn, items)


def _stream_select(
    log: LogReader, topic: str, period: int, stats: SampleStats
) -> Iterator[RawMessage]:
    """One pass over a topic, keeping the nearest message per slot (same rule as above)."""
    t0: int | None = None
    best: RawMessage | None = None
    best_slot = best_dist = 0
    last_slot: int | None = None
    for raw in log.raw_messages([topic]):
        stats.messages += 1
        t = raw.log_time_ns
        if t0 is None:
            t0 = t
        slot = (t - (t0 - period // 2)) // period
        dist = abs(t - (t0 + slot * period))
        if best is not None and slot == best_slot:
            if dist < best_dist:
                best, best_dist = raw, dist
            continue
        if best is not None:
            yield best
        if last_slot is not None and slot > last_slot + 1:
            stats.empty_slots += slot - last_slot - 1
            stats.gaps += 1
        best, best_slot, best_dist, last_slot = raw, slot, dist, slot
    if best is not None:
        yield best


def sample_frames(
    log: LogReader,
    topic: str,
    rate_hz: float = 2.0,
    time_source: TimeSource = "log",
    stats: SampleStats | None = None,
    window: tuple[int, int] | None = None,
) -> Iterator[Frame]:
    """Yield the ``rate_hz`` sample of a camera topic as decoded frames, in time order.

    Corrupt frames are skipped and recorded in ``stats`` (pass one to read them).
    With ``time_source="header"`` the grid runs on header stamps; ``Frame.t_ns``
    stays the log time and ``Frame.stamp_ns`` holds the stamp.

    ``window = (lo, hi)``: only the chosen frames whose grid time (log time, or the stamp)
    lies in ``[lo, hi)``, on the grid of the whole topic, so windows that partition the
    log yield exactly the one pass's frames, none twice (indexed logs only).
    """
    return _sample(
        log, topic, rate_hz, time_source, stats, window, (_frame, _video_frame), _in_turn
    )


def sample_encoded(
    log: LogReader,
    topic: str,
    rate_hz: float = 2.0,
    time_source: TimeSource = "log",
    stats: SampleStats | None = None,
    window: tuple[int, int] | None = None,
) -> Iterator[EncodedFrame]:
    """The frames :func:`sample_frames` yields, as image-file bytes instead of pixels.

    The same frames, the same corrupt ones skipped (checked without a full-size decode:
    :func:`~logscan.logs.images.image_file_bytes`); what ``logscan frames`` writes. The
    check runs on a helper thread while the next chosen messages are read
    (:func:`~logscan._threads.ahead`): libjpeg's time then overlaps the read and
    decompression.
    """
    return _sample(
        log, topic, rate_hz, time_source, stats, window, (_encoded, _video_encoded), ahead
    )


def _sample(
    log: LogReader,
    topic: str,
    rate_hz: float,
    time_source: TimeSource,
    stats: SampleStats | None,
    window: tuple[int, int] | None,
    builders: tuple[
        Callable[[LogReader, RawMessage, SampleStats], T | None],
        Callable[[LogReader, VideoSample], T],
    ],
    run: Callable[[Iterator[Any], Callable[[Any], Any]], Iterator[Any]],
) -> Iterator[T]:
    """The sampling pass behind both public functions: ``builders`` make a record of an
    image message and of a decoded video frame; a video camera (the topic's message type
    or its ``format`` says so) is decoded by :class:`~logscan.logs.video.VideoTopic`."""
    from logscan.logs.video import video_topic

    build, vbuild = builders
    st = stats if stats is not None else SampleStats()
    st.topic, st.rate_hz = topic, rate_hz
    period = period_ns(rate_hz)
    if window is not None and not log.indexed:
        raise ValueError("sampling a time window needs an indexed log")
    video = video_topic(log, topic)
    if time_source == "log" and not log.indexed and video is None:
        for frame in run(_stream_select(log, topic, period, st), lambda raw: build(log, raw, st)):
            if frame is not None:
                yield frame
        return
    if time_source == "log":
        times = log.message_times(topic)
        positions = np.arange(times.size, dtype=np.int64)
    elif time_source == "header":
        times, positions = _header_stamps(log, topic, st)
    else:
        raise ValueError(f"time_source must be 'log' or 'header', got {time_source!r}")
    st.messages = int(times.size)
    sel = select_sample_indices(times, rate_hz)
    if window is not None:
        sel = sel[(times[sel] >= window[0]) & (times[sel] < window[1])]
    chosen = positions[sel]
    when = {int(positions[j]): int(times[j]) for j in sel}
    if times.size:
        st.empty_slots, st.gaps = gap_counts(slots(np.sort(times), int(times.min()), period))
    rank = {int(i): k for k, i in enumerate(chosen)}
    frames: list[T | None] = [None] * len(chosen)
    if video is not None:
        decoded = video.samples(sorted(rank), when, st)

        def made(item: tuple[int, VideoSample | None]) -> tuple[int, T | None]:
            return item[0], None if item[1] is None else _counted(st, vbuild(log, item[1]))

        try:
            for i, frame in run(decoded, made):
                if time_source == "log":
                    if frame is not None:
                        yield frame
                else:
                    frames[rank[i]] = frame
        finally:
            st.packets_read, st.packets_decoded = video.packets_read, video.packets_decoded
        yield from (f for f in frames if f is not None)
        return

    def built(item: tuple[int, RawMessage | LogReadError]) -> tuple[int, T | None]:
        i, raw = item
        if isinstance(raw, LogReadError):  # a damaged chunk or record: count it, go on
            st.corrupt.append((when[int(i)], str(raw)))
            return i, None
        return i, build(log, raw, st)

    for i, frame in run(log.fetch(topic, sorted(rank)), built):
        if time_source == "log":
            if frame is not None:
                yield frame
        else:
            frames[rank[i]] = frame
    for f in frames:
        if f is not None:
            yield f


def _header_stamps(log: LogReader, topic: str, st: SampleStats) -> tuple[np.ndarray, np.ndarray]:
    """Header stamps of a topic's messages and their positions (undecodable ones left out)."""
    stamps: list[int] = []
    positions: list[int] = []
    seen = 0
    for i, raw in enumerate(log.raw_messages([topic])):
        seen += 1
        try:
            stamp = _stamp_ns(log.decode(raw))
        except DecodeError as err:
            st.corrupt.append((raw.log_time_ns, str(err)))
            continue
        if stamp is not None and -(1 << 63) <= stamp < (1 << 64):
            stamps.append(stamp)
            positions.append(i)
    if seen and not stamps and not st.corrupt:
        raise LogReadError(
            f"{str(log.path)!r}: topic {topic!r} has no messages with a header stamp"
        )
    if stamps and min(stamps) < 0 and max(stamps) >= 1 << 63:
        raise LogReadError(
            f"{str(log.path)!r}: topic {topic!r} header stamps span more than 64 bits"
        )
    return as_times(stamps), np.asarray(positions, dtype=np.int64)


__all__ = [
    "SampleStats",
    "TimeSource",
    "as_times",
    "period_ns",
    "sample_encoded",
    "sample_frames",
    "select_sample_indices",
]
