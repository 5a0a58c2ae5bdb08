"""Write ROS messages (rosbags typestore objects) as ROS 2 MCAP, ROS 1 bag or ROS 2 bag.

The message-level half of :mod:`.writers`, shared with the test suite's log makers
(``tests/logs/logfiles.py`` and friends), so that every ROS log in the repository is
written by one piece of code over the real writer libraries. Messages are written in
the order given (a bag whose records are out of time order is a legitimate test input);
connections and channels are registered up front, in order of first appearance
(``declare`` adds topics first, with or without messages).
A message may also be given as ``bytes``: its serialised form, written as is.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Bag2Writer
from rosbags.typesys.store import Typestore

#: ``library`` field of the MCAP header written by default.
LIBRARY = "logscan-samples"


class RosMsg(NamedTuple):
    """One message: topic, ROS type (``pkg/msg/Name``), log time and the message object.

    ``publish_ns`` (0: the log time) and ``seq`` go into the MCAP message record.
    """

    topic: str
    msgtype: str
    t_ns: int
    msg: Any
    publish_ns: int = 0
    seq: int = 0


def as_ros_msgs(msgs: Iterable[RosMsg | tuple[Any, ...]]) -> list[RosMsg]:
    """``msgs`` as :class:`RosMsg` (plain ``(topic, type, t_ns, msg)`` tuples accepted)."""
    return [m if isinstance(m, RosMsg) else RosMsg(*m) for m in msgs]


def connections(msgs: Sequence[RosMsg], declare: Iterable[tuple[str, str]] = ()) -> dict[str, str]:
    """Topic -> type: ``declare`` first (a topic may have no message), then in order of
    first appearance; a topic carries one type."""
    out: dict[str, str] = dict(declare)
    for m in msgs:
        if out.setdefault(m.topic, m.msgtype) != m.msgtype:
            raise ValueError(f"topic {m.topic!r} mixes types {out[m.topic]!r} and {m.msgtype!r}")
    return out


def _cdr(store: Typestore, m: RosMsg) -> bytes:
    return m.msg if isinstance(m.msg, bytes) else bytes(store.serialize_cdr(m.msg, m.msgtype))


def write_ros_mcap(
    path: Path,
    store: Typestore,
    msgs: Iterable[RosMsg | tuple[Any, ...]],
    *,
    chunk_size: int = 1 << 20,
    compression: CompressionType = CompressionType.ZSTD,
    library: str = LIBRARY,
    declare: Iterable[tuple[str, str]] = (),
    **writer_kw: Any,
) -> Path:
    """A ``ros2``-profile MCAP: ``ros2msg`` schemas, CDR payloads, through ``mcap.Writer``.

    ``mcap_ros2.writer`` would re-encode from dicts and rejects the numpy ``uint8[]``
    fields typestore messages carry; serialising with the typestore keeps one message
    layout for every format. ``writer_kw`` goes to ``mcap.Writer`` (index options, ...).
    """
    ordered = as_ros_msgs(msgs)
    with Path(path).open("wb") as fh:
        w = McapWriter(fh, chunk_size=chunk_size, compression=compression, **writer_kw)
        w.start(profile="ros2", library=library)
        channels: dict[str, int] = {}
        schema_ids: dict[str, int] = {}
        for topic, typ in connections(ordered, declare).items():
            if typ not in schema_ids:
                schema_ids[typ] = w.register_schema(
                    typ, "ros2msg", store.generate_msgdef(typ, ros_version=2)[0].encode()
                )
            channels[topic] = w.register_channel(topic, "cdr", schema_ids[typ])
        for m in ordered:
            w.add_message(
                channels[m.topic],
                log_time=m.t_ns,
                data=_cdr(store, m),
                publish_time=m.publish_ns or m.t_ns,
                sequence=m.seq,
            )
        w.finish()
    return Path(path)


def write_bag1(
    path: Path,
    store: Typestore,
    msgs: Iterable[RosMsg | tuple[Any, ...]],
    *,
    compression: str | None = None,
    chunk_threshold: int | None = None,
    declare: Iterable[tuple[str, str]] = (),
) -> Path:
    """A ROS 1 bag through ``rosbags.rosbag1.Writer``; ``compression`` ``"bz2"``/``"lz4"``."""
    ordered = as_ros_msgs(msgs)
    writer = Bag1Writer(Path(path))
    if compression:
        writer.set_compression(getattr(Bag1Writer.CompressionFormat, compression.upper()))
    if chunk_threshold:
        writer.chunk_threshold = chunk_threshold
    writer.open()
    try:
        conns = {
            t: writer.add_connection(t, typ, typestore=store)
            for t, typ in connections(ordered, declare).items()
        }
        for m in ordered:
            data = m.msg if isinstance(m.msg, bytes) else store.serialize_ros1(m.msg, m.msgtype)
            writer.write(conns[m.topic], m.t_ns, data)
    finally:
        writer.close()
    return Path(path)


def write_bag2(
    path: Path,
    store: Typestore,
    msgs: Iterable[RosMsg | tuple[Any, ...]],
    *,
    storage: str = "sqlite3",
    declare: Iterable[tuple[str, str]] = (),
) -> Path:
    """A ROS 2 bag folder (version 9) through ``rosbags.rosbag2.Writer``: sqlite3 or mcap."""
    ordered = as_ros_msgs(msgs)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    writer = Bag2Writer(Path(path), version=9, storage_plugin=plugin)
    writer.open()
    try:
        conns = {
            t: writer.add_connection(t, typ, typestore=store)
            for t, typ in connections(ordered, declare).items()
        }
        for m in ordered:
            writer.write(conns[m.topic], m.t_ns, _cdr(store, m))
    finally:
        writer.close()
    return Path(path)


__all__ = [
    "LIBRARY",
    "RosMsg",
    "as_ros_msgs",
    "connections",
    "write_bag1",
    "write_bag2",
    "write_ros_mcap",
]
