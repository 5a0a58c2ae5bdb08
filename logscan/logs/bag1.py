"""ROS 1 bags through rosbags' ROS 1 reader alone, without its ``AnyReader``.

``rosbags.highlevel`` imports rosbags' ROS 2 storages whatever it opens (ruamel.yaml,
``importlib.metadata``, apsw), which a ROS 1 bag never needs and a short command pays
for on every run. :class:`Ros1Reader` is the part of ``AnyReader`` that
:class:`~logscan.logs.bag_reader.RosbagLog` uses, for ROS 1 bags: the same
connections, topics, time-ordered messages and deserialisation, with the type store
built from the definition every ROS 1 connection carries and each definition checked
against the connection's MD5 sum, as ``AnyReader`` does.
"""

from __future__ import annotations

import heapq
import io
from collections.abc import Collection, Iterator, Sequence
from pathlib import Path
from typing import Any

from rosbags.interfaces import Connection, MessageDefinition, MessageDefinitionFormat, TopicInfo
from rosbags.rosbag1 import Reader
from rosbags.rosbag1.reader import Header, RecordType, decompressors
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from logscan.logs.base import read_at, u32_at


class DefinitionMismatch(Exception):
    """A connection's message definition does not hash to the MD5 sum it was logged with."""


class Ros1Reader:
    """One or more ROS 1 bags read as one: ``open``, ``connections``, ``topics``,
    ``messages``, ``deserialize`` and ``close``, as rosbags' ``AnyReader`` has them."""

    def __init__(self, paths: Sequence[Path]) -> None:
        self.readers = [Reader(p) for p in paths]
        self.connections: list[Connection] = []
        self.typestore = get_typestore(Stores.EMPTY)
        self._chunk: tuple[Any, io.BytesIO | None] = (None, None)  # the last inflated chunk

    def open(self) -> None:
        """Open every bag and build the type store from their connections' definitions."""
        try:
            for reader in self.readers:
                reader.open()
            connections = [c for r in self.readers for c in r.connections]
            types: dict[str, Any] = {}
            for c in connections:
                if c.msgdef.format == MessageDefinitionFormat.MSG:
                    types.update(get_types_from_msg(c.msgdef.data, c.msgtype))
            store = get_typestore(Stores.EMPTY)
            store.register(types)
            for c in connections:
                if c.digest and c.msgtype in types:
                    have = store.generate_msgdef(c.msgtype)[1]
                    if have != c.digest:
                        raise DefinitionMismatch(
                            f"Message type {c.msgtype!r} hash mismatch {have} != {c.digest}"
                        )
        except BaseException:
            self.close()
            raise
        self.connections, self.typestore = connections, store

    def close(self) -> None:
        for reader in self.readers:
            if reader.bio is not None:
                reader.close()
        self.connections, self._chunk = [], (None, None)

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Per topic name: its message type and definition (None and none where the bags
        disagree), count and connections."""
        out: dict[str, TopicInfo] = {}
        for reader in self.readers:
            for name, info in reader.topics.items():
                seen = out.get(name)
                if seen is None:
                    out[name] = info
                    continue
                out[name] = TopicInfo(
                    seen.msgtype if seen.msgtype == info.msgtype else None,
                    seen.msgdef
                    if seen.msgdef == info.msgdef
                    else MessageDefinition(MessageDefinitionFormat.NONE, ""),
                    seen.msgcount + info.msgcount,
                    [*seen.connections, *info.connections],
                )
        return out

    def messages(
        self,
        connections: Collection[Connection] = (),
        start: int | None = None,
        stop: int | None = None,
    ) -> Iterator[tuple[Connection, int, bytes]]:
        """``(connection, log time, raw bytes)`` of the given connections (all if none) in
        ``[start, stop)``, in time order across the bags."""
        streams = []
        for reader in self.readers:
            mine = [c for c in connections if c.owner is reader]
            if connections and not mine:
                continue
            streams.append(reader.messages(connections=mine, start=start, stop=stop))
        if len(streams) == 1:
            return iter(streams[0])
        return heapq.merge(*streams, key=lambda m: m[1])

    def deserialize(self, data: bytes, msgtype: str) -> object:
        return self.typestore.deserialize_ros1(data, msgtype)

    def read_indexed(self, owner: Any, entry: Any) -> bytes:
        """One message record at its index ``entry`` in bag ``owner``; a compressed chunk
        is inflated once for the messages read from it one after another.

        Every length read from the bag is checked against the chunk before reading.
        """
        chunk = owner.chunks[entry.chunk_pos]
        if chunk.decompressor is decompressors["none"]:
            bio: Any = owner.bio
            base, limit = chunk.datapos, chunk.datasize
        else:
            key = (id(owner), entry.chunk_pos)
            if self._chunk[0] != key or self._chunk[1] is None:
                self._chunk = (key, None)
                size = Path(owner.path).stat().st_size
                raw = read_at(owner.bio, chunk.datapos, chunk.datasize, size)
                self._chunk = (key, io.BytesIO(chunk.decompressor(raw)))
            bio = self._chunk[1]
            base, limit = 0, len(bio.getbuffer())
        pos = entry.offset
        while True:
            hlen = u32_at(bio, base + pos, base + limit)
            header = Header.read(io.BytesIO(read_at(bio, base + pos, 4 + hlen, base + limit)))
            pos += 4 + hlen
            dlen = u32_at(bio, base + pos, base + limit)
            if header.get_uint8("op") != RecordType.CONNECTION:
                break
            pos += 4 + dlen
        if header.get_uint8("op") != RecordType.MSGDATA:
            raise ValueError(f"no message record at chunk {entry.chunk_pos} offset {entry.offset}")
        return read_at(bio, base + pos + 4, dlen, base + limit)


__all__ = ["DefinitionMismatch", "Ros1Reader"]
