"""``sensor_msgs/msg/CompressedImage`` in ROS 2 CDR, read without rosbags.

The camera message of nearly every ROS 2 recording. Building rosbags' deserialiser
for it (importing its type system, parsing the schema, generating code) is a large
share of a short ``logscan frames``, once per process, for a layout of five fields. :func:`is_standard` accepts a channel's ``ros2msg`` schema
only when it declares exactly the upstream fields (``std_msgs/Header header``,
``string format``, ``uint8[] data``, with the upstream ``Header`` and ``Time``
sections); any other schema is left to rosbags. :func:`decode` checks the bytes as
rosbags does (encapsulation, string lengths and terminators, the sequence count, at
most 3 bytes of padding after the message) and returns objects with rosbags' field
names and types (``data`` a read-only ``uint8`` array over the payload).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from logscan.logs.base import msg_sections

NAMES = frozenset({"sensor_msgs/msg/CompressedImage", "sensor_msgs/CompressedImage"})

_FIELDS = {
    "": (("std_msgs/Header", "header"), ("string", "format"), ("uint8[]", "data")),
    "std_msgs/Header": (("builtin_interfaces/Time", "stamp"), ("string", "frame_id")),
    "builtin_interfaces/Time": (("int32", "sec"), ("uint32", "nanosec")),
}
_SHORT = {"Header": "std_msgs/Header", "Time": "builtin_interfaces/Time"}


@dataclass(frozen=True, slots=True)
class Time:
    sec: int
    nanosec: int


@dataclass(frozen=True, slots=True)
class Header:
    stamp: Time
    frame_id: str


@dataclass(frozen=True, slots=True)
class CompressedImage:
    header: Header
    format: str
    data: np.ndarray


def _type(name: str) -> str:
    name = _SHORT.get(name, name)
    return name.replace("/msg/", "/", 1)


def _fields(text: str) -> tuple[tuple[str, str], ...] | None:
    """``(type, name)`` of a ``.msg`` section's fields; None for constants or defaults."""
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2 or "=" in line:
            return None
        out.append((_type(parts[0]), parts[1]))
    return tuple(out)


def is_standard(name: str, schema: bytes) -> bool:
    """Whether a ``ros2msg`` schema is the upstream CompressedImage with its two sections."""
    if name not in NAMES:
        return False
    try:
        sections = msg_sections(schema.decode("utf-8"))
    except UnicodeDecodeError:
        return False
    if sections is None:
        return False
    return {_type(typ): _fields(body) for typ, body in sections} == _FIELDS


#: Per encapsulation (byte 1: 0 big-endian, 1 little-endian): a length field, and the stamp.
_U32 = (struct.Struct(">I"), struct.Struct("<I"))
_STAMP = (struct.Struct(">iI"), struct.Struct("<iI"))


def _align(pos: int) -> int:
    """``pos`` (in the message) moved to the next multiple of 4 from the body's start."""
    return pos + (-(pos - 4) % 4)


def _string(data: bytes, pos: int, u32: struct.Struct) -> tuple[str, int]:
    """The string whose length field is at ``pos`` (aligned first), and the end position."""
    pos = _align(pos)
    (size,) = u32.unpack_from(data, pos)
    end = pos + 4 + size
    if size < 1 or end > len(data):
        raise ValueError(f"invalid string length {size} at offset {pos - 4}")
    if data[end - 1] != 0:
        raise ValueError(f"missing string terminator at offset {end - 5}")
    return data[pos + 4 : end - 1].decode("utf-8"), end


def decode(data: bytes) -> CompressedImage:
    """One serialised message (4-byte encapsulation header, then the body); ValueError on
    bytes that are not one."""
    if len(data) < 4 or data[:2] not in (b"\x00\x00", b"\x00\x01"):
        raise ValueError("invalid or unsupported CDR encapsulation")
    u32 = _U32[data[1]]
    sec, nanosec = _STAMP[data[1]].unpack_from(data, 4)
    frame_id, pos = _string(data, 12, u32)
    fmt, pos = _string(data, pos, u32)
    pos = _align(pos)
    (count,) = u32.unpack_from(data, pos)
    start = pos + 4
    if start + count > len(data):
        raise ValueError(f"sequence of {count} bytes at offset {pos - 4} runs past the message")
    if start + count + 3 < len(data):
        raise ValueError("CDR message size mismatch for 'sensor_msgs/msg/CompressedImage'")
    payload = np.frombuffer(data, dtype=np.uint8, count=count, offset=start)
    return CompressedImage(Header(Time(sec, nanosec), frame_id), fmt, payload)


__all__ = ["NAMES", "CompressedImage", "Header", "Time", "decode", "is_standard"]
