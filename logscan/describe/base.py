"""The describer contract: frames in, ordered scene descriptions out.

A describer turns sampled camera frames into :class:`SceneDescription` records,
one per frame and in the same order. ``DescribeContext`` carries what a
describer may need besides pixels: the log's topic table and the (small)
perception / task / scene topics the pipeline preloaded.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, ClassVar, Protocol, runtime_checkable

from logscan.errors import DescribeError
from logscan.records import Frame, LogInfo, Message, SceneDescription


@dataclass(frozen=True, slots=True)
class DescribeContext:
    """The log a batch of frames came from, with its preloaded small topics."""

    info: LogInfo
    messages: Mapping[str, Sequence[Message]] = field(default_factory=dict)


@runtime_checkable
class Describer(Protocol):
    """Turns frames into scene descriptions (same length and order as ``frames``)."""

    name: ClassVar[str]

    def describe(
        self, frames: Sequence[Frame], context: DescribeContext
    ) -> list[SceneDescription]: ...


def field_of(obj: Any, *names: str, default: Any = None) -> Any:
    """Return the first present field among ``names`` of an object or a mapping.

    Decoded messages come as rosbags / mcap-ros objects, protobuf messages or JSON
    namespaces; this reads any of them the same way. Dotted names walk nested fields.
    """
    for name in names:
        cur: Any = obj
        ok = True
        for part in name.split("."):
            if cur is None:
                ok = False
                break
            if isinstance(cur, Mapping):
                if part not in cur:
                    ok = False
                    break
                cur = cur[part]
            elif hasattr(cur, part):
                cur = getattr(cur, part)
            else:
                ok = False
                break
        if ok and cur is not None:
            return cur
    return default


def as_sequence(value: Any) -> list[Any]:
    """A message's repeated field (list, tuple, protobuf container, numpy array) as a list."""
    if value is None or isinstance(value, (str, bytes)):
        return []
    try:
        return list(value)
    except TypeError:
        return []


def to_namespace(value: Any) -> Any:
    """Wrap parsed JSON in attribute namespaces (lists stay lists)."""
    if isinstance(value, dict):
        return SimpleNamespace(**{str(k): to_namespace(v) for k, v in value.items()})
    if isinstance(value, list):
        return [to_namespace(v) for v in value]
    return value


def stamp_to_ns(stamp: Any) -> int | None:
    """A ROS 2 (``sec``/``nanosec``), ROS 1 (``secs``/``nsecs``) or protobuf stamp in ns."""
    if stamp is None:
        return None
    if isinstance(stamp, (int, float)) and not isinstance(stamp, bool):
        return int(stamp)
    sec = field_of(stamp, "sec", "secs", "seconds")
    nsec = field_of(stamp, "nanosec", "nsecs", "nsec", "nanos", default=0)
    if sec is None:
        return None
    ns = int(sec) * 1_000_000_000 + int(nsec)
    return ns if ns > 0 else None


def json_payload(message: Message) -> Any | None:
    """The parsed JSON of a ``std_msgs/String`` (``.data`` holds the text) or a JSON message."""
    data = message.data
    text = field_of(data, "data")
    if isinstance(text, (bytes, bytearray)):
        text = bytes(text).decode("utf-8", "replace")
    if isinstance(text, str):
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            return text
    if isinstance(data, Mapping):
        return dict(data)
    if isinstance(data, SimpleNamespace):
        return vars(data)
    return None


_CONTROL = re.compile(r"[\x00-\x1f\x7f]+")


def clean_text(value: Any, limit: int = 200) -> str:
    """Log text made safe for one description line: no control chars, bounded length."""
    text = _CONTROL.sub(" ", str(value if value is not None else "")).strip()
    text = " ".join(text.split())
    return text[:limit]


def check_lengths(name: str, frames: Sequence[Frame], out: Sequence[SceneDescription]) -> None:
    """Guard the contract: one description per frame."""
    if len(out) != len(frames):
        raise DescribeError(
            f"{name!r} describer returned {len(out)} descriptions for {len(frames)} frames"
        )


__all__ = [
    "DescribeContext",
    "Describer",
    "as_sequence",
    "check_lengths",
    "clean_text",
    "field_of",
    "json_payload",
    "stamp_to_ns",
    "to_namespace",
]
