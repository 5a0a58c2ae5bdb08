"""Shared pieces of the log readers: the raw record, the reader protocol, topic roles.

A reader is lazy (``__init__`` only checks the path; ``open``/``__enter__`` does
the I/O) and separates reading from decoding: ``raw_messages`` yields payload
bytes, ``decode`` turns one into an attribute-access object, and image decoding
lives apart in :mod:`logscan.logs.images`.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from logscan.errors import LogReadError
from logscan.records import LogInfo, Message, TopicRole

if TYPE_CHECKING:
    from typing_extensions import Self

#: Message types logscan can turn into an image, in ROS 2 spelling for ROS types: images,
#: and video packets (decoded by :mod:`logscan.logs.video`; a CompressedImage whose
#: ``format`` names a video codec is video too).
CAMERA_TYPES = frozenset(
    {
        "sensor_msgs/msg/Image",
        "sensor_msgs/msg/CompressedImage",
        "foxglove.CompressedImage",
        "foxglove.RawImage",
        "foxglove_msgs/msg/CompressedImage",
        "foxglove_msgs/msg/RawImage",
        "foxglove.CompressedVideo",
        "foxglove_msgs/msg/CompressedVideo",
        "ffmpeg_image_transport_msgs/msg/FFMPEGPacket",
    }
)

#: Message types that carry perception output whatever their topic.
PERCEPTION_TYPES = frozenset(
    {
        "vision_msgs/msg/Detection2DArray",
        "vision_msgs/msg/Detection3DArray",
        "foxglove.ImageAnnotations",
        "foxglove.SceneUpdate",
        "foxglove_msgs/msg/ImageAnnotations",
        "foxglove_msgs/msg/SceneUpdate",
    }
)


@dataclass(frozen=True, slots=True)
class RawMessage:
    """One undecoded message with everything needed to re-write it elsewhere."""

    topic: str
    msgtype: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes


@runtime_checkable
class LogReader(Protocol):
    """What every format reader offers (see docs/architecture.md, ``logs/``).

    ``indexed`` is true when ``message_times`` comes from an index without
    reading payloads; sampling then fetches only the chosen messages.
    ``message_times`` is an integer array in time order (``uint64`` for MCAP,
    ``int64`` for ROS storages). ``fetch`` yields a message it cannot read as its
    :class:`LogReadError` (the caller counts it and goes on); every other reader
    failure raises a :class:`LogReadError` naming the file.
    """

    path: Path
    indexed: bool

    @property
    def info(self) -> LogInfo: ...

    def open(self) -> None: ...

    def close(self) -> None: ...

    def __enter__(self) -> LogReader: ...

    def __exit__(self, *exc: object) -> None: ...

    def raw_messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[RawMessage]: ...

    def messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[Message]: ...

    def decode(self, raw: RawMessage) -> Any: ...

    def message_times(self, topic: str) -> np.ndarray: ...

    def fetch(
        self, topic: str, indices: Sequence[int]
    ) -> Iterator[tuple[int, RawMessage | LogReadError]]: ...


def normalize_msgtype(name: str) -> str:
    """Spell ROS types the ROS 2 way (``sensor_msgs/Image`` -> ``sensor_msgs/msg/Image``)."""
    parts = name.split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    return name


def ros1_msgtype(name: str) -> str:
    """Spell a ROS type the ROS 1 way (``pkg/msg/T`` -> ``pkg/T``)."""
    parts = name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return f"{parts[0]}/{parts[2]}"
    return name


def topic_role(topic: str, msgtype: str) -> TopicRole:
    """Decide a topic's role from its type first, then its name (architecture conventions)."""
    t = normalize_msgtype(msgtype)
    if t in CAMERA_TYPES:
        return "camera"
    if t in PERCEPTION_TYPES or topic == "/perception" or topic.startswith("/perception/"):
        return "perception"
    if topic == "/task" or topic.endswith("/task"):
        return "task"
    if topic.startswith("/scene/"):
        return "scene"
    if topic.startswith("/groundtruth/"):
        return "groundtruth"
    if topic == "/episode/outcome":
        return "outcome"
    return "other"


def to_namespace(value: Any) -> Any:
    """Wrap decoded JSON (dicts, lists) recursively so fields read as attributes."""
    if isinstance(value, Mapping):
        return SimpleNamespace(**{str(k): to_namespace(v) for k, v in value.items()})
    if isinstance(value, list):
        return [to_namespace(v) for v in value]
    return value


def decode_json(data: bytes) -> Any:
    """Decode a JSON-encoded message payload into a namespace."""
    return to_namespace(json.loads(data))


U64_MAX = (1 << 64) - 1


#: The line between the definitions of a ``ros2msg`` schema (the first is the schema's own).
_MSG_SEPARATOR = "\n" + "=" * 80 + "\n"


def msg_sections(text: str) -> list[tuple[str, str]] | None:
    """A ``ros2msg`` schema's definitions as ``(type, text)``: its own first (type ``""``),
    then each ``MSG: pkg/Type`` section; None where a section has no ``MSG:`` line."""
    own, *deps = text.split(_MSG_SEPARATOR)
    out = [("", own)]
    for section in deps:
        head, _, body = section.partition("\n")
        if not head.startswith("MSG: "):
            return None
        out.append((head[5:].strip(), body))
    return out


def clamp_u64(t: int) -> int:
    """``t`` clamped into the unsigned 64-bit range of MCAP times."""
    return min(max(int(t), 0), U64_MAX)


def one_line(err: BaseException, limit: int = 300) -> str:
    """A foreign exception as one short line: its first non-empty line, or its type."""
    text = next((ln.strip() for ln in str(err).splitlines() if ln.strip()), "")
    text = text if text else type(err).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def in_window(t: int, start_ns: int | None, end_ns: int | None) -> bool:
    """True when ``t`` lies in the inclusive window ``[start_ns, end_ns]``."""
    return (start_ns is None or t >= start_ns) and (end_ns is None or t <= end_ns)


class ReaderBase:
    """What every reader shares: context-manager use and decoded ``messages()``.

    Subclasses provide ``open``, ``close``, ``raw_messages`` and ``decode``.
    """

    def open(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def raw_messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[RawMessage]:
        raise NotImplementedError

    def decode(self, raw: RawMessage) -> Any:
        raise NotImplementedError

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[Message]:
        """Decoded messages in time order (see :meth:`raw_messages`)."""
        for raw in self.raw_messages(topics, start_ns, end_ns):
            if in_window(raw.log_time_ns, start_ns, end_ns):
                yield Message(raw.topic, raw.msgtype, raw.log_time_ns, self.decode(raw))


def read_at(bio: Any, pos: int, n: int, limit: int) -> bytes:
    """``n`` bytes at ``pos``, refusing a length that runs past ``limit`` before reading."""
    if pos < 0 or n < 0 or pos + n > limit:
        raise ValueError(f"record of {n} bytes at {pos} runs past byte {limit}")
    bio.seek(pos)
    data = bio.read(n)
    if len(data) != n:
        raise ValueError(f"file ends inside the record at {pos}")
    return bytes(data)


def u32_at(bio: Any, pos: int, limit: int) -> int:
    (n,) = struct.unpack("<I", read_at(bio, pos, 4, limit))
    return int(n)


__all__ = [
    "CAMERA_TYPES",
    "PERCEPTION_TYPES",
    "U64_MAX",
    "LogReader",
    "RawMessage",
    "ReaderBase",
    "clamp_u64",
    "decode_json",
    "in_window",
    "msg_sections",
    "normalize_msgtype",
    "one_line",
    "read_at",
    "ros1_msgtype",
    "to_namespace",
    "topic_role",
    "u32_at",
]
